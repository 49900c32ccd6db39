//! serde helpers: nalgebra is built without its `serde-serialize` feature, so config vectors are
//! (de)serialised as plain arrays (`kp = [1.0, 1.0, 1.0]` in TOML).

use super::{Vec3, Vec6};
use serde::{Deserialize, Deserializer, Serialize, Serializer};

pub mod vec3 {
    use super::*;
    pub fn serialize<S: Serializer>(v: &Vec3, s: S) -> Result<S::Ok, S::Error> {
        [v.x, v.y, v.z].serialize(s)
    }
    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Vec3, D::Error> {
        let a = <[f64; 3]>::deserialize(d)?;
        Ok(Vec3::new(a[0], a[1], a[2]))
    }
}

pub mod vec6 {
    use super::*;
    pub fn serialize<S: Serializer>(v: &Vec6, s: S) -> Result<S::Ok, S::Error> {
        [v[0], v[1], v[2], v[3], v[4], v[5]].serialize(s)
    }
    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Vec6, D::Error> {
        let a = <[f64; 6]>::deserialize(d)?;
        Ok(Vec6::from_row_slice(&a))
    }
}
