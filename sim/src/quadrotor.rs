//! The simulated quadrotor: the paper's translational dynamics (42) (via [`crate::plant`]),
//! an attitude model, a thrust curve and ground contact. Sans-IO, stepped with a fixed `dt`.
//!
//! Frames: world ENU (x east, y north, z up), body FLU (x forward, y left, z up). The thrust
//! acts along body +z: F = R(q)·[0, 0, T] (N, ENU), exactly the `H u_p` of (42).
//!
//! One step of length dt (1 ms by default):
//! 1. the thrust force F is computed from the attitude at the start of the step and held;
//! 2. the translation (p, v) is advanced with RK4 ([`PointMass::step_rk4`]), d(t) evaluated at
//!    the RK4 sub-points;
//! 3. the attitude is advanced by its model: `ideal` (q = q_cmd), `first-order` (exact
//!    exponential approach with time constant τ along the geodesic), or `rigid-body` (Euler's
//!    equations with inertia J, a PX4-like attitude P → rate PI controller at the step rate and a
//!    quad-X mixer with per-motor thrust limits; RK4 on (q, ω)), or `px4` (PX4 v1.17's inner loop
//!    as an offboard client sees it, identified on real PX4 SITL by `scripts/px4_identify.py`:
//!    the attitude follows the command, `delay_s` late, as the second-order response
//!    `ω_n² / (s² + 2ζω_n s + ω_n²)` on the rotation vector to the target, and the collective
//!    thrust follows as a first-order lag `thrust_tau_s`; see [`Px4InnerLoop`]), or `fast-pd`
//!    (a Gazebo/rotorpy-like vehicle unlike PX4 SIH: the rigid body under a fast attitude PD
//!    torque law, ≈ 40 ms, whose four motors each follow their command with a first-order lag,
//!    ≈ 25 ms, and per-motor limits; collective and torque both go through the motor lag; see
//!    [`FastPdParams`]);
//! 4. ground contact at z = 0: the vehicle can't sink; it is *landed* (at rest, level) while the
//!    net vertical force does not lift it.

use crate::disturbance::{Disturbance, DisturbanceModel};
use crate::frames::{level_with_yaw, yaw_enu_of};
use crate::plant::{Params, ParamsError, PointMass};
use nalgebra::{Matrix4, UnitQuaternion, Vector3, Vector4};
use serde::{Deserialize, Serialize};

/// Which attitude model the vehicle uses.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum AttitudeModelKind {
    /// The commanded attitude is reached instantly (the paper's assumption).
    #[default]
    Ideal,
    /// First-order approach to the commanded attitude with time constant `tau`.
    FirstOrder,
    /// Rigid body with inertia and a PX4-like attitude/rate controller with motor limits.
    RigidBody,
    /// PX4 v1.17 SIH's inner loop as identified from outside ([`Px4InnerLoop`]).
    Px4,
    /// Rigid body under a fast attitude PD with per-motor lag ([`FastPdParams`]).
    FastPd,
}

/// An attitude model name [`AttitudeModelKind::parse`] does not know (the name given).
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("unknown attitude model {0:?}: expected ideal, first-order, rigid-body, px4 or fast-pd")]
pub struct UnknownAttitudeModel(pub String);

impl AttitudeModelKind {
    /// Parses `ideal`, `first-order`, `rigid-body`, `px4` or `fast-pd`.
    pub fn parse(s: &str) -> Result<Self, UnknownAttitudeModel> {
        match s {
            "ideal" => Ok(Self::Ideal),
            "first-order" | "first_order" => Ok(Self::FirstOrder),
            "rigid-body" | "rigid_body" => Ok(Self::RigidBody),
            "px4" => Ok(Self::Px4),
            "fast-pd" | "fast_pd" => Ok(Self::FastPd),
            _ => Err(UnknownAttitudeModel(s.to_owned())),
        }
    }

    /// The name used on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Self::Ideal => "ideal",
            Self::FirstOrder => "first-order",
            Self::RigidBody => "rigid-body",
            Self::Px4 => "px4",
            Self::FastPd => "fast-pd",
        }
    }
}

/// Shape of the normalized-thrust → newtons map.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ThrustCurve {
    /// T = T_max · x, T_max = m g / hover.
    #[default]
    Linear,
    /// T = T_max · x², T_max = m g / hover².
    Quadratic,
}

/// Rigid-body parameters and the internal attitude/rate controller gains.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RigidBodyParams {
    /// Diagonal inertia (body FLU), kg·m².
    pub inertia: [f64; 3],
    /// Arm length (motor to centre), m; quad-X layout.
    pub arm_length: f64,
    /// Rotor drag-torque coefficient: yaw torque per newton of motor thrust, m.
    pub yaw_moment_coeff: f64,
    /// Attitude P gains (roll, pitch, yaw), 1/s (PX4 MC_ROLL_P, MC_PITCH_P, MC_YAW_P).
    pub att_p: [f64; 3],
    /// Body-rate limits (roll, pitch, yaw), rad/s (PX4 MC_ROLLRATE_MAX … 220°/s, 220°/s, 200°/s).
    pub rate_max: [f64; 3],
    /// Rate-loop P gain (roll, pitch, yaw), 1/s: angular acceleration per rad/s of rate error.
    pub rate_p: [f64; 3],
    /// Rate-loop I gain (roll, pitch, yaw), 1/s².
    pub rate_i: [f64; 3],
    /// Rate-integrator limit, rad/s² of angular acceleration.
    pub rate_i_limit: f64,
}

impl Default for RigidBodyParams {
    fn default() -> Self {
        RigidBodyParams {
            inertia: [0.02, 0.02, 0.04],
            arm_length: 0.25,
            yaw_moment_coeff: 0.016,
            att_p: [6.5, 6.5, 2.8],
            rate_max: [
                220f64.to_radians(),
                220f64.to_radians(),
                200f64.to_radians(),
            ],
            rate_p: [20.0, 20.0, 10.0],
            rate_i: [5.0, 5.0, 2.5],
            rate_i_limit: 5.0,
        }
    }
}

/// PX4's inner loop as an offboard client sees it: attitude setpoint → attitude and thrust
/// setpoint → collective, identified on PX4 v1.17 SITL (SIH quadx) by `scripts/px4_identify.py`
/// (`configs/px4-sih-identified.json`, 64 roll/pitch step edges of ±4° and ±8°, 16 thrust
/// edges of ±0.08, two flights).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Px4InnerLoop {
    /// Natural frequency ω_n of the attitude response, rad/s.
    pub wn: f64,
    /// Damping ratio ζ of the attitude response.
    pub zeta: f64,
    /// Dead time before the attitude responds, s.
    pub delay_s: f64,
    /// Time constant of the collective thrust's first-order response, s (SIH_T_TAU).
    pub thrust_tau_s: f64,
}

impl Default for Px4InnerLoop {
    /// The identified PX4 SIH values (`configs/px4-sih-identified.json`): ω_n 10.1 rad/s,
    /// ζ 1.01, no dead time beyond one telemetry sample; the thrust lag is SIH_T_TAU's 0.05 s
    /// (the thrust steps, fitted on the accelerometer, give 0.01–0.05 s).
    fn default() -> Self {
        Px4InnerLoop {
            wn: 10.1,
            zeta: 1.01,
            delay_s: 0.0,
            thrust_tau_s: 0.05,
        }
    }
}

/// A vehicle unlike PX4 SIH's, as Gazebo's or rotorpy's multicopters are: the rigid body
/// ([`RigidBodyParams`]' inertia, arm and mixer) under an attitude PD on the quaternion error,
/// `α = K_p e − K_d ω` (no rate loop, no integrator), and four motors that each follow their
/// thrust command with the first-order lag `motor_tau_s`, clipped at the per-motor limit. With
/// the defaults (K_p 1200 s⁻², K_d 60 s⁻¹, 25 ms) a roll step is 63 % there in ≈ 58 ms with
/// ≈ 14 % overshoot (mean delay ≈ 50 ms), about four times faster than PX4 SIH's ≈ 0.2 s and
/// third-order rather than second.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FastPdParams {
    /// Attitude P gains (roll, pitch, yaw): angular acceleration per radian, 1/s².
    pub att_kp: [f64; 3],
    /// Attitude D gains (roll, pitch, yaw): angular acceleration per rad/s, 1/s.
    pub att_kd: [f64; 3],
    /// Each motor's first-order time constant, s.
    pub motor_tau_s: f64,
}

impl Default for FastPdParams {
    fn default() -> Self {
        FastPdParams {
            att_kp: [1200.0, 1200.0, 200.0],
            att_kd: [60.0, 60.0, 25.0],
            motor_tau_s: 0.025,
        }
    }
}

/// Everything that defines a quadrotor model (not its state).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct QuadConfig {
    /// Mass, gravity, drag Π (Table 1 defaults).
    pub params: Params,
    /// Attitude model.
    pub attitude: AttitudeModelKind,
    /// First-order attitude time constant τ, s.
    pub tau: f64,
    /// Normalized thrust that hovers (PX4 MPC_THR_HOVER), in (0, 1].
    pub hover_thrust: f64,
    /// Normalized-thrust curve.
    pub thrust_curve: ThrustCurve,
    /// Rigid-body parameters (used by `rigid-body` only).
    pub rigid_body: RigidBodyParams,
    /// PX4 inner-loop parameters (used by `px4` only).
    pub px4: Px4InnerLoop,
    /// Fast PD with motor lag (used by `fast-pd` only; inertia and mixer from `rigid_body`).
    pub fast_pd: FastPdParams,
    /// Integration step, s (1 kHz by default).
    pub dt: f64,
}

impl Default for QuadConfig {
    fn default() -> Self {
        QuadConfig {
            params: Params::default(),
            attitude: AttitudeModelKind::Ideal,
            tau: 0.05,
            hover_thrust: 0.5,
            thrust_curve: ThrustCurve::Linear,
            rigid_body: RigidBodyParams::default(),
            px4: Px4InnerLoop::default(),
            fast_pd: FastPdParams::default(),
            dt: 1e-3,
        }
    }
}

/// A vehicle parameter out of range ([`QuadConfig::validate`]); the message starts with the
/// field's path inside the vehicle table, so a caller can put the table's path in front.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum QuadConfigError {
    /// A mass, gravity or drag parameter.
    #[error("params.{0}")]
    Params(#[from] ParamsError),
    /// The first-order attitude time constant is not positive.
    #[error("tau must be > 0 s, got {0}")]
    Tau(f64),
    /// The hover thrust is outside (0, 1].
    #[error("hover_thrust must be in (0, 1], got {0}")]
    HoverThrust(f64),
    /// The integration step is outside (0, 0.02] s.
    #[error("dt must be in (0, 0.02] s, got {0}")]
    Dt(f64),
    /// The PX4 inner loop's natural frequency or damping is not positive.
    #[error("px4.wn and px4.zeta must be > 0, got {wn} and {zeta}")]
    Px4Response {
        /// ω_n, rad/s.
        wn: f64,
        /// ζ.
        zeta: f64,
    },
    /// The PX4 inner loop's dead time is outside [0, 1] s.
    #[error("px4.delay_s must be in [0, 1] s, got {0}")]
    Px4Delay(f64),
    /// The PX4 inner loop's thrust lag is outside [0, 1] s.
    #[error("px4.thrust_tau_s must be in [0, 1] s, got {0}")]
    Px4ThrustTau(f64),
    /// A fast-PD gain is not positive.
    #[error("fast_pd.att_kp and att_kd must be > 0 on every axis")]
    FastPdGains,
    /// The fast-PD motor lag is outside [0, 1] s.
    #[error("fast_pd.motor_tau_s must be in [0, 1] s, got {0}")]
    FastPdMotorTau(f64),
    /// A rigid-body inertia, gain or rate limit is not positive.
    #[error("rigid_body.inertia, att_p, rate_max and rate_p must be > 0 on every axis")]
    RigidBodyGains,
    /// The rigid body's arm, yaw moment or integrator limit is out of range.
    #[error("rigid_body.arm_length and yaw_moment_coeff must be > 0, rate_i_limit >= 0")]
    RigidBodyGeometry,
}

/// Why a [`Quadrotor`] could not be built.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum QuadrotorError {
    /// The model's configuration is out of range.
    #[error(transparent)]
    Config(#[from] QuadConfigError),
    /// The initial position, velocity or yaw is not finite.
    #[error("initial state must be finite")]
    InitialState,
}

impl QuadConfig {
    /// Checks every parameter.
    pub fn validate(&self) -> Result<(), QuadConfigError> {
        self.params.validate()?;
        if !(self.tau.is_finite() && self.tau > 0.0) {
            return Err(QuadConfigError::Tau(self.tau));
        }
        if !(self.hover_thrust.is_finite() && self.hover_thrust > 0.0 && self.hover_thrust <= 1.0) {
            return Err(QuadConfigError::HoverThrust(self.hover_thrust));
        }
        if !(self.dt.is_finite() && self.dt > 0.0 && self.dt <= 0.02) {
            return Err(QuadConfigError::Dt(self.dt));
        }
        self.validate_px4()?;
        self.validate_fast_pd()?;
        self.validate_rigid_body()
    }

    /// Checks the `px4` inner loop's response, dead time and thrust lag.
    fn validate_px4(&self) -> Result<(), QuadConfigError> {
        let p4 = &self.px4;
        if !(p4.wn.is_finite() && p4.wn > 0.0 && p4.zeta.is_finite() && p4.zeta > 0.0) {
            return Err(QuadConfigError::Px4Response {
                wn: p4.wn,
                zeta: p4.zeta,
            });
        }
        if !(p4.delay_s.is_finite() && (0.0..=1.0).contains(&p4.delay_s)) {
            return Err(QuadConfigError::Px4Delay(p4.delay_s));
        }
        if !(p4.thrust_tau_s.is_finite() && (0.0..=1.0).contains(&p4.thrust_tau_s)) {
            return Err(QuadConfigError::Px4ThrustTau(p4.thrust_tau_s));
        }
        Ok(())
    }

    /// Checks the `fast-pd` gains and motor lag.
    fn validate_fast_pd(&self) -> Result<(), QuadConfigError> {
        let fp = &self.fast_pd;
        if !(all_positive(&fp.att_kp) && all_positive(&fp.att_kd)) {
            return Err(QuadConfigError::FastPdGains);
        }
        if !(fp.motor_tau_s.is_finite() && (0.0..=1.0).contains(&fp.motor_tau_s)) {
            return Err(QuadConfigError::FastPdMotorTau(fp.motor_tau_s));
        }
        Ok(())
    }

    /// Checks the rigid body's inertia, controller gains and geometry (`rigid-body` and
    /// `fast-pd` both use them).
    fn validate_rigid_body(&self) -> Result<(), QuadConfigError> {
        let rb = &self.rigid_body;
        if !(all_positive(&rb.inertia)
            && all_positive(&rb.att_p)
            && all_positive(&rb.rate_max)
            && all_positive(&rb.rate_p))
        {
            return Err(QuadConfigError::RigidBodyGains);
        }
        if !(rb.arm_length > 0.0 && rb.yaw_moment_coeff > 0.0 && rb.rate_i_limit >= 0.0) {
            return Err(QuadConfigError::RigidBodyGeometry);
        }
        Ok(())
    }

    /// Maximum collective thrust, N.
    pub fn max_thrust_n(&self) -> f64 {
        let w = self.params.mass * self.params.gravity;
        match self.thrust_curve {
            ThrustCurve::Linear => w / self.hover_thrust,
            ThrustCurve::Quadratic => w / (self.hover_thrust * self.hover_thrust),
        }
    }

    /// Normalized thrust (clamped to 0..1) → newtons.
    pub fn thrust_to_newtons(&self, x: f64) -> f64 {
        let x = if x.is_finite() {
            x.clamp(0.0, 1.0)
        } else {
            0.0
        };
        match self.thrust_curve {
            ThrustCurve::Linear => self.max_thrust_n() * x,
            ThrustCurve::Quadratic => self.max_thrust_n() * x * x,
        }
    }

    /// Newtons → normalized thrust (the inverse of [`Self::thrust_to_newtons`], clamped 0..1).
    pub fn newtons_to_thrust(&self, n: f64) -> f64 {
        let r = (n / self.max_thrust_n()).clamp(0.0, 1.0);
        match self.thrust_curve {
            ThrustCurve::Linear => r,
            ThrustCurve::Quadratic => r.sqrt(),
        }
    }
}

/// Every axis finite and > 0.
fn all_positive(a: &[f64; 3]) -> bool {
    a.iter().all(|x| x.is_finite() && *x > 0.0)
}

/// What the flight stack asks the airframe for.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AttitudeCommand {
    /// Commanded attitude, body FLU → world ENU.
    pub q: UnitQuaternion<f64>,
    /// Normalized collective thrust 0..1.
    pub thrust: f64,
    /// Body-rate setpoint (FLU, rad/s). When `Some`, the attitude follows the rates
    /// (the attitude target is integrated; `rigid-body` tracks them with its rate loop).
    pub body_rates: Option<Vector3<f64>>,
}

impl AttitudeCommand {
    /// Motors off, level, yaw 0.
    pub fn idle() -> Self {
        AttitudeCommand {
            q: UnitQuaternion::identity(),
            thrust: 0.0,
            body_rates: None,
        }
    }
}

/// Where the vehicle starts.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct InitialState {
    /// Position, m, ENU. z = 0 starts on the ground.
    pub position: [f64; 3],
    /// Velocity, m/s, ENU.
    pub velocity: [f64; 3],
    /// Yaw, rad, ENU (0 = nose east; PX4 boots facing north = π/2).
    pub yaw: f64,
}

impl Default for InitialState {
    fn default() -> Self {
        InitialState {
            position: [0.0; 3],
            velocity: [0.0; 3],
            yaw: std::f64::consts::FRAC_PI_2,
        }
    }
}

/// The true state of the simulated vehicle.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct QuadState {
    /// Sim time, s.
    pub t: f64,
    /// Position, m, ENU.
    pub p: Vector3<f64>,
    /// Velocity, m/s, ENU.
    pub v: Vector3<f64>,
    /// Attitude, body FLU → world ENU.
    pub q: UnitQuaternion<f64>,
    /// Body rates, FLU, rad/s.
    pub omega: Vector3<f64>,
    /// Resting on the ground.
    pub landed: bool,
    /// Collective thrust applied in the last step, N.
    pub thrust_n: f64,
}

/// The simulated quadrotor.
#[derive(Clone, Debug)]
pub struct Quadrotor {
    cfg: QuadConfig,
    dist: DisturbanceModel,
    state: QuadState,
    cmd: AttitudeCommand,
    /// Attitude target integrated from body-rate commands.
    q_target: UnitQuaternion<f64>,
    rate_int: Vector3<f64>,
    steps: u64,
    mixer: Mixer,
    /// d(t) at the current time, carried over from the previous step's d(t + dt).
    d_now: Option<(f64, Vector3<f64>)>,
    /// 1 − exp(−dt/τ).
    k_first_order: f64,
    /// The commanded collective in newtons (cached by `set_command`).
    thrust_cmd_n: f64,
    /// `px4`: commands with the sim time they were set, for the dead time (oldest first).
    delayed: std::collections::VecDeque<(f64, UnitQuaternion<f64>, f64)>,
    /// `px4`: the delayed target attitude and collective (N) acting now.
    px4_target: (UnitQuaternion<f64>, f64),
    /// `px4`: the collective the motors deliver now (N).
    px4_thrust_n: f64,
    /// `fast-pd`: each motor's thrust now (N; the motors start off).
    motors: Vector4<f64>,
}

#[derive(Clone, Debug)]
struct Mixer {
    /// [T, τx, τy, τz] = B · f
    b: Matrix4<f64>,
    b_inv: Matrix4<f64>,
    f_max: f64,
}

impl Mixer {
    fn new(rb: &RigidBodyParams, max_thrust_n: f64) -> Self {
        let a = rb.arm_length / std::f64::consts::SQRT_2;
        let k = rb.yaw_moment_coeff;
        // Quad X, FLU: 1 front-right CCW, 2 rear-left CCW, 3 front-left CW, 4 rear-right CW
        // (PX4 numbering). Motor i at (x_i, y_i): τx = y_i f, τy = −x_i f; a CCW rotor's
        // reaction yaw torque is clockwise seen from above (−z in FLU).
        let pos = [(a, -a, -k), (-a, a, -k), (a, a, k), (-a, -a, k)];
        let mut b = Matrix4::zeros();
        for (i, (x, y, yaw)) in pos.iter().enumerate() {
            b[(0, i)] = 1.0;
            b[(1, i)] = *y;
            b[(2, i)] = -*x;
            b[(3, i)] = *yaw;
        }
        let b_inv = b.try_inverse().unwrap_or_else(Matrix4::zeros);
        Mixer {
            b,
            b_inv,
            f_max: max_thrust_n / 4.0,
        }
    }

    /// Allocates (collective N, torque N·m) to motors, clips each to [0, f_max], and returns the
    /// wrench actually produced. When a motor would saturate, the yaw torque is scaled down
    /// first and the collective shifted to keep roll/pitch authority (PX4's mixer priorities
    /// without airmode), then the motors are clipped.
    fn allocate(&self, thrust: f64, torque: &Vector3<f64>) -> (f64, Vector3<f64>) {
        let f_rp = self.b_inv * Vector4::new(thrust, torque.x, torque.y, 0.0);
        let f_yaw = self.b_inv * Vector4::new(0.0, 0.0, 0.0, torque.z);
        let fits = |f: &Vector4<f64>| f.min() >= -1e-12 && f.max() <= self.f_max + 1e-12;
        let mut f = f_rp + f_yaw;
        if !fits(&f) {
            // The spread a given yaw scale needs; the collective shift can fix the offset.
            let spread = |s: f64| {
                let g = f_rp + f_yaw * s;
                g.max() - g.min()
            };
            let s = if spread(1.0) <= self.f_max {
                1.0
            } else if spread(0.0) > self.f_max {
                0.0
            } else {
                let (mut lo, mut hi) = (0.0, 1.0);
                for _ in 0..16 {
                    let mid = 0.5 * (lo + hi);
                    if spread(mid) <= self.f_max {
                        lo = mid;
                    } else {
                        hi = mid;
                    }
                }
                lo
            };
            f = f_rp + f_yaw * s;
            let (lo, hi) = (f.min(), f.max());
            if hi - lo <= self.f_max {
                let shift = if lo < 0.0 {
                    -lo
                } else if hi > self.f_max {
                    self.f_max - hi
                } else {
                    0.0
                };
                f.add_scalar_mut(shift);
            }
        }
        f.iter_mut().for_each(|x| *x = x.clamp(0.0, self.f_max));
        let w = self.b * f;
        (w[0], Vector3::new(w[1], w[2], w[3]))
    }
}

impl Quadrotor {
    /// A quadrotor at `initial` with disturbance `dist`, motors off. If the initial height is
    /// ≤ 0 it starts landed at z = 0.
    pub fn new(
        cfg: QuadConfig,
        dist: &Disturbance,
        initial: &InitialState,
    ) -> Result<Self, QuadrotorError> {
        cfg.validate()?;
        let p = Vector3::from(initial.position);
        let v = Vector3::from(initial.velocity);
        if !(p.iter().chain(v.iter()).all(|x| x.is_finite()) && initial.yaw.is_finite()) {
            return Err(QuadrotorError::InitialState);
        }
        let landed = p.z <= 0.0;
        let q = level_with_yaw(initial.yaw);
        let state = QuadState {
            t: 0.0,
            p: if landed {
                Vector3::new(p.x, p.y, 0.0)
            } else {
                p
            },
            v: if landed { Vector3::zeros() } else { v },
            q,
            omega: Vector3::zeros(),
            landed,
            thrust_n: 0.0,
        };
        let mixer = Mixer::new(&cfg.rigid_body, cfg.max_thrust_n());
        Ok(Quadrotor {
            dist: dist.model(),
            state,
            cmd: AttitudeCommand {
                q,
                thrust: 0.0,
                body_rates: None,
            },
            q_target: q,
            rate_int: Vector3::zeros(),
            steps: 0,
            mixer,
            d_now: None,
            k_first_order: 1.0 - (-cfg.dt / cfg.tau).exp(),
            thrust_cmd_n: 0.0,
            delayed: std::collections::VecDeque::new(),
            px4_target: (q, 0.0),
            px4_thrust_n: 0.0,
            motors: Vector4::zeros(),
            cfg,
        })
    }

    /// The model configuration.
    pub fn config(&self) -> &QuadConfig {
        &self.cfg
    }

    /// The true state.
    pub fn state(&self) -> &QuadState {
        &self.state
    }

    /// The command being applied.
    pub fn command(&self) -> &AttitudeCommand {
        &self.cmd
    }

    /// Sets the command applied from the next step on. Non-finite thrust is treated as 0.
    pub fn set_command(&mut self, cmd: AttitudeCommand) {
        let rates_now = cmd.body_rates.is_some();
        let rates_before = self.cmd.body_rates.is_some();
        self.cmd = cmd;
        if !self.cmd.thrust.is_finite() {
            self.cmd.thrust = 0.0;
        }
        if let Some(r) = self.cmd.body_rates
            && !r.iter().all(|x| x.is_finite())
        {
            self.cmd.body_rates = Some(Vector3::zeros());
        }
        self.thrust_cmd_n = self.cfg.thrust_to_newtons(self.cmd.thrust);
        if rates_now && !rates_before {
            self.q_target = self.state.q;
        }
        if !rates_now {
            self.q_target = cmd.q;
        }
        if self.cfg.attitude == AttitudeModelKind::Px4 {
            self.delayed
                .push_back((self.state.t, self.cmd.q, self.thrust_cmd_n));
        }
    }

    /// The disturbance force d(t) at the current time, N, ENU.
    pub fn disturbance_force(&self) -> Vector3<f64> {
        match self.d_now {
            Some((t, d)) if t == self.state.t => d,
            _ => self.dist.force(self.state.t),
        }
    }

    /// The true lumped disturbance δ_v = (−Π v + d)/m at the current state, m/s², ENU
    /// (zero while landed: the ground holds the vehicle).
    pub fn lumped_disturbance(&self) -> Vector3<f64> {
        if self.state.landed {
            return Vector3::zeros();
        }
        self.cfg
            .params
            .lumped_disturbance(&self.state.v, &self.disturbance_force())
    }

    /// Number of steps taken.
    pub fn steps(&self) -> u64 {
        self.steps
    }

    /// Advances by one step of `cfg.dt`.
    pub fn step(&mut self) {
        let dt = self.cfg.dt;
        // Controller side (held over the step): collective thrust and, for the rigid body,
        // the torque from the attitude/rate controller and the mixer.
        let thrust_cmd_n = self.thrust_cmd_n;
        if let Some(r) = self.cmd.body_rates {
            self.q_target *= UnitQuaternion::from_scaled_axis(r * dt);
        }
        let (thrust_n, torque) = match self.cfg.attitude {
            AttitudeModelKind::RigidBody => self.rigid_body_wrench(thrust_cmd_n, dt),
            AttitudeModelKind::Px4 => (self.px4_thrust(dt), Vector3::zeros()),
            AttitudeModelKind::FastPd => self.fast_pd_wrench(thrust_cmd_n, dt),
            _ => (thrust_cmd_n, Vector3::zeros()),
        };
        self.state.thrust_n = thrust_n;
        let f_thrust = self.state.q * Vector3::new(0.0, 0.0, thrust_n);
        let t = self.state.t;
        let d0 = match self.d_now {
            Some((td, d)) if td == t => d,
            _ => self.dist.force(t),
        };
        let params = &self.cfg.params;

        // Ground: stay at rest while the net vertical force does not lift the vehicle.
        let lifts = if self.state.landed {
            let a = params.acceleration(&Vector3::zeros(), &f_thrust, &d0);
            a.z > 0.0
        } else {
            true
        };
        let t1 = t + dt;
        let d1 = self.dist.force(t1);
        if lifts {
            self.state.landed = false;
            let mut pm = PointMass {
                p: self.state.p,
                v: self.state.v,
            };
            let d = [d0, self.dist.force(t + 0.5 * dt), d1];
            pm.step_rk4_sampled(params, &d, &f_thrust, dt);
            self.state.p = pm.p;
            self.state.v = pm.v;
            self.step_attitude(&torque, dt);
            if self.state.p.z <= 0.0 {
                self.state.p.z = 0.0;
                if self.state.v.z <= 0.0 {
                    self.touch_down();
                }
            }
        } else {
            self.touch_down();
        }
        self.state.t = t1;
        self.d_now = Some((t1, d1));
        self.steps += 1;
    }

    /// Steps until the sim time reaches `t` (s).
    pub fn run_until(&mut self, t: f64) {
        while self.state.t + 0.5 * self.cfg.dt <= t {
            self.step();
        }
    }

    fn touch_down(&mut self) {
        self.state.landed = true;
        self.state.p.z = 0.0;
        self.state.v = Vector3::zeros();
        self.state.omega = Vector3::zeros();
        self.state.q = level_with_yaw(yaw_enu_of(&self.state.q));
        self.rate_int = Vector3::zeros();
    }

    fn attitude_target(&self) -> UnitQuaternion<f64> {
        if self.cmd.body_rates.is_some() {
            self.q_target
        } else {
            self.cmd.q
        }
    }

    fn step_attitude(&mut self, torque: &Vector3<f64>, dt: f64) {
        match self.cfg.attitude {
            AttitudeModelKind::Ideal => {
                let q_new = self.attitude_target();
                if q_new != self.state.q {
                    self.state.omega = body_rate_between(&self.state.q, &q_new, dt);
                    self.state.q = q_new;
                } else {
                    self.state.omega = Vector3::zeros();
                }
            }
            AttitudeModelKind::FirstOrder => {
                // Exact first-order approach along the geodesic: the body-frame rotation
                // vector to the target shrinks by exp(−dt/τ) per step.
                let target = self.attitude_target();
                let e = (self.state.q.inverse() * target).scaled_axis();
                if e.norm_squared() > 0.0 {
                    let step = e * self.k_first_order;
                    self.state.q *= UnitQuaternion::from_scaled_axis(step);
                    self.state.omega = step / dt;
                } else {
                    self.state.omega = Vector3::zeros();
                }
            }
            AttitudeModelKind::Px4 => {
                // θ̈ = ω_n² e − 2ζω_n θ̇ on the body rotation vector e to the (delayed)
                // target, semi-implicit Euler at the 1 kHz step (ω_n dt ≈ 0.01).
                let p = &self.cfg.px4;
                let target = if self.cmd.body_rates.is_some() {
                    self.q_target
                } else {
                    self.px4_target.0
                };
                let mut e = (self.state.q.inverse() * target).scaled_axis();
                if !e.iter().all(|x| x.is_finite()) {
                    e = Vector3::zeros();
                }
                let w = self.state.omega;
                let wd = e * (p.wn * p.wn) - w * (2.0 * p.zeta * p.wn);
                self.state.omega = w + wd * dt;
                self.state.q *= UnitQuaternion::from_scaled_axis(self.state.omega * dt);
            }
            AttitudeModelKind::RigidBody | AttitudeModelKind::FastPd => {
                let j = Vector3::from(self.cfg.rigid_body.inertia);
                let deriv = |q: &UnitQuaternion<f64>, w: &Vector3<f64>| {
                    let qd = q.quaternion() * nalgebra::Quaternion::from_imag(*w) * 0.5;
                    let jw = j.component_mul(w);
                    let wd = (torque - w.cross(&jw)).component_div(&j);
                    (qd, wd)
                };
                let q0 = *self.state.q.quaternion();
                let w0 = self.state.omega;
                let add =
                    |q: &nalgebra::Quaternion<f64>, dq: &nalgebra::Quaternion<f64>, h: f64| {
                        UnitQuaternion::from_quaternion(q + dq * h)
                    };
                let (k1q, k1w) = deriv(&self.state.q, &w0);
                let (k2q, k2w) = deriv(&add(&q0, &k1q, 0.5 * dt), &(w0 + k1w * 0.5 * dt));
                let (k3q, k3w) = deriv(&add(&q0, &k2q, 0.5 * dt), &(w0 + k2w * 0.5 * dt));
                let (k4q, k4w) = deriv(&add(&q0, &k3q, dt), &(w0 + k3w * dt));
                let qn = q0 + (k1q + k2q * 2.0 + k3q * 2.0 + k4q) * (dt / 6.0);
                self.state.q = UnitQuaternion::from_quaternion(qn);
                self.state.omega = w0 + (k1w + k2w * 2.0 + k3w * 2.0 + k4w) * (dt / 6.0);
            }
        }
    }

    /// `px4`: releases the commands older than the dead time, and advances the motors'
    /// first-order response to the delayed collective. Returns the collective (N) for this step.
    fn px4_thrust(&mut self, dt: f64) -> f64 {
        let due = self.state.t - self.cfg.px4.delay_s + 1e-12;
        while let Some(&(t, q, f)) = self.delayed.front() {
            if t > due {
                break;
            }
            self.px4_target = (q, f);
            self.delayed.pop_front();
        }
        let tau = self.cfg.px4.thrust_tau_s;
        let k = if tau > 0.0 {
            1.0 - (-dt / tau).exp()
        } else {
            1.0
        };
        self.px4_thrust_n += (self.px4_target.1 - self.px4_thrust_n) * k;
        self.px4_thrust_n
    }

    /// PX4-like attitude P → rate PI → mixer with motor limits. Returns (collective N, torque).
    fn rigid_body_wrench(&mut self, thrust_n: f64, dt: f64) -> (f64, Vector3<f64>) {
        let rb = &self.cfg.rigid_body;
        let rate_sp = match self.cmd.body_rates {
            Some(r) => r,
            None => {
                // Quaternion error in body frame, shortest way.
                let q_err = self.state.q.inverse() * self.cmd.q;
                let mut e = q_err.imag() * 2.0;
                if q_err.w < 0.0 {
                    e = -e;
                }
                Vector3::from(rb.att_p).component_mul(&e)
            }
        };
        let rate_max = Vector3::from(rb.rate_max);
        let rate_sp = rate_sp.zip_map(&rate_max, |r, m| r.clamp(-m, m));
        let err = rate_sp - self.state.omega;
        let j = Vector3::from(rb.inertia);
        let acc = Vector3::from(rb.rate_p).component_mul(&err) + self.rate_int;
        let torque =
            j.component_mul(&acc) + self.state.omega.cross(&j.component_mul(&self.state.omega));
        let (t_out, tau_out) = self.mixer.allocate(thrust_n, &torque);
        // Integrate only when not saturated (simple anti-windup) and airborne.
        if !self.state.landed && (tau_out - torque).norm() < 1e-6 {
            let lim = rb.rate_i_limit;
            self.rate_int += Vector3::from(rb.rate_i).component_mul(&err) * dt;
            self.rate_int = self.rate_int.map(|x| x.clamp(-lim, lim));
        }
        (t_out, tau_out)
    }
}

impl Quadrotor {
    /// `fast-pd`: the attitude PD's torque, allocated to the four motors (clipped to their
    /// limits), each motor advanced by its first-order lag over `dt`. Returns the wrench the
    /// motors deliver over this step (collective N, torque N·m).
    fn fast_pd_wrench(&mut self, thrust_n: f64, dt: f64) -> (f64, Vector3<f64>) {
        let fp = &self.cfg.fast_pd;
        let j = Vector3::from(self.cfg.rigid_body.inertia);
        let target = self.attitude_target();
        let q_err = self.state.q.inverse() * target;
        let mut e = q_err.imag() * 2.0;
        if q_err.w < 0.0 {
            e = -e;
        }
        let w = self.state.omega;
        let alpha =
            Vector3::from(fp.att_kp).component_mul(&e) - Vector3::from(fp.att_kd).component_mul(&w);
        let torque = j.component_mul(&alpha) + w.cross(&j.component_mul(&w));
        let m = &self.mixer;
        let f_cmd = (m.b_inv * Vector4::new(thrust_n, torque.x, torque.y, torque.z)).map(|f| {
            if f.is_finite() {
                f.clamp(0.0, m.f_max)
            } else {
                0.0
            }
        });
        let k = if fp.motor_tau_s > 0.0 {
            1.0 - (-dt / fp.motor_tau_s).exp()
        } else {
            1.0
        };
        self.motors += (f_cmd - self.motors) * k;
        let wrench = m.b * self.motors;
        (wrench[0], Vector3::new(wrench[1], wrench[2], wrench[3]))
    }
}

/// Body rate (FLU, rad/s) that takes `q0` to `q1` in `dt`.
fn body_rate_between(q0: &UnitQuaternion<f64>, q1: &UnitQuaternion<f64>, dt: f64) -> Vector3<f64> {
    (q0.inverse() * q1).scaled_axis() / dt
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    fn quad(kind: AttitudeModelKind, p: [f64; 3], d: Disturbance) -> Quadrotor {
        let cfg = QuadConfig {
            attitude: kind,
            ..QuadConfig::default()
        };
        quad_with(cfg, p, d)
    }

    fn quad_with(cfg: QuadConfig, p: [f64; 3], d: Disturbance) -> Quadrotor {
        Quadrotor::new(
            cfg,
            &d,
            &InitialState {
                position: p,
                ..InitialState::default()
            },
        )
        .unwrap()
    }

    /// Level with the thrust off at `altitude` (m), no disturbance, the drag `drag` (N·s/m).
    fn falling(drag: [f64; 3], altitude: f64) -> Quadrotor {
        let cfg = QuadConfig {
            params: Params {
                drag,
                ..Params::default()
            },
            ..QuadConfig::default()
        };
        let mut q = quad_with(cfg, [0.0, 0.0, altitude], Disturbance::None);
        q.set_command(level_cmd(0.0));
        q
    }

    fn level_cmd(thrust: f64) -> AttitudeCommand {
        AttitudeCommand {
            q: level_with_yaw(std::f64::consts::FRAC_PI_2),
            thrust,
            body_rates: None,
        }
    }

    #[test]
    fn hover_equilibrium_at_hover_thrust() {
        for kind in [
            AttitudeModelKind::Ideal,
            AttitudeModelKind::FirstOrder,
            AttitudeModelKind::RigidBody,
        ] {
            let mut q = quad(kind, [1.0, 2.0, 5.0], Disturbance::None);
            q.set_command(level_cmd(0.5));
            q.run_until(10.0);
            let s = q.state();
            assert!(
                (s.p - Vector3::new(1.0, 2.0, 5.0)).norm() < 1e-9,
                "{kind:?} {:?}",
                s.p
            );
            assert!(s.v.norm() < 1e-9);
            assert_relative_eq!(s.thrust_n, 2.0 * 9.8, epsilon = 1e-9);
        }
    }

    #[test]
    fn free_fall_without_drag_matches_g() {
        let mut q = falling([0.0; 3], 100.0);
        q.run_until(2.0);
        let s = q.state();
        assert_relative_eq!(s.p.z, 100.0 - 0.5 * 9.8 * 4.0, epsilon = 1e-9);
        assert_relative_eq!(s.v.z, -9.8 * 2.0, epsilon = 1e-9);
        assert!(!s.landed);
    }

    #[test]
    fn drag_gives_the_terminal_velocity() {
        // Thrust off, level: m v̇ = −Π v − m g ⇒ v_∞ = −m g / Π. With Π = 2 N·s/m: 9.8 m/s.
        let mut q = falling([2.0; 3], 1e4);
        q.run_until(20.0); // 20 time constants (m/Π = 1 s)
        assert_relative_eq!(q.state().v.z, -9.8, epsilon = 1e-6);
    }

    #[test]
    fn first_order_attitude_step_response() {
        let mut q = quad(
            AttitudeModelKind::FirstOrder,
            [0.0, 0.0, 50.0],
            Disturbance::None,
        );
        let target = level_with_yaw(std::f64::consts::FRAC_PI_2)
            * UnitQuaternion::from_euler_angles(0.3, 0.0, 0.0);
        let start = q.state().q;
        let total = start.angle_to(&target);
        q.set_command(AttitudeCommand {
            q: target,
            thrust: 0.5,
            body_rates: None,
        });
        q.run_until(0.05); // one τ
        let frac = 1.0 - q.state().q.angle_to(&target) / total;
        assert_relative_eq!(frac, 1.0 - (-1.0f64).exp(), epsilon = 1e-6);
        q.run_until(0.25); // five τ
        assert!(q.state().q.angle_to(&target) < 0.01 * total);
    }

    #[test]
    fn rigid_body_tracks_an_attitude_step() {
        let mut q = quad(
            AttitudeModelKind::RigidBody,
            [0.0, 0.0, 50.0],
            Disturbance::None,
        );
        let target = level_with_yaw(std::f64::consts::FRAC_PI_2)
            * UnitQuaternion::from_euler_angles(0.3, -0.2, 0.0);
        q.set_command(AttitudeCommand {
            q: target,
            thrust: 0.5,
            body_rates: None,
        });
        q.run_until(1.0);
        assert!(
            q.state().q.angle_to(&target) < 0.01,
            "{}",
            q.state().q.angle_to(&target)
        );
    }

    #[test]
    fn fast_pd_is_fast_third_order_and_lags_its_motors() {
        // A 0.2 rad roll step: 63 % within 40–80 ms (PX4 SIH's `px4`: ≈ 0.2 s), overshoot
        // (the motor lag in the PD loop), settled by 0.4 s; the collective follows a step
        // through the motor lag.
        let mut q = quad(
            AttitudeModelKind::FastPd,
            [0.0, 0.0, 50.0],
            Disturbance::None,
        );
        q.set_command(level_cmd(0.5));
        q.run_until(1.0);
        assert_relative_eq!(q.state().thrust_n, 19.6, epsilon = 1e-6);
        let target = level_with_yaw(std::f64::consts::FRAC_PI_2)
            * UnitQuaternion::from_euler_angles(0.2, 0.0, 0.0);
        let start = q.state().q;
        let total = start.angle_to(&target);
        q.set_command(AttitudeCommand {
            q: target,
            thrust: 0.5,
            body_rates: None,
        });
        let (mut t63, mut peak) = (None, 0.0f64);
        while q.state().t < 1.4 {
            q.step();
            let frac = 1.0 - q.state().q.angle_to(&target) / total;
            let moved = start.angle_to(&q.state().q) / total;
            peak = peak.max(moved);
            if t63.is_none() && frac >= 0.632 {
                t63 = Some(q.state().t - 1.0);
            }
        }
        let t63 = t63.expect("reached 63 %");
        assert!((0.04..0.08).contains(&t63), "t63 {t63}");
        assert!((1.05..1.3).contains(&peak), "overshoot {peak}");
        let left = q.state().q.angle_to(&target) / total;
        assert!(left < 0.02, "{left}");
        // Collective step 0.5 → 0.6: after one motor τ, 63 % of the way.
        q.set_command(AttitudeCommand {
            q: target,
            thrust: 0.6,
            body_rates: None,
        });
        let t0 = q.state().t;
        q.run_until(t0 + 0.025);
        let frac = (q.state().thrust_n - 19.6) / (0.6 * 39.2 - 19.6);
        assert!((frac - 0.632).abs() < 0.03, "{frac}");
    }

    #[test]
    fn ground_contact_holds_and_releases() {
        let mut q = quad(
            AttitudeModelKind::Ideal,
            [0.0, 0.0, 0.0],
            Disturbance::Table1,
        );
        assert!(q.state().landed);
        q.set_command(level_cmd(0.3)); // below hover: stays on the ground despite the wind
        q.run_until(3.0);
        assert!(q.state().landed);
        assert_eq!(q.state().p, Vector3::zeros());
        q.set_command(level_cmd(0.6));
        q.run_until(4.0);
        assert!(!q.state().landed);
        assert!(q.state().p.z > 0.5);
        // Drop it: it must come to rest at z = 0, never below.
        q.set_command(level_cmd(0.0));
        let mut min_z = f64::MAX;
        for _ in 0..5000 {
            q.step();
            min_z = min_z.min(q.state().p.z);
        }
        assert!(min_z >= 0.0);
        assert!(q.state().landed);
        assert_eq!(q.state().v, Vector3::zeros());
    }

    #[test]
    fn deterministic_for_a_seed() {
        let run = |seed| {
            let mut q = quad(
                AttitudeModelKind::RigidBody,
                [0.0, 0.0, 20.0],
                Disturbance::Gusts {
                    seed,
                    rms: 1.0,
                    max_freq_hz: 1.0,
                    mean: [0.0; 3],
                },
            );
            q.set_command(level_cmd(0.5));
            q.run_until(5.0);
            *q.state()
        };
        assert_eq!(run(3), run(3));
        assert_ne!(run(3).p, run(4).p);
    }

    #[test]
    fn lumped_disturbance_matches_plant() {
        let mut q = quad(
            AttitudeModelKind::Ideal,
            [0.0, 0.0, 20.0],
            Disturbance::Table1,
        );
        q.set_command(level_cmd(0.5));
        q.run_until(1.0);
        let s = *q.state();
        let d = Disturbance::Table1.model().force(s.t);
        assert_eq!(
            q.lumped_disturbance(),
            (d - Params::default().drag_force(&s.v)) / 2.0
        );
    }

    #[test]
    fn thrust_curves_hover_at_hover_thrust() {
        for curve in [ThrustCurve::Linear, ThrustCurve::Quadratic] {
            let cfg = QuadConfig {
                thrust_curve: curve,
                ..QuadConfig::default()
            };
            assert_relative_eq!(cfg.thrust_to_newtons(0.5), 19.6, epsilon = 1e-12);
            assert_relative_eq!(cfg.newtons_to_thrust(19.6), 0.5, epsilon = 1e-12);
        }
        assert_relative_eq!(QuadConfig::default().max_thrust_n(), 39.2, epsilon = 1e-12);
    }

    #[test]
    fn construction_messages_read_as_before() {
        let start = InitialState::default();
        let bad_tau = QuadConfig {
            tau: 0.0,
            ..QuadConfig::default()
        };
        let e = Quadrotor::new(bad_tau, &Disturbance::None, &start).unwrap_err();
        assert_eq!(e.to_string(), "tau must be > 0 s, got 0");
        let mut bad_mass = QuadConfig::default();
        bad_mass.params.mass = -1.0;
        assert_eq!(
            bad_mass.validate().unwrap_err().to_string(),
            "params.mass must be > 0 kg, got -1"
        );
        let nowhere = InitialState {
            yaw: f64::NAN,
            ..start
        };
        let e = Quadrotor::new(QuadConfig::default(), &Disturbance::None, &nowhere).unwrap_err();
        assert_eq!(e.to_string(), "initial state must be finite");
        assert_eq!(
            AttitudeModelKind::parse("perfect").unwrap_err().to_string(),
            "unknown attitude model \"perfect\": expected ideal, first-order, rigid-body, px4 \
             or fast-pd"
        );
    }
}
