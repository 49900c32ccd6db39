//! Frame conversions between the physics frames and the MAVLink wire frames.
//!
//! Inside the simulator everything is world **ENU** (x east, y north, z up) and body **FLU**
//! (x forward, y left, z up). On the wire MAVLink uses local **NED** (x north, y east, z down)
//! and body **FRD** (x forward, y right, z down).
//!
//! Both changes of frame are proper rotations (π about a horizontal axis):
//! `ned_from_enu = [[0,1,0],[1,0,0],[0,0,-1]]` and `frd_from_flu = diag(1,-1,-1)`, so an
//! attitude converts as `R_ned_frd = ned_from_enu · R_enu_flu · flu_from_frd`.
//!
//! This module is written independently of `adp-bridge`'s conversions on purpose.

use nalgebra::{Matrix3, Rotation3, UnitQuaternion, Vector3};

/// The rotation taking ENU coordinates to NED coordinates (its own inverse).
pub fn ned_from_enu() -> Rotation3<f64> {
    Rotation3::from_matrix_unchecked(Matrix3::new(
        0.0, 1.0, 0.0, //
        1.0, 0.0, 0.0, //
        0.0, 0.0, -1.0,
    ))
}

/// The rotation taking FLU coordinates to FRD coordinates (its own inverse).
pub fn frd_from_flu() -> Rotation3<f64> {
    Rotation3::from_matrix_unchecked(Matrix3::new(
        1.0, 0.0, 0.0, //
        0.0, -1.0, 0.0, //
        0.0, 0.0, -1.0,
    ))
}

/// A world vector ENU → NED: (e, n, u) → (n, e, −u).
pub fn enu_to_ned(v: &Vector3<f64>) -> Vector3<f64> {
    Vector3::new(v.y, v.x, -v.z)
}

/// A world vector NED → ENU: (n, e, d) → (e, n, −d).
pub fn ned_to_enu(v: &Vector3<f64>) -> Vector3<f64> {
    Vector3::new(v.y, v.x, -v.z)
}

/// A body vector FLU → FRD: (f, l, u) → (f, −l, −u).
pub fn flu_to_frd(v: &Vector3<f64>) -> Vector3<f64> {
    Vector3::new(v.x, -v.y, -v.z)
}

/// A body vector FRD → FLU.
pub fn frd_to_flu(v: &Vector3<f64>) -> Vector3<f64> {
    Vector3::new(v.x, -v.y, -v.z)
}

/// Attitude (body FLU → world ENU) to MAVLink's attitude (body FRD → world NED).
pub fn q_ned_frd_from_q_enu_flu(q_enu_flu: &UnitQuaternion<f64>) -> UnitQuaternion<f64> {
    let r = ned_from_enu() * q_enu_flu.to_rotation_matrix() * frd_from_flu();
    UnitQuaternion::from_rotation_matrix(&r)
}

/// MAVLink's attitude (body FRD → world NED) to the physics attitude (body FLU → world ENU).
pub fn q_enu_flu_from_q_ned_frd(q_ned_frd: &UnitQuaternion<f64>) -> UnitQuaternion<f64> {
    let r = ned_from_enu() * q_ned_frd.to_rotation_matrix() * frd_from_flu();
    UnitQuaternion::from_rotation_matrix(&r)
}

/// A MAVLink quaternion `[w, x, y, z]` (f32), normalised; `None` if it is not finite or has a
/// norm far from 1 (|‖q‖ − 1| > 0.1), which PX4-side senders never produce.
pub fn quat_from_wxyz(q: [f32; 4]) -> Option<UnitQuaternion<f64>> {
    let [w, x, y, z] = q.map(f64::from);
    let n = (w * w + x * x + y * y + z * z).sqrt();
    if !n.is_finite() || (n - 1.0).abs() > 0.1 {
        return None;
    }
    Some(UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
        w, x, y, z,
    )))
}

/// A quaternion as MAVLink's `[w, x, y, z]` (nalgebra stores `[i, j, k, w]`).
pub fn quat_to_wxyz(q: &UnitQuaternion<f64>) -> [f32; 4] {
    [q.w as f32, q.i as f32, q.j as f32, q.k as f32]
}

/// NED yaw (from north, clockwise seen from above) to ENU yaw (from east, counter-clockwise).
pub fn yaw_enu_from_ned(yaw_ned: f64) -> f64 {
    wrap_pi(std::f64::consts::FRAC_PI_2 - yaw_ned)
}

/// ENU yaw to NED yaw.
pub fn yaw_ned_from_enu(yaw_enu: f64) -> f64 {
    wrap_pi(std::f64::consts::FRAC_PI_2 - yaw_enu)
}

/// The heading (yaw) of an FLU→ENU attitude: the angle of the body x axis projected on the
/// horizontal plane, from east, counter-clockwise. rad.
pub fn yaw_enu_of(q_enu_flu: &UnitQuaternion<f64>) -> f64 {
    let bx = q_enu_flu * Vector3::x();
    if bx.x.abs() < 1e-9 && bx.y.abs() < 1e-9 {
        // Nose straight up/down: fall back to the body y axis.
        let by = q_enu_flu * Vector3::y();
        return wrap_pi(by.y.atan2(by.x) - std::f64::consts::FRAC_PI_2);
    }
    bx.y.atan2(bx.x)
}

/// Wraps an angle to (−π, π].
pub fn wrap_pi(a: f64) -> f64 {
    let mut a = a % std::f64::consts::TAU;
    if a > std::f64::consts::PI {
        a -= std::f64::consts::TAU;
    } else if a <= -std::f64::consts::PI {
        a += std::f64::consts::TAU;
    }
    a
}

/// A level FLU→ENU attitude with ENU yaw `yaw`.
pub fn level_with_yaw(yaw_enu: f64) -> UnitQuaternion<f64> {
    UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw_enu)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::FRAC_PI_2;

    #[test]
    fn vectors_round_trip() {
        let v = Vector3::new(1.0, 2.0, 3.0);
        assert_eq!(ned_to_enu(&enu_to_ned(&v)), v);
        assert_eq!(enu_to_ned(&v), Vector3::new(2.0, 1.0, -3.0));
        assert_eq!(frd_to_flu(&flu_to_frd(&v)), v);
    }

    #[test]
    fn level_north_facing_is_identity_in_ned() {
        // Nose north in ENU = yaw +90°. In NED/FRD that's the identity attitude.
        let q = level_with_yaw(FRAC_PI_2);
        let q_ned = q_ned_frd_from_q_enu_flu(&q);
        assert!(q_ned.angle() < 1e-12, "{q_ned:?}");
        let back = q_enu_flu_from_q_ned_frd(&q_ned);
        assert!(back.angle_to(&q) < 1e-12);
    }

    #[test]
    fn yaw_conventions_agree() {
        for yaw_ned in [-3.0, -1.0, 0.0, 0.5, 2.0, 3.1] {
            let q_ned = UnitQuaternion::from_euler_angles(0.0, 0.0, yaw_ned);
            let q_enu = q_enu_flu_from_q_ned_frd(&q_ned);
            let y = yaw_enu_of(&q_enu);
            assert!((wrap_pi(y - yaw_enu_from_ned(yaw_ned))).abs() < 1e-9);
            assert!((wrap_pi(yaw_ned_from_enu(y) - yaw_ned)).abs() < 1e-9);
        }
    }
}
