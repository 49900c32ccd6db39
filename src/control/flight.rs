//! The composite law as it flies a real autopilot: what the observer is told, the feed-forward
//! through the inner loop, and the allocation, in one sans-IO step (the daemon's control loop
//! and the closed-loop tests run the same code). See [`super::inner_loop`] for the derivation.
//!
//! One [`FlightLaw::step`], at a fresh measurement:
//! 1. the observer is told the acceleration that acted over the step just flown: reconstructed
//!    from the measured attitude ([`AppliedAcceleration`]) when
//!    [`ObserverInput::Measured`] and an attitude is there, else the commanded one;
//! 2. the composite controller (12) steps ([`Controller::step`]);
//! 3. its feed-forward is led through the inner loop's lag ([`LeadCompensation`]): the attitude
//!    loop's horizontally, the motors' vertically;
//! 4. allocation to attitude and collective thrust with the tilt and thrust limits
//!    ([`allocate`]); the commanded acceleration of the result is recorded as the fallback for
//!    the next step, and the thrust enters the motor-lag model.
//!
//! Over a delayed link, [`FlightLaw::step_delayed`] steps the law (2–4) on the state predicted
//! `delay_s` ahead ([`super::delay`]) while the observer (1–2) stays on the measurement;
//! [`FlightLaw::step`] is `delay_s = 0`.
//!
//! ENU / body FLU, SI units.

use nalgebra::UnitQuaternion;
use serde::{Deserialize, Serialize};

use super::delay::{CommandHistory, LagEstimator, PredictFrom, predict_axes};
use super::inner_loop::{AppliedAcceleration, LeadCompensation, max_observer_bandwidth};
use super::{
    AllocationLimits, AttitudeThrust, ControlError, Controller, ControllerConfig, MeasuredState,
    Output, RefSample, Vec3, acceleration_from, allocate,
};

/// What the observer (ESO) is told was applied over each step.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum ObserverInput {
    /// The acceleration reconstructed from the measured attitude and the thrust command through
    /// the motor lag (default): the observer estimates the disturbance, not the inner loop's lag.
    #[default]
    Measured,
    /// The acceleration of the commanded attitude and thrust (the inner loop taken as
    /// instantaneous, as the paper's model has it); the bandwidth is then capped by the
    /// attitude loop's lag.
    Command,
}

/// Loop gain the observer may have through what its input misses ([`super::inner_loop`]: 0.5
/// leaves room for the outer loop's sensitivity peak of about 2).
pub const OBSERVER_MARGIN: f64 = 0.5;

/// Everything [`FlightLaw`] needs besides the controller's own configuration.
#[derive(Clone, Debug, PartialEq)]
pub struct FlightLawConfig {
    /// The composite controller (its `w0` is an upper bound, see [`Self::flown_controller`]).
    pub controller: ControllerConfig,
    /// What the observer is told.
    pub observer_input: ObserverInput,
    /// The motors' first-order time constant (s).
    pub thrust_tau_s: f64,
    /// The attitude loop's effective lag (s): dead time + 2ζ/ω_n. With `identify_lag`, where
    /// the delay prediction starts from (and falls back to).
    pub attitude_lag_s: f64,
    /// Identify the inner loop in flight ([`super::delay::LagEstimator`]): the attitude loop's
    /// lag (measured vs commanded attitude) for the delay prediction's horizontal axes, and the
    /// motors' lag (measured vertical acceleration vs commanded collective) for the observer's
    /// reconstruction and the prediction's vertical axis, instead of trusting `attitude_lag_s`
    /// and `thrust_tau_s` (where they start from).
    pub identify_lag: bool,
    /// Lead of the feed-forward through the inner loop (s); 0 = none.
    pub lead_s: f64,
    /// Period of the attitude telemetry the reconstruction uses (s).
    pub telemetry_period_s: f64,
    /// Vehicle mass (kg) and gravity (m/s²) of the thrust model.
    pub mass: f64,
    /// Gravity (m/s²).
    pub gravity: f64,
}

/// The daemon's default motor time constant (s): PX4 SIH's `SIH_T_TAU`
/// (`configs/px4-sih-identified.json`; `vehicle.thrust_tau_s`).
pub const DEFAULT_THRUST_TAU_S: f64 = 0.05;
/// The daemon's default attitude-loop lag (s): PX4 SIH's identified 2ζ/ω_n
/// (`vehicle.attitude_lag_s`; also the default lead, `control.lead_s`).
pub const DEFAULT_ATTITUDE_LAG_S: f64 = 0.20;
/// The daemon's default telemetry rate (Hz, `link.telemetry_rate_hz`).
pub const DEFAULT_TELEMETRY_RATE_HZ: f64 = 100.0;
/// The daemon's default vehicle mass (kg, `vehicle.mass_kg`).
pub const DEFAULT_MASS_KG: f64 = 2.0;
/// The daemon's default gravity (m/s², `vehicle.gravity`).
pub const DEFAULT_GRAVITY: f64 = 9.8;

/// The bandwidth rule's outcome: the w0 flown and why.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Bandwidth {
    /// The configured w0 (rad/s).
    pub configured: f64,
    /// The largest w0 the inner loop allows (rad/s).
    pub limit: f64,
    /// The lag the observer's input misses (s).
    pub residual_lag_s: f64,
}

impl Bandwidth {
    /// The w0 flown: `min(configured, limit)`.
    pub fn flown(&self) -> f64 {
        self.configured.min(self.limit)
    }
}

impl FlightLawConfig {
    /// What the daemon flies with its default configuration (`configs/bridge.toml`, the
    /// `app::config` defaults, which use the same constants): [`ControllerConfig::flight`],
    /// the measured attitude told to the observer, PX4 SIH's identified lags with the lead
    /// equal to the attitude lag, 100 Hz telemetry, a 2 kg vehicle.
    pub fn daemon_defaults() -> Self {
        FlightLawConfig {
            controller: ControllerConfig::flight(),
            observer_input: ObserverInput::Measured,
            thrust_tau_s: DEFAULT_THRUST_TAU_S,
            attitude_lag_s: DEFAULT_ATTITUDE_LAG_S,
            identify_lag: true,
            lead_s: DEFAULT_ATTITUDE_LAG_S,
            telemetry_period_s: 1.0 / DEFAULT_TELEMETRY_RATE_HZ,
            mass: DEFAULT_MASS_KG,
            gravity: DEFAULT_GRAVITY,
        }
    }

    /// The lag the observer's input misses: one telemetry period plus the motor lag when it is
    /// told the measured attitude; the attitude loop's lag plus the motor lag when it is told
    /// the command.
    pub fn residual_lag_s(&self) -> f64 {
        match self.observer_input {
            ObserverInput::Measured => self.thrust_tau_s + self.telemetry_period_s,
            ObserverInput::Command => self.attitude_lag_s + self.thrust_tau_s,
        }
    }

    /// The bandwidth rule ([`max_observer_bandwidth`] of [`Self::residual_lag_s`]).
    pub fn bandwidth(&self) -> Bandwidth {
        let residual = self.residual_lag_s();
        Bandwidth {
            configured: self.controller.w0,
            limit: max_observer_bandwidth(residual, OBSERVER_MARGIN),
            residual_lag_s: residual,
        }
    }

    /// The controller configuration flown: `controller` with w0 capped by [`Self::bandwidth`].
    pub fn flown_controller(&self) -> ControllerConfig {
        let mut c = self.controller.clone();
        c.w0 = self.bandwidth().flown();
        c
    }
}

/// One step's result.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FlightStep {
    /// The composite controller's output (status, u = u_d + u_e, error, δ̂, costs).
    pub out: Output,
    /// The acceleration the observer was told acted over the step just flown (m/s², ENU).
    pub u_told: Vec3,
    /// The acceleration commanded after the feed-forward lead (m/s², ENU).
    pub u_cmd: Vec3,
    /// The attitude and collective sent.
    pub att: AttitudeThrust,
    /// The observer had to be told the command (no measured attitude or motor history).
    pub observer_fallback: bool,
    /// The state the law acted on: the measurement, or its prediction `delay_s` ahead.
    pub x_ctl: MeasuredState,
    /// The delay compensated (s, clamped to [`super::delay::MAX_DELAY_S`]).
    pub delay_s: f64,
}

/// The composite law with what a real inner loop needs. See the module docs.
#[derive(Clone, Debug)]
pub struct FlightLaw {
    ctrl: Controller,
    applied: AppliedAcceleration,
    lead: LeadCompensation,
    input: ObserverInput,
    bandwidth: Bandwidth,
    /// The commands sent (for the delay prediction).
    history: CommandHistory,
    /// The inner loop's lag the prediction runs the commands through (s): configured, or
    /// identified in flight.
    lag: LagEstimator,
    /// The motors' lag (s): configured, or identified in flight.
    motor_lag: LagEstimator,
    /// The previous measured vertical velocity (m/s), for the motors' identification.
    prev_vz: Option<f64>,
    identify_lag: bool,
    mass: f64,
    gravity: f64,
}

impl FlightLaw {
    /// Validate and build (the controller with the bandwidth rule applied).
    pub fn new(cfg: &FlightLawConfig) -> Result<Self, ControlError> {
        let bandwidth = cfg.bandwidth();
        let flown = cfg.flown_controller();
        let ctrl = Controller::new(&flown)?;
        Ok(Self {
            ctrl,
            applied: AppliedAcceleration::new(cfg.thrust_tau_s, cfg.mass, cfg.gravity),
            lead: LeadCompensation::new(cfg.lead_s, 1.0 / flown.w0),
            input: cfg.observer_input,
            bandwidth,
            history: CommandHistory::new(),
            lag: LagEstimator::attitude(cfg.attitude_lag_s),
            motor_lag: LagEstimator::motors(cfg.thrust_tau_s),
            prev_vz: None,
            identify_lag: cfg.identify_lag,
            mass: cfg.mass,
            gravity: cfg.gravity,
        })
    }

    /// Fly on with `cfg` from the next step (the stability guard's safer law): the controller
    /// switched keeping the observer's estimates ([`Controller::switch_to`]), the lead's filter
    /// retuned keeping its state, and the command history and the identified lags kept, so
    /// nothing the law integrates starts again from zero in flight. The lead time, the
    /// observer input, the vehicle and the identification stay as they were built. Errors as
    /// [`FlightLaw::new`]; on an error nothing changes.
    pub fn switch_to(&mut self, cfg: &FlightLawConfig) -> Result<(), ControlError> {
        let flown = cfg.flown_controller();
        self.ctrl.switch_to(&flown)?;
        self.lead.set_filter_tau(1.0 / flown.w0);
        self.bandwidth = cfg.bandwidth();
        Ok(())
    }

    /// The lead through the inner loop (s): the command carries `lead_s ·` the reference's
    /// jerk (less the disturbance estimate's rate) on top of the law's `u`.
    pub fn lead_s(&self) -> f64 {
        self.lead.tau()
    }

    /// Start a flight at `x0` (observer, learner, motor model and lead forgotten).
    pub fn reset(&mut self, x0: &MeasuredState) {
        self.ctrl.reset(x0);
        self.applied.reset();
        self.lead.reset();
        self.history.clear();
        self.lag.clear();
        self.motor_lag.clear();
        self.prev_vz = None;
    }

    /// One step at the measurement `x` with the attitude measured now (`q_meas`, body FLU →
    /// ENU, if any), the reference `r` and its jerk `j_d` (m/s³), heading `yaw` (rad, ENU),
    /// the allocation limits and the step `dt` (s).
    // Deliberately a wrapper with the same parameters as `step_delayed`: the API without a
    // delay; the one implementation is `step_delayed` (`delay_s = 0` is this step exactly).
    #[allow(clippy::too_many_arguments)]
    pub fn step(
        &mut self,
        x: &MeasuredState,
        q_meas: Option<&UnitQuaternion<f64>>,
        r: &RefSample,
        j_d: &Vec3,
        yaw: f64,
        limits: &AllocationLimits,
        dt: f64,
    ) -> FlightStep {
        self.step_delayed(x, q_meas, r, j_d, yaw, limits, dt, 0.0)
    }

    /// [`Self::step`] over a link delaying the measurement and the command by `delay_s` in all
    /// (telemetry down + setpoint up, s; 0 = [`Self::step`] exactly): the observer steps on the
    /// measurement `x` (taken `delay_s` before the command will act), the law on `x` predicted
    /// `delay_s` ahead through the commands in flight ([`super::delay`]); `r` and `j_d` are the
    /// reference and its jerk at that time.
    #[allow(clippy::too_many_arguments)]
    pub fn step_delayed(
        &mut self,
        x: &MeasuredState,
        q_meas: Option<&UnitQuaternion<f64>>,
        r: &RefSample,
        j_d: &Vec3,
        yaw: f64,
        limits: &AllocationLimits,
        dt: f64,
        delay_s: f64,
    ) -> FlightStep {
        let delay_s = if delay_s.is_finite() {
            delay_s.clamp(0.0, super::delay::MAX_DELAY_S)
        } else {
            0.0
        };
        let mut observer_fallback = false;
        // The acceleration the measured attitude says was applied (also the lag's evidence).
        let measured = q_meas.and_then(|q| self.applied.applied(q));
        if self.input == ObserverInput::Measured {
            match measured {
                Some(a) => {
                    self.ctrl.record_applied(&a);
                }
                None => observer_fallback = true,
            }
        }
        if self.identify_lag {
            self.identify(x, q_meas, measured, dt, delay_s);
        }
        let u_told = self.ctrl.applied();
        let x_ctl = if delay_s > 0.0 {
            let last = self.ctrl.last_output();
            let from = PredictFrom {
                p: x.p,
                v: x.v,
                a: u_told,
                delta: Vec3::new(last.delta_hat[3], last.delta_hat[4], last.delta_hat[5]),
                delta_rate: self.lead.disturbance_rate(),
            };
            // Not identifying: one lag on every axis, as configured (the law before issue 18).
            let lag = if self.identify_lag {
                Vec3::new(self.lag_s(), self.lag_s(), self.motor_lag_s())
            } else {
                Vec3::repeat(self.lag.configured_s())
            };
            let (p, v) = predict_axes(&from, &self.history, dt, &lag, delay_s);
            MeasuredState { p, v }
        } else {
            *x
        };
        let out = self.ctrl.step_split(x, &x_ctl, r, dt);
        let dh_v = Vec3::new(out.delta_hat[3], out.delta_hat[4], out.delta_hat[5]);
        if self.lead.tau() > 0.0 {
            // Vertically the inner loop is the motors (identified, or configured).
            self.lead.set_vertical_tau(self.motor_lag_s());
        }
        let mut u_cmd = self.lead.command(&out.u, &dh_v, j_d, dt);
        if delay_s > 0.0 {
            // The disturbance is cancelled when the command acts: δ̂ a round trip later.
            u_cmd -= self.lead.disturbance_rate() * delay_s;
        }
        let att = allocate(&u_cmd, yaw, limits);
        let a_cmd = acceleration_from(&att, limits.mass, limits.gravity);
        if out.status.is_ok() {
            self.history.push(a_cmd, att.thrust_n, dt);
        }
        if delay_s > 0.0 {
            // What acts at the vehicle over the coming step of the *measurement's* clock is
            // the command sent a round trip ago: the observer's input stays in the same time
            // as the (delayed) attitude and velocity it is measured against.
            let (a, thrust) = self
                .history
                .sent_ago(delay_s)
                .unwrap_or((a_cmd, att.thrust_n));
            self.ctrl.record_applied(&a);
            self.applied.commanded(thrust, dt);
        } else {
            self.ctrl.record_applied(&a_cmd);
            self.applied.commanded(att.thrust_n, dt);
        }
        FlightStep {
            out,
            u_told,
            u_cmd,
            att,
            observer_fallback,
            x_ctl,
            delay_s,
        }
    }

    /// One step of the inner loop's identification ([`super::delay::LagEstimator`]): the
    /// attitude loop from the horizontal acceleration of the measured attitude (`measured`)
    /// against the command acting then (sent `delay_s` ago); the motors from the vertical
    /// acceleration of the measured velocity (its step's difference) against the collective
    /// acting then, along the measured attitude's thrust axis. The observer's motor model
    /// follows the motors' lag identified.
    fn identify(
        &mut self,
        x: &MeasuredState,
        q_meas: Option<&UnitQuaternion<f64>>,
        measured: Option<Vec3>,
        dt: f64,
        delay_s: f64,
    ) {
        let acting = self.history.sent_ago(delay_s);
        if let (Some(a), Some((c, _))) = (measured, acting) {
            self.lag.update([a.x, a.y], [c.x, c.y], dt);
        }
        let vz = x.v.z;
        if let (Some(prev), Some(q), Some((_, thrust))) = (self.prev_vz, q_meas, acting)
            && dt > 0.0
            && self.mass > 0.0
        {
            let up = (q * Vec3::z()).z;
            let az_cmd = thrust * up / self.mass - self.gravity;
            self.motor_lag
                .update([(vz - prev) / dt, 0.0], [az_cmd, 0.0], dt);
            if self.motor_lag.identified() {
                self.applied.set_tau(self.motor_lag.lag_s());
            }
        }
        self.prev_vz = vz.is_finite().then_some(vz);
    }

    /// The motors' lag the observer's reconstruction and the prediction's vertical axis use
    /// now (s): identified in flight (`identify_lag`) or configured.
    pub fn motor_lag_s(&self) -> f64 {
        if self.identify_lag && self.motor_lag.identified() {
            self.motor_lag.lag_s()
        } else {
            self.applied.tau_s()
        }
    }

    /// The motors' identification ([`LagEstimator`]).
    pub fn motor_lag_estimator(&self) -> &LagEstimator {
        &self.motor_lag
    }

    /// The composite controller (weights, σ, value).
    pub fn controller(&self) -> &Controller {
        &self.ctrl
    }

    /// The composite controller, mutably (σ is computed on demand).
    pub fn controller_mut(&mut self) -> &mut Controller {
        &mut self.ctrl
    }

    /// The bandwidth rule's outcome.
    pub fn bandwidth(&self) -> Bandwidth {
        self.bandwidth
    }

    /// The inner loop's lag the delay prediction uses now (s): identified in flight
    /// (`identify_lag`) or configured.
    pub fn lag_s(&self) -> f64 {
        if self.identify_lag {
            self.lag.lag_s()
        } else {
            self.lag.configured_s()
        }
    }

    /// The lag identification ([`LagEstimator`]).
    pub fn lag_estimator(&self) -> &LagEstimator {
        &self.lag
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn law() -> FlightLaw {
        FlightLaw::new(&FlightLawConfig::daemon_defaults()).unwrap()
    }

    fn limits() -> AllocationLimits {
        AllocationLimits {
            mass: 2.0,
            gravity: 9.8,
            max_tilt_rad: 0.6,
            min_thrust_n: 0.0,
            max_thrust_n: 39.2,
        }
    }

    #[test]
    fn no_delay_is_the_plain_step_bit_for_bit_and_a_delay_predicts_ahead() {
        let (mut a, mut b, mut c) = (law(), law(), law());
        let x0 = MeasuredState {
            p: Vec3::new(0.0, 0.0, 5.0),
            v: Vec3::new(1.0, 0.0, 0.0),
        };
        for l in [&mut a, &mut b, &mut c] {
            l.reset(&x0);
        }
        let q = UnitQuaternion::from_euler_angles(0.02, -0.01, 1.0);
        let (mut last_b, mut last_c) = (None, None);
        for k in 0..300 {
            let t = k as f64 * 0.01;
            let x = MeasuredState {
                p: Vec3::new(t, 0.1 * t.sin(), 5.0),
                v: Vec3::new(1.0, 0.1 * t.cos(), 0.0),
            };
            let r = RefSample {
                p: Vec3::new(t, 0.0, 5.0),
                v: Vec3::new(1.0, 0.0, 0.0),
                ..RefSample::default()
            };
            let j = Vec3::zeros();
            let sa = a.step(&x, Some(&q), &r, &j, 1.0, &limits(), 0.01);
            let sb = b.step_delayed(&x, Some(&q), &r, &j, 1.0, &limits(), 0.01, 0.0);
            assert_eq!(format!("{sa:?}"), format!("{sb:?}"), "step {k}");
            let sc = c.step_delayed(&x, Some(&q), &r, &j, 1.0, &limits(), 0.01, 0.2);
            assert_eq!(sb.x_ctl, x);
            last_b = Some(sb);
            last_c = Some((sc, x));
        }
        // Moving east at 1 m/s: the state acted on is about 0.2 s ahead.
        let (sc, x) = last_c.unwrap();
        assert_eq!(sc.delay_s, 0.2);
        let ahead = sc.x_ctl.p.x - x.p.x;
        assert!((ahead - 0.2).abs() < 0.05, "{ahead}");
        assert!(last_b.unwrap().delay_s == 0.0);
        // Non-finite or excessive delays are clamped.
        let s = c.step_delayed(
            &x0,
            Some(&q),
            &RefSample::default(),
            &Vec3::zeros(),
            1.0,
            &limits(),
            0.01,
            f64::NAN,
        );
        assert_eq!(s.delay_s, 0.0);
        let s = c.step_delayed(
            &x0,
            Some(&q),
            &RefSample::default(),
            &Vec3::zeros(),
            1.0,
            &limits(),
            0.01,
            9.0,
        );
        assert_eq!(s.delay_s, super::super::delay::MAX_DELAY_S);
    }
}
