//! Extended state observer, the paper's eq. (7), on the full measured state `X = [p; v] ∈ R⁶`.
//!
//! ```text
//! x̂' = δ̂ + g u + ϖ1 (x − x̂),   δ̂' = ϖ2 (x − x̂),   ϖ1 = 2 w0 I6,  ϖ2 = w0² I6,  g = [0; I3]
//! ```
//! `x̂` estimates `X` (m, m/s, ENU), `δ̂` the comprehensive disturbance `δ = f(X) + D(t)` of (43):
//! its position rows estimate `v` (since `f = [v; −Πv/m]`), its velocity rows the unmodelled
//! acceleration (m/s²). The error dynamics (8) decouple into six identical 2×2 channels with the
//! double eigenvalue `−w0`, so `δ̂/δ = w0²/(s + w0)²` per channel.
//!
//! # Discretisation (exact, FOH measurement, ZOH input)
//! Each channel `z = [x̂_i; δ̂_i]` obeys `z' = A z + B_x x(t) + B_b b`, with
//! `A = [[−2w0, 1], [−w0², 0]]`, `B_x = [2w0; w0²]`, `B_b = [1; 0]`, `b = (g u)_i`.
//! Over one step `[t_k, t_k + h]` the measurement is taken **first-order-hold** (linear between
//! the previous sample `x_k` and the new one `x_{k+1}`: causal, since the update happens at
//! `t_{k+1}`), the applied input **zero-order-hold**. The solution is then exact:
//! `z_{k+1} = Φ z_k + Γ0 x_k + Γ1 (x_{k+1} − x_k) + Γb b_k`, with
//! `Φ = e^{Ah} = e^{−w0 h} (I + (A + w0 I) h)` (repeated eigenvalue, closed form) and the
//! Γ's from the integrals `Iₙ = ∫₀ʰ σⁿ e^{−w0 σ} dσ` (closed form, or their Taylor series when
//! `w0 h < 1` to avoid cancellation). The coefficients are recomputed only when `dt` changes.
//! A continuous measurement that is piecewise linear is therefore reproduced to round-off; a
//! smooth one to `O(h²)` of its curvature, for any `w0 h` (tested at `w0 h = 0.1`).
//!
//! `w0 · dt_max ≤ 1` is required at construction: the scheme is stable for any step, but an
//! observer faster than the sampling cannot be supported by the data.

use super::{ControlError, MeasuredState, Vec3, Vec6, positive};

/// Largest admissible `w0 · dt_max`.
pub const MAX_W0_DT: f64 = 1.0;

/// The observer's sampling rule, the one place it is written: `w0` and `dt_max` finite and
/// positive, `w0 · dt_max ≤ 1` (an observer faster than the sampling cannot be supported by
/// the data; the scheme itself is stable for any step).
pub fn check_sampling(w0: f64, dt_max: f64) -> Result<(), ControlError> {
    positive("w0", w0)?;
    positive("dt_max", dt_max)?;
    if w0 * dt_max > MAX_W0_DT {
        return Err(ControlError::OutOfRange {
            name: "w0",
            value: w0,
            reason: "w0 * dt_max must be <= 1 (observer faster than the sampling)",
        });
    }
    Ok(())
}

/// Per-channel discrete coefficients for one step length.
#[derive(Clone, Copy, Debug, PartialEq)]
struct Coeffs {
    dt: f64,
    phi: [[f64; 2]; 2],
    g0: [f64; 2],
    g1: [f64; 2],
    gb: [f64; 2],
}

/// `Iₙ(h) = ∫₀ʰ σⁿ e^{−w σ} dσ` for n = 0, 1, 2.
fn integrals(w: f64, h: f64) -> [f64; 3] {
    let x = w * h;
    if x < 1.0 {
        // Iₙ = h^{n+1} Σ_k (−x)^k / (k! (n + k + 1)); 30 terms: 1/30! ≪ ε.
        let mut out = [0.0; 3];
        for (n, o) in out.iter_mut().enumerate() {
            let mut term = 1.0; // (−x)^k / k!
            let mut sum = 0.0;
            for k in 0..30 {
                sum += term / (n + k + 1) as f64;
                term *= -x / (k + 1) as f64;
            }
            *o = sum * h.powi(n as i32 + 1);
        }
        out
    } else {
        let e = (-x).exp();
        [
            (1.0 - e) / w,
            (1.0 - e * (1.0 + x)) / (w * w),
            (2.0 - e * (2.0 + 2.0 * x + x * x)) / (w * w * w),
        ]
    }
}

impl Coeffs {
    fn new(w: f64, h: f64) -> Self {
        let e = (-w * h).exp();
        let [i0, i1, i2] = integrals(w, h);
        let phi = [
            [e * (1.0 - w * h), e * h],
            [-w * w * h * e, e * (1.0 + w * h)],
        ];
        let g0 = [1.0 - e * (1.0 - w * h), w * w * h * e];
        let c0 = i0 - i1 / h;
        let c1 = i1 - i2 / h;
        let g1 = [2.0 * w * c0 - w * w * c1, w * w * c0 - w * w * w * c1];
        let gb = [i0 - w * i1, -w * w * i1];
        Self {
            dt: h,
            phi,
            g0,
            g1,
            gb,
        }
    }
}

/// The ESO (7). See the module docs for the discretisation.
#[derive(Clone, Debug)]
pub struct Eso {
    w0: f64,
    dt_max: f64,
    x_hat: Vec6,
    d_hat: Vec6,
    /// Previous measurement (start of the FOH interval).
    x_prev: Vec6,
    c: Coeffs,
    /// The position rows are told the measured velocity (see [`Eso::set_known_velocity`]).
    known_velocity: bool,
}

impl Eso {
    /// An observer with bandwidth `w0` (rad/s) accepting steps `0 < dt ≤ dt_max` (s).
    /// Errors: `w0`, `dt_max` not finite/positive, or `w0 · dt_max > 1`.
    /// Starts at `x̂ = 0, δ̂ = 0`; call [`Eso::reset`] with the first measurement.
    pub fn new(w0: f64, dt_max: f64) -> Result<Self, ControlError> {
        check_sampling(w0, dt_max)?;
        Ok(Self {
            w0,
            dt_max,
            x_hat: Vec6::zeros(),
            d_hat: Vec6::zeros(),
            x_prev: Vec6::zeros(),
            c: Coeffs::new(w0, dt_max),
            known_velocity: false,
        })
    }

    /// Tell the position rows the measured velocity as their input (`b_p = v`, the mean of the
    /// step's two velocity samples, held over the step): `p̂' = δ̂_p + v + 2w0 (p − p̂)`, so
    /// `δ̂_p` estimates `ṗ − v` — what the measured velocity does not explain of the measured
    /// position — instead of `v` itself (the paper's (7), where `f = [v; …]` is all unknown).
    /// The velocity rows are unchanged. Used by [`super::DrReading::BacksteppingFull`].
    pub fn set_known_velocity(&mut self, on: bool) {
        self.known_velocity = on;
    }

    /// `x̂(0) = x(0)`, `δ̂(0) = 0`. A non-finite `x0` resets to zero instead.
    pub fn reset(&mut self, x0: &MeasuredState) {
        let x = if x0.is_finite() {
            x0.x()
        } else {
            Vec6::zeros()
        };
        self.x_hat = x;
        self.x_prev = x;
        self.d_hat = Vec6::zeros();
    }

    /// The observer bandwidth w0 (rad/s).
    pub fn w0(&self) -> f64 {
        self.w0
    }

    /// Fly on with bandwidth `w0` (rad/s), keeping the estimates `x̂`, `δ̂` and the last
    /// measurement: a change of gains in flight, not a new start. Errors as [`Eso::new`]; on an
    /// error nothing changes.
    pub fn set_bandwidth(&mut self, w0: f64) -> Result<(), ControlError> {
        check_sampling(w0, self.dt_max)?;
        self.w0 = w0;
        self.c = Coeffs::new(w0, self.c.dt);
        Ok(())
    }

    /// One step of length `dt` (s) ending at the new measurement `x`, with `u_applied` (m/s²,
    /// ENU) the virtual acceleration that was held over the step. Returns `false` and leaves the
    /// state untouched if `x`, `u_applied` or `dt` is non-finite, or `dt ∉ (0, dt_max]`.
    pub fn update(&mut self, x: &MeasuredState, u_applied: &Vec3, dt: f64) -> bool {
        match self.propose(x, u_applied, dt) {
            Some((xh, dh)) => {
                self.commit(x, xh, dh);
                true
            }
            None => false,
        }
    }

    /// The state after a step, without committing it (used by the controller so that a rejected
    /// step leaves every internal state untouched). Updates the cached coefficients if `dt` is new.
    pub(crate) fn propose(
        &mut self,
        x: &MeasuredState,
        u_applied: &Vec3,
        dt: f64,
    ) -> Option<(Vec6, Vec6)> {
        let ok = dt.is_finite()
            && dt > 0.0
            && dt <= self.dt_max
            && x.is_finite()
            && super::all_finite3(u_applied);
        if !ok {
            return None;
        }
        Some(self.propose_unchecked(x, u_applied, dt))
    }

    /// [`Eso::propose`] for inputs the caller has already checked (finite, `0 < dt ≤ dt_max`).
    #[inline(always)]
    pub(crate) fn propose_unchecked(
        &mut self,
        x: &MeasuredState,
        u_applied: &Vec3,
        dt: f64,
    ) -> (Vec6, Vec6) {
        if dt != self.c.dt {
            self.c = Coeffs::new(self.w0, dt);
        }
        let c = &self.c;
        let xn = [x.p.x, x.p.y, x.p.z, x.v.x, x.v.y, x.v.z];
        let mut b = [0.0, 0.0, 0.0, u_applied.x, u_applied.y, u_applied.z];
        if self.known_velocity {
            let vk = &self.x_prev.data.0[0][3..6];
            for i in 0..3 {
                b[i] = 0.5 * (xn[3 + i] + vk[i]);
            }
        }
        let (z0, z1, xk) = (
            &self.x_hat.data.0[0],
            &self.d_hat.data.0[0],
            &self.x_prev.data.0[0],
        );
        let mut xh = [0.0; 6];
        let mut dh = [0.0; 6];
        for i in 0..6 {
            let dx = xn[i] - xk[i];
            xh[i] = c.phi[0][0] * z0[i]
                + c.phi[0][1] * z1[i]
                + c.g0[0] * xk[i]
                + c.g1[0] * dx
                + c.gb[0] * b[i];
            dh[i] = c.phi[1][0] * z0[i]
                + c.phi[1][1] * z1[i]
                + c.g0[1] * xk[i]
                + c.g1[1] * dx
                + c.gb[1] * b[i];
        }
        (Vec6::from(xh), Vec6::from(dh))
    }

    #[inline(always)]
    pub(crate) fn commit(&mut self, x: &MeasuredState, xh: Vec6, dh: Vec6) {
        self.x_hat = xh;
        self.d_hat = dh;
        self.x_prev = x.x();
    }

    /// `x̂ = [p̂; v̂]` (m, m/s, ENU).
    pub fn x_hat(&self) -> Vec6 {
        self.x_hat
    }

    /// `δ̂ = [δ̂_p; δ̂_v]`: position rows in m/s, velocity rows in m/s² (ENU).
    pub fn delta_hat(&self) -> Vec6 {
        self.d_hat
    }
}

/// Steady-state amplitude ratio `|δ̃/δ|(jω) = ω √(ω² + 4 w0²) / (ω² + w0²)` of the ESO's
/// disturbance-estimation error for a sinusoidal disturbance of angular frequency `ω` (from the
/// error dynamics (8): `δ̃/δ = s (s + 2 w0)/(s + w0)²`).
pub fn sinusoid_error_gain(w0: f64, omega: f64) -> f64 {
    omega * (omega * omega + 4.0 * w0 * w0).sqrt() / (omega * omega + w0 * w0)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Continuous (7) for one channel, RK4 with `n` sub-steps over `[t0, t0 + h]`, measurement
    /// `xf(t)` continuous, input `b` constant.
    fn rk4_channel(
        w: f64,
        z: [f64; 2],
        xf: &dyn Fn(f64) -> f64,
        b: f64,
        t0: f64,
        h: f64,
        n: usize,
    ) -> [f64; 2] {
        let f = |t: f64, z: [f64; 2]| {
            let ex = xf(t) - z[0];
            [z[1] + b + 2.0 * w * ex, w * w * ex]
        };
        let dt = h / n as f64;
        let mut z = z;
        for k in 0..n {
            let t = t0 + k as f64 * dt;
            let k1 = f(t, z);
            let k2 = f(
                t + dt / 2.0,
                [z[0] + dt / 2.0 * k1[0], z[1] + dt / 2.0 * k1[1]],
            );
            let k3 = f(
                t + dt / 2.0,
                [z[0] + dt / 2.0 * k2[0], z[1] + dt / 2.0 * k2[1]],
            );
            let k4 = f(t + dt, [z[0] + dt * k3[0], z[1] + dt * k3[1]]);
            z[0] += dt / 6.0 * (k1[0] + 2.0 * k2[0] + 2.0 * k3[0] + k4[0]);
            z[1] += dt / 6.0 * (k1[1] + 2.0 * k2[1] + 2.0 * k3[1] + k4[1]);
        }
        z
    }

    fn state(p: f64, v: f64) -> MeasuredState {
        MeasuredState {
            p: Vec3::new(p, 0.0, 0.0),
            v: Vec3::new(v, 0.0, 0.0),
        }
    }

    #[test]
    fn rejects_bad_config() {
        assert!(matches!(
            Eso::new(0.0, 0.01),
            Err(ControlError::NonPositive { name: "w0", .. })
        ));
        assert!(matches!(
            Eso::new(-1.0, 0.01),
            Err(ControlError::NonPositive { name: "w0", .. })
        ));
        assert!(matches!(
            Eso::new(f64::NAN, 0.01),
            Err(ControlError::NonPositive { .. })
        ));
        assert!(matches!(
            Eso::new(10.0, 0.0),
            Err(ControlError::NonPositive { name: "dt_max", .. })
        ));
        assert!(matches!(
            Eso::new(10.0, 0.2),
            Err(ControlError::OutOfRange { name: "w0", .. })
        ));
        assert!(Eso::new(10.0, 0.1).is_ok());
    }

    #[test]
    fn series_and_closed_form_integrals_agree() {
        let w = 3.0;
        for &h in &[0.3, 1.0 / 3.0 - 1e-9, 1.0 / 3.0 + 1e-9, 0.5] {
            let a = integrals(w, h);
            let e = (-w * h).exp();
            let x = w * h;
            let b = [
                (1.0 - e) / w,
                (1.0 - e * (1.0 + x)) / (w * w),
                (2.0 - e * (2.0 + 2.0 * x + x * x)) / (w * w * w),
            ];
            for n in 0..3 {
                assert!(
                    (a[n] - b[n]).abs() <= 1e-12 * b[n].abs(),
                    "n={n} h={h}: {a:?} vs {b:?}"
                );
            }
        }
    }

    /// Exact for a piecewise-linear measurement, and O(h²) for a smooth one, at w0·dt = 0.1:
    /// compared with a fine RK4 of the continuous (7).
    #[test]
    fn discretisation_matches_continuous_solution_at_w0dt_0_1() {
        let w0 = 10.0;
        let h = 0.01; // w0 h = 0.1
        // (a) continuous x(t) that is linear on each sample interval (slopes vary), u varying.
        let samples: Vec<f64> = (0..=200)
            .map(|k| ((k * 7919) % 13) as f64 * 0.1 - 0.6)
            .collect();
        let xf = |t: f64| {
            let k = ((t / h).floor() as usize).min(199);
            let s = (t - k as f64 * h) / h;
            samples[k] + s * (samples[k + 1] - samples[k])
        };
        let mut eso = Eso::new(w0, 0.02).unwrap();
        eso.reset(&MeasuredState {
            p: Vec3::zeros(),
            v: Vec3::new(samples[0], 0.0, 0.0),
        });
        let mut z = [samples[0], 0.0];
        let mut max_err: f64 = 0.0;
        for k in 0..200 {
            let b = (k as f64 * 0.37).sin();
            // channel 3 (v_x) receives u_x; feed the same continuous x(t) there.
            let t0 = k as f64 * h;
            z = rk4_channel(w0, z, &xf, b, t0, h, 400);
            let meas = MeasuredState {
                p: Vec3::zeros(),
                v: Vec3::new(samples[k + 1], 0.0, 0.0),
            };
            assert!(eso.update(&meas, &Vec3::new(b, 0.0, 0.0), h));
            max_err = max_err
                .max((eso.x_hat()[3] - z[0]).abs())
                .max((eso.delta_hat()[3] - z[1]).abs());
        }
        assert!(max_err < 1e-9, "piecewise-linear: max error {max_err}");

        // (b) smooth x(t) = sin(3t) + 0.5 t, position channel (no input): error ≪ signal.
        let xs = |t: f64| (3.0 * t).sin() + 0.5 * t;
        let mut eso = Eso::new(w0, 0.02).unwrap();
        eso.reset(&state(xs(0.0), 0.0));
        let mut z = [xs(0.0), 0.0];
        let mut max_err: f64 = 0.0;
        for k in 0..300 {
            let t0 = k as f64 * h;
            z = rk4_channel(w0, z, &xs, 0.0, t0, h, 400);
            assert!(eso.update(&state(xs(t0 + h), 0.0), &Vec3::zeros(), h));
            max_err = max_err.max((eso.delta_hat()[0] - z[1]).abs());
        }
        // FOH interpolation error is h²/8·|x''| ≈ 1.1e-4; its effect on δ̂ stays within a few of that.
        assert!(max_err < 1e-3, "smooth: max δ̂ error {max_err}");
    }

    /// A naive forward-Euler ESO at the same w0·dt is much worse: the exact scheme is not just
    /// matching because the test is lax.
    #[test]
    fn exact_scheme_beats_euler() {
        let (w0, h) = (10.0, 0.01);
        let xs = |t: f64| (3.0 * t).sin();
        let mut eso = Eso::new(w0, 0.02).unwrap();
        eso.reset(&state(0.0, 0.0));
        let mut z = [0.0, 0.0];
        let mut ze = [0.0f64, 0.0];
        let (mut err, mut err_e): (f64, f64) = (0.0, 0.0);
        for k in 0..300 {
            let t0 = k as f64 * h;
            let ex = xs(t0) - ze[0];
            ze = [
                ze[0] + h * (ze[1] + 2.0 * w0 * ex),
                ze[1] + h * w0 * w0 * ex,
            ];
            z = rk4_channel(w0, z, &xs, 0.0, t0, h, 200);
            eso.update(&state(xs(t0 + h), 0.0), &Vec3::zeros(), h);
            err = err.max((eso.delta_hat()[0] - z[1]).abs());
            err_e = err_e.max((ze[1] - z[1]).abs());
        }
        assert!(err * 20.0 < err_e, "exact {err} vs euler {err_e}");
    }

    /// Double integrator `p' = v, v' = u + d(t)`, integrated finely; the ESO sees (p, v, u).
    fn run_plant(d: &dyn Fn(f64) -> f64, w0: f64, h: f64, t_end: f64) -> Vec<(f64, f64, f64)> {
        let mut eso = Eso::new(w0, h).unwrap();
        let (mut p, mut v) = (0.3, -0.2);
        eso.reset(&state(p, v));
        let mut out = Vec::new();
        let n = (t_end / h).round() as usize;
        let sub = 50;
        for k in 0..n {
            let t0 = k as f64 * h;
            let u = (0.7 * t0).cos(); // arbitrary known input
            for j in 0..sub {
                // midpoint sub-steps, fine enough
                let dt = h / sub as f64;
                let t = t0 + j as f64 * dt;
                let a = u + d(t + dt / 2.0);
                p += dt * (v + 0.5 * dt * a);
                v += dt * a;
            }
            eso.update(&state(p, v), &Vec3::new(u, 0.0, 0.0), h);
            out.push((t0 + h, eso.delta_hat()[3], d(t0 + h)));
        }
        out
    }

    #[test]
    fn converges_on_step_disturbance() {
        let w0 = 10.0;
        let out = run_plant(&|t| if t >= 0.5 { 2.0 } else { 0.0 }, w0, 0.001, 3.0);
        // error response to a step of size D: D (1 + w0 t) e^{−w0 t} → < 1e-3·D after ~1.0 s.
        for &(t, dh, d) in &out {
            if t > 1.6 {
                assert!((dh - d).abs() < 2e-3, "t={t}: δ̂={dh} δ={d}");
            }
        }
        let (_, dh_end, _) = *out.last().unwrap();
        assert!((dh_end - 2.0).abs() < 1e-6);
    }

    #[test]
    fn sinusoid_error_within_bandwidth_bound() {
        let (w0, omega, amp) = (10.0, 3.0, 1.5);
        let bound = amp * sinusoid_error_gain(w0, omega);
        let out = run_plant(&|t| amp * (omega * t).sin(), w0, 0.001, 8.0);
        let max_err = out
            .iter()
            .filter(|(t, _, _)| *t > 4.0)
            .map(|(_, dh, d)| (dh - d).abs())
            .fold(0.0, f64::max);
        // The steady-state error is a sinusoid of amplitude `bound`: ≤ bound, and reaches it.
        assert!(
            max_err <= bound * 1.01,
            "max error {max_err} > bound {bound}"
        );
        assert!(
            max_err >= bound * 0.97,
            "max error {max_err} ≪ bound {bound}: bound not tight"
        );
    }

    #[test]
    fn rejects_non_finite_and_bad_dt_without_touching_state() {
        let mut eso = Eso::new(10.0, 0.01).unwrap();
        eso.reset(&state(1.0, 2.0));
        eso.update(&state(1.01, 2.0), &Vec3::new(0.1, 0.0, 0.0), 0.005);
        let (x0, d0) = (eso.x_hat(), eso.delta_hat());
        let good = state(1.02, 2.0);
        for dt in [0.0, -0.001, f64::NAN, f64::INFINITY, 0.011] {
            assert!(!eso.update(&good, &Vec3::zeros(), dt));
        }
        for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
            assert!(!eso.update(&state(bad, 0.0), &Vec3::zeros(), 0.005));
            assert!(!eso.update(&good, &Vec3::new(0.0, bad, 0.0), 0.005));
        }
        assert_eq!((eso.x_hat(), eso.delta_hat()), (x0, d0));
    }
}
