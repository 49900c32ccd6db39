//! A small PX4-like multicopter position controller (mc_pos_control's cascade), used by the
//! emulated flight modes: position P → velocity PID → acceleration → thrust vector → attitude.
//!
//! Frame: world ENU (x east, y north, z up), like the physics. Setpoints are per axis;
//! `None` means "not set" (PX4's NaN). Defaults are PX4's parameter defaults.

use crate::frames::wrap_pi;
use crate::quadrotor::{AttitudeCommand, QuadConfig, QuadState};
use nalgebra::{Matrix3, Rotation3, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

/// Gains and limits (PX4 names in the docs).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PosControlParams {
    /// MPC_XY_P, 1/s.
    pub xy_p: f64,
    /// MPC_Z_P, 1/s.
    pub z_p: f64,
    /// MPC_XY_VEL_P_ACC, 1/s.
    pub xy_vel_p: f64,
    /// MPC_XY_VEL_I_ACC, 1/s².
    pub xy_vel_i: f64,
    /// MPC_XY_VEL_D_ACC, dimensionless.
    pub xy_vel_d: f64,
    /// MPC_Z_VEL_P_ACC, 1/s.
    pub z_vel_p: f64,
    /// MPC_Z_VEL_I_ACC, 1/s².
    pub z_vel_i: f64,
    /// MPC_Z_VEL_D_ACC.
    pub z_vel_d: f64,
    /// MPC_XY_VEL_MAX, m/s.
    pub xy_vel_max: f64,
    /// MPC_Z_VEL_MAX_UP, m/s.
    pub z_vel_max_up: f64,
    /// MPC_Z_VEL_MAX_DN, m/s.
    pub z_vel_max_dn: f64,
    /// MPC_TILTMAX_AIR, deg.
    pub tilt_max_deg: f64,
    /// MPC_THR_MIN (normalized).
    pub thr_min: f64,
    /// MPC_THR_MAX (normalized).
    pub thr_max: f64,
    /// MPC_YAWRAUTO_MAX, deg/s: yaw setpoint slew.
    pub yaw_rate_max_deg: f64,
}

impl Default for PosControlParams {
    fn default() -> Self {
        PosControlParams {
            xy_p: 0.95,
            z_p: 1.0,
            xy_vel_p: 1.8,
            xy_vel_i: 0.4,
            xy_vel_d: 0.2,
            z_vel_p: 4.0,
            z_vel_i: 2.0,
            z_vel_d: 0.0,
            xy_vel_max: 12.0,
            z_vel_max_up: 3.0,
            z_vel_max_dn: 1.5,
            tilt_max_deg: 45.0,
            thr_min: 0.12,
            thr_max: 1.0,
            yaw_rate_max_deg: 45.0,
        }
    }
}

/// A position-controller gain or limit out of range ([`PosControlParams::validate`]); the
/// message starts with the field's name, so a caller can put the table's path in front.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum PosControlError {
    /// A gain or limit that must be positive is not.
    #[error("{field} must be > 0, got {value}")]
    NotPositive {
        /// The field (`xy_p`, `z_vel_max_up`, …).
        field: &'static str,
        /// Its value.
        value: f64,
    },
    /// A gain that must not be negative is.
    #[error("{field} must be >= 0, got {value}")]
    Negative {
        /// The field (`xy_vel_i`, …).
        field: &'static str,
        /// Its value.
        value: f64,
    },
    /// The tilt limit is not inside (0, 90) degrees.
    #[error("tilt_max_deg must be in (0, 90) deg, got {0}")]
    TiltMax(f64),
    /// The thrust limits are out of order or outside 0..1.
    #[error("thr_min and thr_max must satisfy 0 <= thr_min < thr_max <= 1, got {min} and {max}")]
    ThrustRange {
        /// MPC_THR_MIN.
        min: f64,
        /// MPC_THR_MAX.
        max: f64,
    },
}

impl PosControlParams {
    /// Checks every gain and limit; messages name the field and the reason.
    pub fn validate(&self) -> Result<(), PosControlError> {
        let positive = [
            ("xy_p", self.xy_p),
            ("z_p", self.z_p),
            ("xy_vel_p", self.xy_vel_p),
            ("z_vel_p", self.z_vel_p),
            ("xy_vel_max", self.xy_vel_max),
            ("z_vel_max_up", self.z_vel_max_up),
            ("z_vel_max_dn", self.z_vel_max_dn),
            ("yaw_rate_max_deg", self.yaw_rate_max_deg),
        ];
        for (field, value) in positive {
            if !(value.is_finite() && value > 0.0) {
                return Err(PosControlError::NotPositive { field, value });
            }
        }
        let non_negative = [
            ("xy_vel_i", self.xy_vel_i),
            ("xy_vel_d", self.xy_vel_d),
            ("z_vel_i", self.z_vel_i),
            ("z_vel_d", self.z_vel_d),
        ];
        for (field, value) in non_negative {
            if !(value.is_finite() && value >= 0.0) {
                return Err(PosControlError::Negative { field, value });
            }
        }
        if !(self.tilt_max_deg.is_finite() && self.tilt_max_deg > 0.0 && self.tilt_max_deg < 90.0) {
            return Err(PosControlError::TiltMax(self.tilt_max_deg));
        }
        if !(self.thr_min.is_finite()
            && self.thr_max.is_finite()
            && 0.0 <= self.thr_min
            && self.thr_min < self.thr_max
            && self.thr_max <= 1.0)
        {
            return Err(PosControlError::ThrustRange {
                min: self.thr_min,
                max: self.thr_max,
            });
        }
        Ok(())
    }
}

/// A trajectory setpoint, ENU; `None` = not set.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct TrajectorySetpoint {
    /// Position, m.
    pub pos: [Option<f64>; 3],
    /// Velocity (feed-forward when a position is set), m/s.
    pub vel: [Option<f64>; 3],
    /// Acceleration (feed-forward), m/s².
    pub acc: [Option<f64>; 3],
    /// Yaw, rad, ENU.
    pub yaw: Option<f64>,
    /// Yaw rate, rad/s (counter-clockwise seen from above).
    pub yaw_rate: Option<f64>,
}

impl TrajectorySetpoint {
    /// Hold the position `p` with yaw `yaw`.
    pub fn hold(p: &Vector3<f64>, yaw: f64) -> Self {
        TrajectorySetpoint {
            pos: [Some(p.x), Some(p.y), Some(p.z)],
            yaw: Some(yaw),
            ..Self::default()
        }
    }
}

/// The controller's memory (integrator, derivative, yaw).
#[derive(Clone, Debug, Default)]
pub struct PositionController {
    /// Parameters.
    pub params: PosControlParams,
    vel_int: Vector3<f64>,
    prev_vel: Option<Vector3<f64>>,
    yaw_sp: Option<f64>,
}

impl PositionController {
    /// A controller with `params`.
    pub fn new(params: PosControlParams) -> Self {
        PositionController {
            params,
            ..Self::default()
        }
    }

    /// Forgets integrator and derivative state (on mode changes, landing).
    pub fn reset(&mut self) {
        self.vel_int = Vector3::zeros();
        self.prev_vel = None;
        self.yaw_sp = None;
    }

    /// One update: the attitude/thrust command that tracks `sp` from `state`. `hover` is the
    /// normalized hover thrust the controller assumes (MPC_THR_HOVER); `quad` maps normalized
    /// thrust ↔ newtons.
    pub fn update(
        &mut self,
        state: &QuadState,
        sp: &TrajectorySetpoint,
        hover: f64,
        quad: &QuadConfig,
        dt: f64,
    ) -> AttitudeCommand {
        let p = &self.params;
        let g = quad.params.gravity;
        // Position P → velocity setpoint (+ feed-forward).
        let kp = [p.xy_p, p.xy_p, p.z_p];
        let mut vel_sp = [None; 3];
        for i in 0..3 {
            let ff = sp.vel[i];
            vel_sp[i] = match sp.pos[i] {
                Some(x) => Some(kp[i] * (x - state.p[i]) + ff.unwrap_or(0.0)),
                None => ff,
            };
        }
        // Velocity limits.
        if let (Some(vx), Some(vy)) = (vel_sp[0], vel_sp[1]) {
            let n = (vx * vx + vy * vy).sqrt();
            if n > p.xy_vel_max {
                vel_sp[0] = Some(vx * p.xy_vel_max / n);
                vel_sp[1] = Some(vy * p.xy_vel_max / n);
            }
        }
        if let Some(vz) = vel_sp[2] {
            vel_sp[2] = Some(vz.clamp(-p.z_vel_max_dn, p.z_vel_max_up));
        }
        // Velocity PID → acceleration setpoint.
        let acc_dot = match self.prev_vel {
            Some(pv) if dt > 0.0 => (state.v - pv) / dt,
            _ => Vector3::zeros(),
        };
        self.prev_vel = Some(state.v);
        let (kv, ki, kd) = (
            [p.xy_vel_p, p.xy_vel_p, p.z_vel_p],
            [p.xy_vel_i, p.xy_vel_i, p.z_vel_i],
            [p.xy_vel_d, p.xy_vel_d, p.z_vel_d],
        );
        let mut acc = Vector3::zeros();
        for i in 0..3 {
            let a_ff = sp.acc[i].unwrap_or(0.0);
            acc[i] = match vel_sp[i] {
                Some(v) => {
                    let e = v - state.v[i];
                    self.vel_int[i] += ki[i] * e * dt;
                    let lim = if i == 2 { g } else { 3.0 };
                    self.vel_int[i] = self.vel_int[i].clamp(-lim, lim);
                    kv[i] * e + self.vel_int[i] - kd[i] * acc_dot[i] + a_ff
                }
                None => a_ff,
            };
        }
        // Acceleration → thrust vector (specific force), tilt-limited, vertical first.
        let mut f = acc + Vector3::new(0.0, 0.0, g);
        f.z = f.z.max(0.1 * g);
        let tilt_max = p.tilt_max_deg.to_radians();
        let horiz = (f.x * f.x + f.y * f.y).sqrt();
        let horiz_max = f.z * tilt_max.tan();
        if horiz > horiz_max {
            f.x *= horiz_max / horiz;
            f.y *= horiz_max / horiz;
        }
        // Collective: the newtons that the assumed hover thrust says this specific force needs.
        let weight_n = quad.thrust_to_newtons(hover);
        let newtons = f.norm() / g * weight_n;
        let thrust = quad.newtons_to_thrust(newtons).clamp(p.thr_min, p.thr_max);
        // Yaw: setpoint, integrated yaw rate, or hold the current heading.
        let current_yaw = crate::frames::yaw_enu_of(&state.q);
        let yaw_target = sp.yaw.or(self.yaw_sp).unwrap_or(current_yaw);
        let prev = self.yaw_sp.unwrap_or(current_yaw);
        let max_step = p.yaw_rate_max_deg.to_radians() * dt;
        let mut yaw = prev + wrap_pi(yaw_target - prev).clamp(-max_step, max_step);
        if sp.yaw.is_none()
            && let Some(r) = sp.yaw_rate
        {
            yaw = prev + r * dt;
        }
        let yaw = wrap_pi(yaw);
        self.yaw_sp = Some(yaw);
        AttitudeCommand {
            q: attitude_from_body_z(&f, yaw),
            thrust,
            body_rates: None,
        }
    }
}

/// The FLU→ENU attitude whose body z axis is along `f` and whose heading is `yaw` (ENU):
/// PX4's `bodyzToAttitude`.
pub fn attitude_from_body_z(f: &Vector3<f64>, yaw: f64) -> UnitQuaternion<f64> {
    let bz = if f.norm() > 1e-9 {
        f.normalize()
    } else {
        Vector3::z()
    };
    // PX4: y_C = the horizontal axis 90° left of the heading; body x = y_C × body z.
    let y_c = Vector3::new(-yaw.sin(), yaw.cos(), 0.0);
    let mut bx = y_c.cross(&bz);
    if bx.norm() < 1e-6 {
        bx = Vector3::new(yaw.cos(), yaw.sin(), 0.0);
    }
    let bx = bx.normalize();
    let by = bz.cross(&bx);
    let m = Matrix3::from_columns(&[bx, by, bz]);
    UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(m))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::disturbance::Disturbance;
    use crate::quadrotor::{AttitudeModelKind, InitialState, Quadrotor};

    fn fly(kind: AttitudeModelKind, d: Disturbance, target: [f64; 3], secs: f64) -> QuadState {
        let cfg = QuadConfig {
            attitude: kind,
            ..QuadConfig::default()
        };
        let mut q = Quadrotor::new(
            cfg.clone(),
            &d,
            &InitialState {
                position: [0.0, 0.0, 2.0],
                ..InitialState::default()
            },
        )
        .unwrap();
        let mut pc = PositionController::new(PosControlParams::default());
        let sp = TrajectorySetpoint::hold(&Vector3::from(target), 0.3);
        let n = (secs / cfg.dt) as usize;
        for k in 0..n {
            if k % 4 == 0 {
                let c = pc.update(q.state(), &sp, 0.5, &cfg, 4.0 * cfg.dt);
                q.set_command(c);
            }
            q.step();
        }
        *q.state()
    }

    #[test]
    fn holds_a_position_against_a_constant_wind() {
        for kind in [AttitudeModelKind::Ideal, AttitudeModelKind::RigidBody] {
            let s = fly(
                kind,
                Disturbance::Constant {
                    force: [2.0, -1.0, 0.5],
                },
                [3.0, -2.0, 5.0],
                30.0,
            );
            assert!(
                (s.p - Vector3::new(3.0, -2.0, 5.0)).norm() < 0.05,
                "{kind:?} {:?}",
                s.p
            );
            let yaw = crate::frames::yaw_enu_of(&s.q);
            assert!((yaw - 0.3).abs() < 0.02, "{kind:?} yaw {yaw}");
        }
    }

    #[test]
    fn body_z_attitude_points_thrust_and_heading() {
        let f = Vector3::new(1.0, 0.5, 9.8);
        let q = attitude_from_body_z(&f, 1.0);
        assert!((q * Vector3::z() - f.normalize()).norm() < 1e-12);
        assert!((crate::frames::yaw_enu_of(&q) - 1.0).abs() < 0.1);
    }
}
