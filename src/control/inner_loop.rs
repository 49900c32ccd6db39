//! The autopilot's inner loop as the position controller sees it, and what the observer must
//! be told about it.
//!
//! The composite controller's ESO (7) is told the input `u` that acted on the plant over each
//! step. On a real autopilot the commanded attitude and thrust are followed through the
//! attitude and motor loops: PX4 v1.17 (SIH) follows an attitude step like
//! `ω_n² e^{−Ls} / (s² + 2ζω_n s + ω_n²)` with ω_n ≈ 10.5 rad/s, ζ ≈ 1.1, L ≈ 22 ms
//! (`scripts/px4_identify.py`, `configs/px4-sih-identified.json`): an effective lag
//! `L + 2ζ/ω_n ≈ 0.23 s`. In one axis, with the plant `s v = δ + G(s) u` (G the inner loop),
//! the ESO's estimate is (derivation in docs/flying-px4.md)
//!
//! ```text
//!   δ̂ = Q(s) [s v − u_told],   Q(s) = w0² / (s + w0)²,
//! ```
//!
//! so telling it `u_told = u` books `(G − 1) u`, the inner loop's lag, as disturbance, and feeds
//! it back through `u_d = … − δ̂`. With the outer law `u = a_d − δ̂ − C(s) e_p`,
//! `C(s) = (K_p + K_v) s + K_p K_v` (backstepping), the closed loop's characteristic equation is
//!
//! ```text
//!   s² [1 + Q(s)(G(s) − Ĝ(s))] + G(s) C(s) = 0,     Ĝ = what the observer is told per unit u,
//! ```
//!
//! i.e. the outer loop `s² + G C` (stable, ≈ 35–40° of phase margin through PX4's lag with ADP1's
//! gains) perturbed by `S(s) Q(s)(G − Ĝ)`, `S = s²/(s² + G C)` its sensitivity (peak ≈ 1.5–2).
//! By the small-gain theorem it stays stable while `|S Q (G − Ĝ)| < 1`; with `|S| ≤ 2` we ask
//! `|Q(jω)| |G(jω) − Ĝ(jω)| ≤ 0.5`. Told the command (`Ĝ = 1`), PX4's 0.23 s lag allows only
//! w0 ≲ 4 (a linear simulation of this loop with PX4's identified model cycles from w0 ≈ 6 with
//! ADP1's gains and ≈ 4 with DR's), and the paper's w0 = 10 is beyond it: the limit cycle of
//! issue 10.
//!
//! The fix is to tell the observer what was *applied*: the acceleration `R(q_meas) e_z T̂/m − g e_z`
//! reconstructed from the **measured** attitude (ATTITUDE_QUATERNION) and the thrust command
//! passed through the identified motor lag `T̂ = T_cmd/(τ_T s + 1)` ([`AppliedAcceleration`]).
//! Then `u_told = Ĝ u` with `Ĝ ≈ G`, the observer's loop gain is `|Q (G − Ĝ)|`, set by what the
//! reconstruction misses (the motor-lag mismatch and the attitude sample's age, tens of ms), and
//! [`max_observer_bandwidth`] picks the largest w0 that keeps it below a margin. The remaining
//! outer loop `s² + G(s)(K_v s + K_p K_v) = 0` (backstepping gains) keeps ≈ 35–40° of phase
//! margin through PX4's attitude lag with the paper's ADP1 gains.
//!
//! Frames: ENU / body FLU, SI units, as the rest of [`super`].

use super::{AttitudeThrust, Vec3, acceleration_from, all_finite3};
use nalgebra::UnitQuaternion;

/// Reconstructs the acceleration the vehicle really applied over each control step from the
/// measured attitude and the thrust command passed through a first-order motor lag.
///
/// Per step `k` (of length `dt`, ending at the measurement): [`Self::applied`] with the
/// attitude measured now returns the mean of the accelerations at the previous and the current
/// measured attitude (trapezoid over the step) with the thrust the motors had reached; then
/// [`Self::commanded`] with the thrust just sent advances the motor-lag state over the coming
/// step. Non-finite inputs are ignored (the previous value is kept).
#[derive(Clone, Debug)]
pub struct AppliedAcceleration {
    tau_s: f64,
    mass: f64,
    gravity: f64,
    /// The motors' collective (N) now (the end of the step being flown), once a command was seen.
    thrust_n: Option<f64>,
    /// Its mean over the step being flown (what acted on average), N.
    thrust_mean_n: Option<f64>,
    /// Acceleration at the previous measured attitude (m/s², ENU).
    prev: Option<Vec3>,
}

impl AppliedAcceleration {
    /// A reconstruction for a vehicle of `mass` (kg) under `gravity` (m/s²), with the motors'
    /// first-order time constant `tau_s` (s, ≥ 0; 0 = the thrust is applied at once).
    pub fn new(tau_s: f64, mass: f64, gravity: f64) -> Self {
        Self {
            tau_s: if tau_s.is_finite() {
                tau_s.max(0.0)
            } else {
                0.0
            },
            mass,
            gravity,
            thrust_n: None,
            thrust_mean_n: None,
            prev: None,
        }
    }

    /// Forget the history (a new flight, or after a telemetry gap).
    pub fn reset(&mut self) {
        self.thrust_n = None;
        self.thrust_mean_n = None;
        self.prev = None;
    }

    /// The acceleration applied over the step that ends now, with the attitude `q_enu_flu`
    /// measured now. `None` until a thrust command has been seen, or if `q` is not finite.
    pub fn applied(&mut self, q_enu_flu: &UnitQuaternion<f64>) -> Option<Vec3> {
        let thrust_n = self.thrust_mean_n?;
        if !q_enu_flu.coords.iter().all(|c| c.is_finite()) {
            return None;
        }
        let att = AttitudeThrust {
            q_enu_flu: *q_enu_flu,
            thrust_n,
            tilt_limited: false,
            thrust_limited: false,
        };
        let now = acceleration_from(&att, self.mass, self.gravity);
        if !all_finite3(&now) {
            return None;
        }
        let mean = match self.prev {
            Some(p) => (p + now) * 0.5,
            None => now,
        };
        self.prev = Some(now);
        Some(mean)
    }

    /// The collective thrust command (N) sent now, held for the coming step of `dt` s (the
    /// expected step; the next [`Self::applied`] uses the mean over it). Exact for a
    /// first-order lag: `f(t) = T + (f0 − T) e^{−t/τ}`.
    pub fn commanded(&mut self, thrust_n: f64, dt: f64) {
        if !(thrust_n.is_finite() && dt.is_finite() && dt > 0.0) {
            return;
        }
        let f0 = self.thrust_n.unwrap_or(thrust_n);
        let (decay, mean_w) = if self.tau_s > 0.0 {
            let d = (-dt / self.tau_s).exp();
            (d, (self.tau_s / dt) * (1.0 - d))
        } else {
            (0.0, 0.0)
        };
        self.thrust_mean_n = Some(thrust_n + (f0 - thrust_n) * mean_w);
        self.thrust_n = Some(thrust_n + (f0 - thrust_n) * decay);
    }

    /// The motors' time constant (s).
    pub fn tau_s(&self) -> f64 {
        self.tau_s
    }

    /// Use the motors' time constant `tau_s` (s, ≥ 0; non-finite is ignored) from the next
    /// step on (the lag identified in flight).
    pub fn set_tau(&mut self, tau_s: f64) {
        if tau_s.is_finite() {
            self.tau_s = tau_s.max(0.0);
        }
    }

    /// The motors' collective as last reconstructed: at the end of the step and its mean over
    /// it (N).
    pub fn thrust_n(&self) -> Option<(f64, f64)> {
        Some((self.thrust_n?, self.thrust_mean_n?))
    }
}

/// The feed-forward through the inner loop: the autopilot follows every command with its lag
/// τ, so the parts of the composite law known ahead of time — the reference's acceleration
/// `a_d` and the observer's disturbance cancellation `−δ̂_v` — are sent τ early:
///
/// ```text
///   u_cmd = u + τ (j_d − δ̂̇_v)      ≈  a_d(t + τ) − δ̂_v(t + τ) + (feedback at t),
/// ```
///
/// i.e. the first-order inversion `u + τ u̇` of a lag `1/(τ s + 1)` applied to the feed-forward
/// path only. `j_d` is the reference's jerk, `δ̂̇_v` the observer's rate (its step's finite
/// difference, low-passed at the observer's own time constant `1/w0`: it holds no information
/// above w0). The feedback terms are not led: their loop keeps its phase margin through the lag
/// (module docs), and leading them would only add the velocity estimate's noise. Without it the
/// drag cancellation reaches the vehicle late by the observer's `2/w0` plus the inner loop's
/// lag, which is most of the tracking error on PX4. `tau = 0` passes `u` through.
#[derive(Clone, Debug)]
pub struct LeadCompensation {
    tau: f64,
    tau_z: f64,
    filter_tau: f64,
    prev_dh: Option<Vec3>,
    dh_rate: Vec3,
}

impl LeadCompensation {
    /// Lead over `tau` s (≥ 0), `δ̂̇` low-passed with time constant `filter_tau` s (≥ 0).
    pub fn new(tau: f64, filter_tau: f64) -> Self {
        let nn = |x: f64| if x.is_finite() { x.max(0.0) } else { 0.0 };
        Self {
            tau: nn(tau),
            tau_z: nn(tau),
            filter_tau: nn(filter_tau),
            prev_dh: None,
            dh_rate: Vec3::zeros(),
        }
    }

    /// The lead time τ (s).
    pub fn tau(&self) -> f64 {
        self.tau
    }

    /// The vertical axis's lead time (s): [`Self::tau`] unless [`Self::set_vertical_tau`].
    pub fn vertical_tau(&self) -> f64 {
        self.tau_z
    }

    /// Lead the vertical axis by `tau_z` s (≥ 0) from now on: the vertical acceleration follows
    /// the collective through the motors' lag, not the attitude loop's (PX4 SIH: 0.05 s
    /// against 0.20 s). Non-finite: unchanged.
    pub fn set_vertical_tau(&mut self, tau_z: f64) {
        if tau_z.is_finite() {
            self.tau_z = tau_z.max(0.0);
        }
    }

    /// Low-pass `δ̂̇` with time constant `filter_tau` s (≥ 0) from now on, keeping its state.
    pub fn set_filter_tau(&mut self, filter_tau: f64) {
        self.filter_tau = if filter_tau.is_finite() {
            filter_tau.max(0.0)
        } else {
            0.0
        };
    }

    /// Forget the observer's history (a new flight).
    pub fn reset(&mut self) {
        self.prev_dh = None;
        self.dh_rate = Vec3::zeros();
    }

    /// The command for this step: `u + τ (j_d − δ̂̇_v)` (τ per axis: [`Self::tau`]
    /// horizontally, [`Self::vertical_tau`] vertically). `u` is the composite law's output,
    /// `delta_hat_v` the observer's δ̂_v of this step, `j_d` the reference's jerk (m/s³), `dt`
    /// the step (s). Non-finite results return `u` unchanged.
    pub fn command(&mut self, u: &Vec3, delta_hat_v: &Vec3, j_d: &Vec3, dt: f64) -> Vec3 {
        if let Some(prev) = self.prev_dh
            && dt > 0.0
        {
            let raw = (delta_hat_v - prev) / dt;
            let k = if self.filter_tau > 0.0 {
                1.0 - (-dt / self.filter_tau).exp()
            } else {
                1.0
            };
            self.dh_rate += (raw - self.dh_rate) * k;
        }
        self.prev_dh = Some(*delta_hat_v);
        let lead = (j_d - self.dh_rate).component_mul(&Vec3::new(self.tau, self.tau, self.tau_z));
        let out = u + lead;
        if all_finite3(&out) { out } else { *u }
    }

    /// The observer's filtered rate δ̂̇_v (m/s³).
    pub fn disturbance_rate(&self) -> Vec3 {
        self.dh_rate
    }
}

/// `|Q(jω)| = w0² / (ω² + w0²)`, the magnitude of the ESO's disturbance filter (7) on one axis.
pub fn observer_filter_gain(w0: f64, omega: f64) -> f64 {
    w0 * w0 / (omega * omega + w0 * w0)
}

/// Worst loop gain `max_ω |Q(jω)| · 2|sin(ωT/2)|` of the observer's path when the input it is
/// told runs `lag_s` ahead of the input that acts: `|G − Ĝ| ≤ |1 − e^{−jωT}| = 2|sin(ωT/2)|`
/// for a residual delay T with `|G| ≤ 1` (a first-order lag τ, `|1 − 1/(1 + jωτ)| ≤ ωτ`, is
/// covered by T = τ up to ωτ ≈ 1, where `|Q|` is already small). Scanned on a log grid.
pub fn observer_loop_gain(w0: f64, lag_s: f64) -> f64 {
    if lag_s <= 0.0 {
        return 0.0;
    }
    let mut worst: f64 = 0.0;
    // ω from w0/100 to 100 w0, 400 points per decade.
    for i in 0..=1600 {
        let omega = w0 * 10f64.powf(-2.0 + i as f64 / 400.0);
        let g = observer_filter_gain(w0, omega) * 2.0 * (omega * lag_s / 2.0).sin().abs();
        worst = worst.max(g);
    }
    worst
}

/// The largest ESO bandwidth w0 (rad/s) whose observer loop gain through a residual lag
/// `lag_s` stays at or below `margin` (see the module docs: 0.5 leaves room for an outer-loop
/// sensitivity peak of 2). For small lags this is `w0 ≈ 2·margin/lag`. `f64::INFINITY` for no
/// lag.
pub fn max_observer_bandwidth(lag_s: f64, margin: f64) -> f64 {
    if !(lag_s.is_finite() && lag_s > 0.0) {
        return f64::INFINITY;
    }
    // observer_loop_gain grows monotonically with w0 for a fixed lag: bisect.
    let (mut lo, mut hi) = (1e-3 / lag_s, 1e3 / lag_s);
    for _ in 0..80 {
        let mid = (lo * hi).sqrt();
        if observer_loop_gain(mid, lag_s) <= margin {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    lo
}

/// Effective lag (s) of the identified second-order-with-delay attitude response
/// `ω_n² e^{−Ls}/(s² + 2ζω_n s + ω_n²)`: its dead time plus its mean delay `2ζ/ω_n`.
pub fn attitude_effective_lag(wn: f64, zeta: f64, delay_s: f64) -> f64 {
    delay_s + 2.0 * zeta / wn
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::FRAC_PI_2;

    fn level(yaw: f64) -> UnitQuaternion<f64> {
        UnitQuaternion::from_euler_angles(0.0, 0.0, yaw)
    }

    #[test]
    fn hover_thrust_at_level_attitude_is_zero_acceleration() {
        let (m, g) = (1.5, 9.81);
        let mut a = AppliedAcceleration::new(0.03, m, g);
        assert!(a.applied(&level(0.3)).is_none(), "no thrust seen yet");
        for _ in 0..200 {
            a.commanded(m * g, 0.01);
        }
        let u = a.applied(&level(FRAC_PI_2)).unwrap();
        assert!(u.norm() < 1e-9, "{u:?}");
    }

    #[test]
    fn the_motor_lag_is_first_order_in_the_mean() {
        // A thrust step from 10 N to 20 N: after n steps of dt the reconstructed collective
        // follows the mean of the exact exponential over each step.
        let (tau, dt) = (0.05, 0.01);
        let mut a = AppliedAcceleration::new(tau, 1.0, 9.81);
        a.commanded(10.0, dt);
        for k in 0..10 {
            a.commanded(20.0, dt);
            let (end, mean) = a.thrust_n().unwrap();
            let t0 = k as f64 * dt;
            let exact_end = 20.0 - 10.0 * (-(t0 + dt) / tau).exp();
            // mean over [t0, t0 + dt] of 20 − 10 e^{−t/τ}
            let exact_mean =
                20.0 - 10.0 * (tau / dt) * ((-t0 / tau).exp() - (-(t0 + dt) / tau).exp());
            assert!(
                (end - exact_end).abs() < 1e-9,
                "k={k}: {end} vs {exact_end}"
            );
            assert!(
                (mean - exact_mean).abs() < 1e-9,
                "k={k}: {mean} vs {exact_mean}"
            );
        }
        for _ in 0..100 {
            a.commanded(20.0, dt);
        }
        assert!((a.thrust_n().unwrap().0 - 20.0).abs() < 1e-6);
    }

    #[test]
    fn a_tilt_gives_the_horizontal_acceleration_of_its_thrust() {
        let (m, g) = (2.0, 9.8);
        let mut a = AppliedAcceleration::new(0.0, m, g);
        let tilt = 0.2f64;
        let thrust = m * g / tilt.cos();
        a.commanded(thrust, 0.01);
        // pitch forward about body y (FLU: +pitch about y tips the nose down? use a rotation
        // about East's perpendicular): rotate Up towards +x (East).
        let q = UnitQuaternion::from_axis_angle(&Vec3::y_axis(), tilt);
        let u = a.applied(&q).unwrap();
        assert!((u.x - g * tilt.tan()).abs() < 1e-9, "{u:?}");
        assert!(u.y.abs() < 1e-12 && u.z.abs() < 1e-9);
        // second sample: the trapezoid of two equal attitudes is the same
        let u2 = a.applied(&q).unwrap();
        assert!((u2 - u).norm() < 1e-12);
        // non-finite attitude is refused
        let bad = UnitQuaternion::new_unchecked(nalgebra::Quaternion::new(f64::NAN, 0.0, 0.0, 0.0));
        assert!(a.applied(&bad).is_none());
    }

    #[test]
    fn the_lead_sends_the_feed_forward_early() {
        // δ̂ rising at 1 m/s³ and a reference jerk of 0.5: the command leads by τ (0.5 − 1).
        let mut l = LeadCompensation::new(0.2, 0.05);
        let u = Vec3::new(1.0, 0.0, 0.0);
        let j = Vec3::new(0.5, 0.0, 0.0);
        let mut out = Vec3::zeros();
        for k in 0..200 {
            let dh = Vec3::new(0.01 * k as f64, 0.0, 0.0);
            out = l.command(&u, &dh, &j, 0.01);
        }
        assert!((l.disturbance_rate().x - 1.0).abs() < 1e-6);
        assert!((out.x - (1.0 + 0.2 * (0.5 - 1.0))).abs() < 1e-6, "{out:?}");
        // the vertical axis leads by its own time
        let mut v = LeadCompensation::new(0.2, 0.05);
        v.set_vertical_tau(0.05);
        let (uz, jz) = (Vec3::zeros(), Vec3::new(1.0, 0.0, 1.0));
        v.command(&uz, &Vec3::zeros(), &jz, 0.01);
        let o = v.command(&uz, &Vec3::zeros(), &jz, 0.01);
        assert!(
            (o.x - 0.2).abs() < 1e-12 && (o.z - 0.05).abs() < 1e-12,
            "{o:?}"
        );
        v.set_vertical_tau(f64::NAN);
        assert_eq!(v.vertical_tau(), 0.05);
        // no lead: passes through; the first step has no rate yet
        let mut off = LeadCompensation::new(0.0, 0.05);
        assert_eq!(off.command(&u, &Vec3::zeros(), &j, 0.01), u);
        let mut first = LeadCompensation::new(0.2, 0.05);
        let o = first.command(&u, &Vec3::repeat(3.0), &Vec3::zeros(), 0.01);
        assert_eq!(o, u);
        // non-finite input leaves u
        let mut bad = LeadCompensation::new(0.2, 0.05);
        assert_eq!(
            bad.command(&u, &Vec3::zeros(), &Vec3::repeat(f64::NAN), 0.01),
            u
        );
    }

    #[test]
    fn bandwidth_limit_matches_the_small_lag_formula_and_is_monotone() {
        // For a pure delay the worst gain of Q(jω)·2 sin(ωT/2) ≈ w0 T / 2 when w0 T ≪ 1.
        let g = observer_loop_gain(1.0, 0.01);
        assert!((g - 0.005).abs() < 5e-4, "{g}");
        let w = max_observer_bandwidth(0.02, 0.5);
        assert!((w * 0.02 - 1.0).abs() < 0.15, "w0 = {w}");
        assert!(observer_loop_gain(w, 0.02) <= 0.5 + 1e-9);
        assert!(observer_loop_gain(w * 1.05, 0.02) > 0.5);
        assert!(max_observer_bandwidth(0.04, 0.5) < w);
        assert_eq!(max_observer_bandwidth(0.0, 0.5), f64::INFINITY);
    }

    #[test]
    fn px4s_attitude_lag_does_not_allow_the_papers_bandwidth() {
        // The identified PX4 SIH attitude loop (configs/px4-sih-identified.json): told the
        // command, the paper's w0 = 10 is far past the margin; told the measured attitude (a
        // residual of one 100 Hz sample and the motor lag), it is well inside.
        let lag = attitude_effective_lag(10.5, 1.11, 0.022);
        assert!((0.2..0.26).contains(&lag), "{lag}");
        assert!(observer_loop_gain(10.0, lag) > 0.9);
        let w = max_observer_bandwidth(lag, 0.5);
        assert!((3.0..5.0).contains(&w), "{w}");
        assert!(max_observer_bandwidth(0.01 + 0.05, 0.5) > 10.0);
    }
}
