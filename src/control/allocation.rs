//! Thrust/attitude allocation for the position loop (42)–(43).
//!
//! The virtual acceleration `u` (m/s², ENU, net of gravity: `p̈ = u + δ`, the paper's
//! `u_x, u_y, u_z`) is produced by a collective thrust `T` (N) along the body z axis `b3`
//! (body FLU → world ENU rotation `R = [b1 b2 b3]`): `u = R e_z T/m − g e_z`. In ZYX Euler
//! angles (roll φ, pitch θ, yaw ψ; `R = Rz(ψ) Ry(θ) Rx(φ)`) this is Section IV's
//! `u_x = T(cφ cψ sθ + sφ sψ)/m`, `u_y = T(cφ sψ sθ − sφ cψ)/m`, `u_z = (T cφ cθ − m g)/m`.
//!
//! [`allocate`]: `F = m (u + g e_z)` (N). `b3 = F/|F|`, tilted back onto the cone
//! `acos(b3·e_z) ≤ max_tilt` (keeping its azimuth) if needed; if `F` has no horizontal part and
//! points down, `b3 = e_z`. Thrust `T = clamp(F·b3, min, max)`: the projection of `F` on the
//! achievable axis (equal to `|F|` when the tilt is not limited; the least-squares best thrust
//! otherwise). Heading: `b1 = (y_c × b3)/|y_c × b3|`, `y_c = (−sin ψ, cos ψ, 0)`, `b2 = b3 × b1`,
//! so the ZYX yaw of the result is exactly the commanded `ψ` (tilt < 90° keeps this regular).
//! Non-finite `u` (or yaw) gives a level attitude (yaw 0 if yaw is non-finite) with hover thrust
//! `clamp(m g)`, both limit flags set.
//!
//! [`acceleration_from`] inverts it: `u = R e_z T/m − g e_z`.

use super::{ControlError, Vec3, all_finite3, positive};
use nalgebra::{Matrix3, Rotation3, UnitQuaternion};

/// Vehicle limits for [`allocate`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AllocationLimits {
    /// Mass (kg).
    pub mass: f64,
    /// Gravity (m/s²).
    pub gravity: f64,
    /// Largest tilt of `b3` from Up (rad), in `(0, π/2)`.
    pub max_tilt_rad: f64,
    /// Smallest collective thrust (N), `≥ 0`.
    pub min_thrust_n: f64,
    /// Largest collective thrust (N), `> min_thrust_n`.
    pub max_thrust_n: f64,
}

impl AllocationLimits {
    /// The paper's Table 1 vehicle (m = 2 kg, g = 9.8) with a 35° tilt limit and thrust in
    /// `[0, 2 m g]`.
    pub fn paper() -> Self {
        Self {
            mass: 2.0,
            gravity: 9.8,
            max_tilt_rad: 35f64.to_radians(),
            min_thrust_n: 0.0,
            max_thrust_n: 2.0 * 2.0 * 9.8,
        }
    }

    /// Field checks.
    pub fn validate(&self) -> Result<(), ControlError> {
        positive("mass", self.mass)?;
        positive("gravity", self.gravity)?;
        positive("max_tilt_rad", self.max_tilt_rad)?;
        if self.max_tilt_rad >= std::f64::consts::FRAC_PI_2 {
            return Err(ControlError::OutOfRange {
                name: "max_tilt_rad",
                value: self.max_tilt_rad,
                reason: "must be < pi/2",
            });
        }
        if !(self.min_thrust_n.is_finite() && self.min_thrust_n >= 0.0) {
            return Err(ControlError::OutOfRange {
                name: "min_thrust_n",
                value: self.min_thrust_n,
                reason: "must be finite and >= 0",
            });
        }
        if !(self.max_thrust_n.is_finite() && self.max_thrust_n > self.min_thrust_n) {
            return Err(ControlError::OutOfRange {
                name: "max_thrust_n",
                value: self.max_thrust_n,
                reason: "must be finite and > min_thrust_n",
            });
        }
        Ok(())
    }
}

/// Attitude and collective thrust command.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AttitudeThrust {
    /// Rotation body FLU → world ENU.
    pub q_enu_flu: UnitQuaternion<f64>,
    /// Collective thrust (N), along body +z.
    pub thrust_n: f64,
    /// The tilt limit was active (the horizontal acceleration is not achieved exactly).
    pub tilt_limited: bool,
    /// The thrust was clamped to `[min_thrust_n, max_thrust_n]`.
    pub thrust_limited: bool,
}

/// `min(max(x, lo), hi)` without panicking on bad bounds.
fn clamp_soft(x: f64, lo: f64, hi: f64) -> f64 {
    x.max(lo).min(hi)
}

/// Virtual acceleration `u` (m/s², ENU) and yaw (rad, ENU) → thrust and attitude. See the
/// module docs for the exact choices.
pub fn allocate(u: &Vec3, yaw_enu: f64, lim: &AllocationLimits) -> AttitudeThrust {
    let yaw = if yaw_enu.is_finite() { yaw_enu } else { 0.0 };
    let hover = lim.mass * lim.gravity;
    if !all_finite3(u) {
        return AttitudeThrust {
            q_enu_flu: UnitQuaternion::from_euler_angles(0.0, 0.0, yaw),
            thrust_n: clamp_soft(hover, lim.min_thrust_n, lim.max_thrust_n),
            tilt_limited: true,
            thrust_limited: true,
        };
    }
    let f = (u + Vec3::new(0.0, 0.0, lim.gravity)) * lim.mass;
    let fh = (f.x * f.x + f.y * f.y).sqrt();
    let (st, ct) = lim.max_tilt_rad.sin_cos();
    let mut tilt_limited = false;
    let b3 = if fh < 1e-12 * (1.0 + f.z.abs()) {
        if f.z < 0.0 {
            tilt_limited = true;
        }
        Vec3::z()
    } else {
        let n = f.norm();
        // tilt > max ⇔ f.z/|F| < cos(max)
        if f.z < ct * n {
            tilt_limited = true;
            Vec3::new(st * f.x / fh, st * f.y / fh, ct)
        } else {
            f / n
        }
    };
    let t_raw = f.dot(&b3);
    let thrust_n = clamp_soft(t_raw, lim.min_thrust_n, lim.max_thrust_n);
    let thrust_limited = thrust_n != t_raw;
    let yc = Vec3::new(-yaw.sin(), yaw.cos(), 0.0);
    let b1 = yc.cross(&b3).normalize();
    let b2 = b3.cross(&b1);
    let rot = Rotation3::from_matrix_unchecked(Matrix3::from_columns(&[b1, b2, b3]));
    AttitudeThrust {
        q_enu_flu: UnitQuaternion::from_rotation_matrix(&rot),
        thrust_n,
        tilt_limited,
        thrust_limited,
    }
}

/// The acceleration an attitude/thrust produces: `R e_z T/m − g e_z` (m/s², ENU).
pub fn acceleration_from(att: &AttitudeThrust, mass: f64, gravity: f64) -> Vec3 {
    att.q_enu_flu * Vec3::z() * (att.thrust_n / mass) - Vec3::new(0.0, 0.0, gravity)
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn lim() -> AllocationLimits {
        AllocationLimits::paper()
    }

    fn tilt_of(att: &AttitudeThrust) -> f64 {
        (att.q_enu_flu * Vec3::z()).z.clamp(-1.0, 1.0).acos()
    }

    #[test]
    fn hover_is_level_and_mg() {
        for yaw in [0.0, 1.0, -2.5, 3.0] {
            let a = allocate(&Vec3::zeros(), yaw, &lim());
            let (r, p, y) = a.q_enu_flu.euler_angles();
            assert!(r.abs() < 1e-12 && p.abs() < 1e-12, "roll {r} pitch {p}");
            assert!((y - yaw).abs() < 1e-12);
            assert!((a.thrust_n - 2.0 * 9.8).abs() < 1e-12);
            assert!(!a.tilt_limited && !a.thrust_limited);
        }
    }

    #[test]
    fn non_finite_input_gives_level_hover() {
        for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
            for u in [
                Vec3::new(bad, 0.0, 0.0),
                Vec3::new(0.0, bad, 0.0),
                Vec3::new(0.0, 0.0, bad),
            ] {
                let a = allocate(&u, 0.3, &lim());
                assert!(a.thrust_n.is_finite() && a.tilt_limited && a.thrust_limited);
                assert!(tilt_of(&a) < 1e-12);
                assert!(
                    acceleration_from(&a, 2.0, 9.8)
                        .iter()
                        .all(|x| x.is_finite())
                );
            }
            let a = allocate(&Vec3::new(1.0, 0.0, 0.0), bad, &lim());
            assert!(a.q_enu_flu.coords.iter().all(|x| x.is_finite()));
        }
    }

    #[test]
    fn free_fall_command_is_level_min_thrust() {
        let a = allocate(&Vec3::new(0.0, 0.0, -20.0), 0.0, &lim());
        assert!(tilt_of(&a) < 1e-12 && a.thrust_n == 0.0 && a.thrust_limited);
    }

    #[test]
    fn limits_validation() {
        assert!(lim().validate().is_ok());
        let mut l = lim();
        l.max_tilt_rad = 1.6;
        assert!(matches!(
            l.validate(),
            Err(ControlError::OutOfRange {
                name: "max_tilt_rad",
                ..
            })
        ));
        let mut l = lim();
        l.mass = 0.0;
        assert!(matches!(
            l.validate(),
            Err(ControlError::NonPositive { name: "mass", .. })
        ));
        let mut l = lim();
        l.max_thrust_n = l.min_thrust_n;
        assert!(l.validate().is_err());
    }

    proptest! {
        /// Within the limits, acceleration_from(allocate(u)) = u and the yaw is the commanded one.
        #[test]
        fn round_trip_within_limits(ux in -4.0..4.0f64, uy in -4.0..4.0f64, uz in -4.0..8.0f64, yaw in -3.1..3.1f64) {
            let u = Vec3::new(ux, uy, uz);
            let l = lim();
            let a = allocate(&u, yaw, &l);
            let f = (u + Vec3::new(0.0, 0.0, l.gravity)) * l.mass;
            let within = f.z > 0.0 && (f.x.hypot(f.y) / f.z).atan() < l.max_tilt_rad - 1e-9
                && f.norm() < l.max_thrust_n && f.norm() > l.min_thrust_n;
            if within {
                prop_assert!(!a.tilt_limited && !a.thrust_limited);
                let back = acceleration_from(&a, l.mass, l.gravity);
                prop_assert!((back - u).norm() < 1e-9, "{:?} vs {:?}", back, u);
                let (_, _, y) = a.q_enu_flu.euler_angles();
                let dy = (y - yaw + std::f64::consts::PI).rem_euclid(2.0 * std::f64::consts::PI) - std::f64::consts::PI;
                prop_assert!(dy.abs() < 1e-9);
            }
        }

        /// Tilt and thrust limits always hold; outputs are finite.
        #[test]
        fn limits_hold(ux in -100.0..100.0f64, uy in -100.0..100.0f64, uz in -100.0..100.0f64, yaw in -10.0..10.0f64) {
            let l = lim();
            let a = allocate(&Vec3::new(ux, uy, uz), yaw, &l);
            prop_assert!(tilt_of(&a) <= l.max_tilt_rad + 1e-9);
            prop_assert!(a.thrust_n >= l.min_thrust_n && a.thrust_n <= l.max_thrust_n);
            prop_assert!(acceleration_from(&a, l.mass, l.gravity).iter().all(|x| x.is_finite()));
            // Tilt-limited: the horizontal direction of the command is kept.
            let f = Vec3::new(ux, uy, uz + l.gravity);
            let b3 = a.q_enu_flu * Vec3::z();
            if f.x.hypot(f.y) > 1e-6 {
                let cross = f.x * b3.y - f.y * b3.x;
                prop_assert!(cross.abs() < 1e-9 * f.norm().max(1.0));
                prop_assert!(f.x * b3.x + f.y * b3.y >= 0.0);
            }
        }

        /// Section IV's u_x, u_y, u_z formulas (ZYX roll φ, pitch θ, yaw ψ, ENU) equal
        /// acceleration_from for the same attitude and thrust.
        #[test]
        fn paper_formulas_match(phi in -1.0..1.0f64, theta in -1.0..1.0f64, psi in -3.1..3.1f64, t in 0.0..50.0f64) {
            let (m, g) = (2.0, 9.8);
            let att = AttitudeThrust {
                q_enu_flu: UnitQuaternion::from_euler_angles(phi, theta, psi),
                thrust_n: t,
                tilt_limited: false,
                thrust_limited: false,
            };
            let a = acceleration_from(&att, m, g);
            let (sf, cf) = phi.sin_cos();
            let (st, ct) = theta.sin_cos();
            let (sp, cp) = psi.sin_cos();
            let ux = t * (cf * cp * st + sf * sp) / m;
            let uy = t * (cf * sp * st - sf * cp) / m;
            let uz = (t * cf * ct - m * g) / m;
            prop_assert!((a - Vec3::new(ux, uy, uz)).norm() < 1e-12);
        }
    }
}
