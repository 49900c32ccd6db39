//! The one place where the controller's frames meet MAVLink's.
//!
//! - Controller (crate `control`): world **ENU** (x East, y North, z Up), body **FLU**
//!   (x forward, y left, z up); yaw ψ_enu measured from East, counter-clockwise about Up.
//! - MAVLink / PX4: world **NED** (x North, y East, z Down), body **FRD** (x forward, y right,
//!   z down); yaw ψ_ned measured from North, clockwise seen from above.
//!
//! Positions and velocities: `v_ned = [v_enu.y, v_enu.x, −v_enu.z]` (its own inverse).
//! Yaw: `ψ_ned = π/2 − ψ_enu` (and back), wrapped to (−π, π].
//! Attitude: `q_ned_frd = q_ned_enu · q_enu_flu · q_flu_frd`, where `q_ned_enu` is the rotation
//! by π about (x+y)/√2 and `q_flu_frd` the rotation by π about x. MAVLink carries quaternions
//! as `[w, x, y, z]` (Hamilton), rotating body-frame vectors into the world frame.
//! Thrust: PX4 wants a normalized collective `0..1`; with a linear thrust curve,
//! `max_thrust_n = m·g / hover_thrust` and `normalized = thrust_n / max_thrust_n`.

use nalgebra::{Quaternion, UnitQuaternion};
use std::f64::consts::{FRAC_1_SQRT_2, FRAC_PI_2, PI};

use crate::control::Vec3 as V3;

/// NED → ENU (and ENU → NED: the swap-and-negate map is its own inverse).
#[inline]
pub fn enu_from_ned(v_ned: &V3) -> V3 {
    V3::new(v_ned.y, v_ned.x, -v_ned.z)
}

/// ENU → NED.
#[inline]
pub fn ned_from_enu(v_enu: &V3) -> V3 {
    V3::new(v_enu.y, v_enu.x, -v_enu.z)
}

/// Wrap an angle to (−π, π].
#[inline]
pub fn wrap_pi(a: f64) -> f64 {
    let mut w = (a + PI).rem_euclid(2.0 * PI) - PI;
    if w <= -PI {
        w += 2.0 * PI;
    }
    w
}

/// ψ_ned = π/2 − ψ_enu, wrapped.
#[inline]
pub fn yaw_ned_from_enu(yaw_enu: f64) -> f64 {
    wrap_pi(FRAC_PI_2 - yaw_enu)
}

/// ψ_enu = π/2 − ψ_ned, wrapped.
#[inline]
pub fn yaw_enu_from_ned(yaw_ned: f64) -> f64 {
    wrap_pi(FRAC_PI_2 - yaw_ned)
}

/// Rotation taking ENU coordinates to NED coordinates (π about (x+y)/√2).
pub fn q_ned_enu() -> UnitQuaternion<f64> {
    UnitQuaternion::new_unchecked(Quaternion::new(0.0, FRAC_1_SQRT_2, FRAC_1_SQRT_2, 0.0))
}

/// Rotation taking FRD coordinates to FLU coordinates (π about x).
pub fn q_flu_frd() -> UnitQuaternion<f64> {
    UnitQuaternion::new_unchecked(Quaternion::new(0.0, 1.0, 0.0, 0.0))
}

/// Attitude body FLU → world ENU (the controller's) to body FRD → world NED (MAVLink's).
pub fn q_ned_frd_from_enu_flu(q_enu_flu: &UnitQuaternion<f64>) -> UnitQuaternion<f64> {
    q_ned_enu() * q_enu_flu * q_flu_frd()
}

/// Attitude body FRD → world NED to body FLU → world ENU.
pub fn q_enu_flu_from_ned_frd(q_ned_frd: &UnitQuaternion<f64>) -> UnitQuaternion<f64> {
    q_ned_enu().inverse() * q_ned_frd * q_flu_frd().inverse()
}

/// MAVLink order `[w, x, y, z]` (nalgebra stores `[i, j, k, w]`).
pub fn to_mavlink_q(q: &UnitQuaternion<f64>) -> [f32; 4] {
    // Canonical sign (w ≥ 0) so logs are comparable; q and −q are the same rotation.
    let q = if q.w < 0.0 {
        -q.into_inner()
    } else {
        q.into_inner()
    };
    [q.w as f32, q.i as f32, q.j as f32, q.k as f32]
}

/// From MAVLink `[w, x, y, z]`; `None` if not finite or far from unit norm.
pub fn from_mavlink_q(q: [f32; 4]) -> Option<UnitQuaternion<f64>> {
    let raw = Quaternion::new(q[0] as f64, q[1] as f64, q[2] as f64, q[3] as f64);
    let n = raw.norm();
    if !n.is_finite() || (n - 1.0).abs() > 0.1 {
        return None;
    }
    Some(UnitQuaternion::from_quaternion(raw))
}

/// MAVLink ATTITUDE's Euler angles (rad: roll, pitch, yaw of body FRD relative to NED, the
/// ZYX convention) as MAVLink's body FRD → NED quaternion; `None` if any is not finite.
pub fn q_ned_frd_from_euler(roll: f32, pitch: f32, yaw: f32) -> Option<UnitQuaternion<f64>> {
    let (r, p, y) = (roll as f64, pitch as f64, yaw as f64);
    (r.is_finite() && p.is_finite() && y.is_finite())
        .then(|| UnitQuaternion::from_euler_angles(r, p, y))
}

/// ENU yaw (rad from East, CCW) of a body FLU → ENU attitude: the heading of the body x axis.
pub fn yaw_of_enu_flu(q: &UnitQuaternion<f64>) -> f64 {
    let fwd = q * V3::x();
    fwd.y.atan2(fwd.x)
}

/// Full-scale thrust (N) of a linear thrust curve whose hover thrust is `hover` (0..1) at mass
/// `mass` (kg) and gravity `g` (m/s²): `m·g / hover`.
pub fn max_thrust_from_hover(mass: f64, g: f64, hover: f64) -> f64 {
    mass * g / hover
}

/// Normalized collective thrust `thrust_n / max_thrust_n`, clamped to `[0, 1]` (0 if not finite).
pub fn normalized_thrust(thrust_n: f64, max_thrust_n: f64) -> f32 {
    let t = thrust_n / max_thrust_n;
    if t.is_finite() {
        t.clamp(0.0, 1.0) as f32
    } else {
        0.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    fn close_rot(a: &UnitQuaternion<f64>, b: &UnitQuaternion<f64>) -> bool {
        a.angle_to(b) < 1e-9
    }

    #[test]
    fn positions_and_velocities() {
        let p_enu = V3::new(1.0, 2.0, 3.0); // 1 m east, 2 m north, 3 m up
        let p_ned = ned_from_enu(&p_enu);
        assert_eq!(p_ned, V3::new(2.0, 1.0, -3.0));
        assert_eq!(enu_from_ned(&p_ned), p_enu);
        // climbing at 1 m/s is vz_ned = −1
        assert_eq!(ned_from_enu(&V3::new(0.0, 0.0, 1.0)).z, -1.0);
    }

    #[test]
    fn yaw_mapping() {
        assert_relative_eq!(yaw_ned_from_enu(0.0), FRAC_PI_2); // facing East
        assert_relative_eq!(yaw_ned_from_enu(FRAC_PI_2), 0.0); // facing North
        assert_relative_eq!(yaw_ned_from_enu(PI).abs(), FRAC_PI_2); // West = −π/2 NED
        assert_relative_eq!(yaw_ned_from_enu(PI), -FRAC_PI_2);
        for k in -20..20 {
            let y = k as f64 * 0.37;
            assert_relative_eq!(
                wrap_pi(yaw_enu_from_ned(yaw_ned_from_enu(y)) - y),
                0.0,
                epsilon = 1e-12
            );
            let w = wrap_pi(y);
            assert!(w > -PI && w <= PI);
        }
    }

    #[test]
    fn frame_rotations_map_axes() {
        // East in ENU is y in NED; Up is −z.
        assert_relative_eq!(q_ned_enu() * V3::x(), V3::y(), epsilon = 1e-12);
        assert_relative_eq!(q_ned_enu() * V3::z(), -V3::z(), epsilon = 1e-12);
        // FRD right (y) is FLU −y; FRD down is FLU −z.
        assert_relative_eq!(q_flu_frd() * V3::y(), -V3::y(), epsilon = 1e-12);
        assert_relative_eq!(q_flu_frd() * V3::z(), -V3::z(), epsilon = 1e-12);
    }

    #[test]
    fn level_attitudes() {
        // Level, facing East (ψ_enu = 0) ⇒ NED yaw π/2, no roll/pitch.
        let q = q_ned_frd_from_enu_flu(&UnitQuaternion::identity());
        let (r, p, y) = q.euler_angles();
        assert_relative_eq!(r, 0.0, epsilon = 1e-12);
        assert_relative_eq!(p, 0.0, epsilon = 1e-12);
        assert_relative_eq!(y, FRAC_PI_2, epsilon = 1e-12);
        // Level, facing North (ψ_enu = π/2) ⇒ identity in NED/FRD.
        let q = q_ned_frd_from_enu_flu(&UnitQuaternion::from_euler_angles(0.0, 0.0, FRAC_PI_2));
        assert!(close_rot(&q, &UnitQuaternion::identity()));
        let m = to_mavlink_q(&q);
        assert!((m[0] - 1.0).abs() < 1e-6 && m[1..].iter().all(|c| c.abs() < 1e-6));
    }

    #[test]
    fn tilted_attitude_keeps_thrust_direction_and_yaw() {
        // Any ENU/FLU attitude: its thrust axis (body up) in ENU must equal the NED/FRD
        // attitude's thrust axis (−body z) mapped to ENU; yaw must follow ψ_ned = π/2 − ψ_enu.
        for (roll, pitch, yaw) in [(0.2, -0.1, 0.3), (-0.4, 0.3, -2.5), (0.05, 0.5, 3.0)] {
            let q_enu = UnitQuaternion::from_euler_angles(roll, pitch, yaw);
            let q_ned = q_ned_frd_from_enu_flu(&q_enu);
            let up_enu = q_enu * V3::z();
            let up_from_ned = enu_from_ned(&(q_ned * -V3::z()));
            assert_relative_eq!(up_enu, up_from_ned, epsilon = 1e-12);
            let fwd_enu = q_enu * V3::x();
            let fwd_from_ned = enu_from_ned(&(q_ned * V3::x()));
            assert_relative_eq!(fwd_enu, fwd_from_ned, epsilon = 1e-12);
            assert!(close_rot(&q_enu_flu_from_ned_frd(&q_ned), &q_enu));
            // small tilts: NED yaw from the Euler angles matches π/2 − ψ_enu
            let (_, _, y_ned) = q_ned.euler_angles();
            assert_relative_eq!(
                wrap_pi(y_ned - yaw_ned_from_enu(yaw_of_enu_flu(&q_enu))),
                0.0,
                epsilon = 0.15
            );
        }
    }

    #[test]
    fn mavlink_quaternion_order() {
        let q = UnitQuaternion::from_euler_angles(0.1, 0.2, 0.3);
        let m = to_mavlink_q(&q);
        assert_relative_eq!(m[0] as f64, q.w, epsilon = 1e-6);
        assert_relative_eq!(m[1] as f64, q.i, epsilon = 1e-6);
        assert_relative_eq!(m[3] as f64, q.k, epsilon = 1e-6);
        let back = from_mavlink_q(m).unwrap();
        assert!(back.angle_to(&q) < 1e-6);
        assert!(from_mavlink_q([f32::NAN, 0.0, 0.0, 0.0]).is_none());
        assert!(from_mavlink_q([0.0, 0.0, 0.0, 0.0]).is_none());
        // −q is sent as +q
        let neg = UnitQuaternion::new_unchecked(-q.into_inner());
        assert_eq!(to_mavlink_q(&neg), m);
    }

    #[test]
    fn euler_attitude_is_the_zyx_rotation_of_body_frd_in_ned() {
        // Level, heading East (yaw 90° in NED): body x points East.
        let q = q_ned_frd_from_euler(0.0, 0.0, std::f32::consts::FRAC_PI_2).unwrap();
        assert_relative_eq!(q * V3::x(), V3::new(0.0, 1.0, 0.0), epsilon = 1e-6);
        // Nose up 10°, heading North: body x points North and up (NED z negative).
        let p = 10f32.to_radians();
        let q = q_ned_frd_from_euler(0.0, p, 0.0).unwrap();
        let fwd = q * V3::x();
        assert_relative_eq!(fwd.z, -(p as f64).sin(), epsilon = 1e-6);
        // Right wing down 5°: body y (right) points down.
        let r = 5f32.to_radians();
        let q = q_ned_frd_from_euler(r, 0.0, 0.0).unwrap();
        assert_relative_eq!((q * V3::y()).z, (r as f64).sin(), epsilon = 1e-6);
        // The same rotation as from the quaternion ATTITUDE_QUATERNION would carry.
        let q = q_ned_frd_from_euler(0.1, -0.2, 2.5).unwrap();
        let back = from_mavlink_q(to_mavlink_q(&q)).unwrap();
        assert!(q.angle_to(&back) < 1e-6, "f32 round trip");
        assert!(q_ned_frd_from_euler(f32::NAN, 0.0, 0.0).is_none());
    }

    #[test]
    fn thrust_normalization() {
        let max = max_thrust_from_hover(2.0, 9.8, 0.5);
        assert_relative_eq!(max, 39.2);
        assert_relative_eq!(normalized_thrust(19.6, max) as f64, 0.5, epsilon = 1e-6);
        assert_eq!(normalized_thrust(100.0, max), 1.0);
        assert_eq!(normalized_thrust(-1.0, max), 0.0);
        assert_eq!(normalized_thrust(f64::NAN, max), 0.0);
    }
}
