//! Global (WGS-84 latitude/longitude, AMSL altitude) ↔ the sim's local ENU frame around home,
//! for GLOBAL_POSITION_INT, missions, geofences and DO_REPOSITION. A flat-earth (equirectangular)
//! projection on a sphere of radius 6 371 km: over the few kilometres a simulated flight covers
//! it differs from PX4's azimuthal-equidistant projection by well under a millimetre per 100 m.

use crate::config::Home;
use nalgebra::Vector3;

/// Earth radius, m.
const R: f64 = 6_371_000.0;

/// (latitude, longitude) in degrees of the local ENU point `p` (m).
pub fn lat_lon_of(home: &Home, p: &Vector3<f64>) -> (f64, f64) {
    let lat = home.lat_deg + (p.y / R).to_degrees();
    let lon = home.lon_deg + (p.x / (R * home.lat_deg.to_radians().cos())).to_degrees();
    (lat, lon)
}

/// The local (east, north) offset, m, of (`lat_deg`, `lon_deg`).
pub fn east_north_of(home: &Home, lat_deg: f64, lon_deg: f64) -> (f64, f64) {
    let north = (lat_deg - home.lat_deg).to_radians() * R;
    let east = (lon_deg - home.lon_deg).to_radians() * R * home.lat_deg.to_radians().cos();
    (east, north)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trips_and_scales_like_the_earth() {
        let home = Home::default();
        let p = Vector3::new(123.4, -56.7, 0.0);
        let (lat, lon) = lat_lon_of(&home, &p);
        let (e, n) = east_north_of(&home, lat, lon);
        assert!((e - p.x).abs() < 1e-6 && (n - p.y).abs() < 1e-6);
        // One arc-minute of latitude is a nautical mile (1852 m) to within 0.1 %.
        let (_, n) = east_north_of(&home, home.lat_deg + 1.0 / 60.0, home.lon_deg);
        assert!((n - 1852.0).abs() < 2.0, "{n}");
    }
}
