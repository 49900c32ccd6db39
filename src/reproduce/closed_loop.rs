//! The paper's Section IV closed loop, in-process and without MAVLink: the control core
//! ([`crate::control::Controller`]) drives the paper's translational plant (42)–(43) from the
//! `adp-sim` library ([`adp_sim::plant::PointMass`], RK4, thrust held over a step).
//!
//! Attitude is ideal (the paper's assumption): the virtual acceleration u is applied exactly,
//! through the thrust force F = m (u + g e_z); no tilt or thrust limit is imposed, as in the
//! paper's simulation. Everything is in world ENU, z up.
//!
//! # Sampling the paper's continuous-time controller ([`Hold`])
//! The paper's controller is continuous; here it runs as the sampled control core, stepped
//! every `dt` at the samples `t_k = k·dt`, its output held over `[t_k, t_k + dt]`. Holding the
//! plain sample `u_k` (zero-order hold, [`Hold::Zoh`], what the bridge does) gives the plant a
//! step average of `u(t_k)` instead of `u(t_k + dt/2)`: the continuous loop delayed by half a
//! step, an `O(dt)` error. The observer's disturbance cancellation is where it shows: over a
//! step the residual `δ(t) − δ̂_k` averages `δ̃ + δ̇·dt/2`, and with `δ̃ ≈ 2δ̇/w0` the
//! steady-state error variance E moves by ≈ `w0·dt/2` (0.5 % at 1 ms for w0 = 10, measured
//! 0.4–0.65 % between 1 ms and 0.25 ms). The reproduction therefore holds, by default, the
//! half-step prediction `ū_k = u_k + ½(u_k − u_{k−1}) = u(t_k + dt/2) + O(dt²)`
//! ([`Hold::Midpoint`], the midpoint rule applied to the control) and tells the controller's
//! observer that `ū_k` was applied ([`crate::control::Controller::record_applied`]). The
//! sampled loop is then a second-order approximation of the continuous one: every index agrees
//! within 0.1 % between 1 ms and 0.25 ms, and it converges to the same limit as the ZOH loop
//! (`tests/closed_loop.rs` checks both against a Richardson extrapolation of the ZOH runs).

use crate::control::{
    Controller, ControllerConfig, MeasuredState, Output, PaperTrajectory, Reference, Vec3, Vec6,
};
use adp_sim::disturbance::{Disturbance, DisturbanceModel};
use adp_sim::plant::{Params, PointMass};
use anyhow::{Context, Result};

/// The paper's initial position p(0) = [−5, 3, 2] m (ENU); v(0) = 0.
pub const P0: [f64; 3] = [-5.0, 3.0, 2.0];
/// The paper's steady-state window start T_i = 4 s for the index E.
pub const T_STEADY: f64 = 4.0;
/// The paper's altitude of the reference p_d,z, m.
pub const ALTITUDE: f64 = 9.0;

/// How the sampled controller's output is held over a step (see the module docs).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, clap::ValueEnum, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Hold {
    /// Hold `ū_k = u_k + ½(u_k − u_{k−1})`, the prediction of `u(t_k + dt/2)`: a second-order
    /// approximation of the paper's continuous-time loop (the reproduction's default).
    #[default]
    Midpoint,
    /// Hold the sample `u_k` (what a flight controller does; `O(dt)` from the continuous loop).
    Zoh,
}

impl std::fmt::Display for Hold {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Hold::Midpoint => "midpoint",
            Hold::Zoh => "zoh",
        })
    }
}

impl Hold {
    /// The value held over the step, given this step's sample and the previous one.
    #[inline]
    pub fn held(self, now: &Vec3, previous: Option<&Vec3>) -> Vec3 {
        match (self, previous) {
            (Hold::Midpoint, Some(p)) => now + 0.5 * (now - p),
            _ => *now,
        }
    }
}

/// Everything that defines one closed-loop run.
#[derive(Clone, Debug)]
pub struct RunSpec {
    /// Key in the JSON output, e.g. `iva_adp1`.
    pub key: &'static str,
    /// Human label, e.g. `ADP1`.
    pub label: &'static str,
    /// Controller configuration.
    pub controller: ControllerConfig,
    /// Disturbance force model d(t).
    pub disturbance: Disturbance,
    /// Horizon T, s.
    pub horizon: f64,
    /// Integration and control step, s.
    pub dt: f64,
    /// How the controller's output is held over a step.
    pub hold: Hold,
    /// Start the IRL critic from this snapshot (a second episode; `None` for a cold start).
    pub critic_in: Option<crate::control::IrlSnapshot>,
}

/// Integrated performance indices of one run (Section IV's definitions, with the run's
/// `critic.q`, `critic.r`: Q = R = I for the paper's runs).
#[derive(Clone, Debug, Default, serde::Serialize)]
pub struct Metrics {
    /// Horizon T, s.
    pub horizon_s: f64,
    /// Step, s.
    pub dt_s: f64,
    /// E_k = ∫_{T_i}^{T} (e_k − ē_k)² dt per position axis, ē_k the mean over [T_i, T], m²·s.
    #[serde(rename = "E")]
    pub e_index: [f64; 3],
    /// U_k = ∫_0^T u_k² dt per axis, u the total virtual acceleration (net of gravity).
    #[serde(rename = "U")]
    pub u_index: [f64; 3],
    /// J_e = ∫_0^T eᵀQe + u_eᵀRu_e dt (the critic's value (15) along the run).
    #[serde(rename = "J_e")]
    pub j_e: f64,
    /// J_u = ∫_0^T eᵀQe + uᵀRu dt (the paper's value (46) along the run).
    #[serde(rename = "J_u")]
    pub j_u: f64,
    /// Weight settling time: the last time ‖Ŵ(t) − Ŵ(T)‖ exceeds 5 % of max_t ‖Ŵ(t)‖ (0 for
    /// a controller without weights; NaN if the weights never settle).
    pub w_settle_s: f64,
    /// max_t ‖u_e(t)‖_∞, m/s².
    pub max_abs_ue: f64,
    /// σ = λ_min(N) at T (the critic's PE monitor; NaN without a critic).
    pub sigma_final: f64,
    /// max_t λ_min(N) over the run (sampled every 10 ms).
    pub sigma_max: f64,
    /// Position-error settling time: the first time after which ‖e_p‖ < 0.05 m for the rest
    /// of the run (NaN if never).
    pub pos_settle_s: f64,
    /// Transient time: the first time ‖e_p‖ ≤ 10 % of ‖e_p(0)‖ (NaN if never).
    pub t10_s: f64,
    /// RMS of ‖e_p‖ over [T_i, T], m.
    pub rms_pos_error_steady: f64,
    /// max ‖e_p‖ over [10 s, T], m (NaN if T ≤ 10 s).
    pub max_pos_error_after_10s: f64,
    /// The hold used (`midpoint` or `zoh` in the JSON).
    pub hold: Hold,
    /// Number of steps whose status was not Ok.
    pub held_steps: u64,
    /// Number of steps in which the weight bound clamped Ŵ.
    pub weight_clamped_steps: u64,
    /// Initial error e(0) = X(0) − X_d(0).
    pub e0: [f64; 6],
    /// The IRL critic's result (`critic.law = "irl"` runs only; absent from the others' JSON).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub irl: Option<IrlMetrics>,
}

/// What the IRL critic learnt, against the Riccati optimum of the run's true closed-loop error
/// dynamics (`lqr::closed_loop_model_riccati_qr` for the run's reading, gains, Q and R).
#[derive(Clone, Debug, Default, serde::Serialize)]
pub struct IrlMetrics {
    /// Learned P per axis at T, `[p11, p12, p22]` (0 on an axis that never updated).
    pub p_learned: [[f64; 3]; 3],
    /// The Riccati P* per axis, `[p11, p12, p22]`.
    pub p_riccati: [[f64; 3]; 3],
    /// `‖P − P*‖_F / ‖P*‖_F` per axis.
    pub p_rel_err: [f64; 3],
    /// The gains flying at T per axis, `u_e = −[k1, k2]·[e_p, e_v]` (+ probe while it runs).
    pub gains: [[f64; 2]; 3],
    /// When each axis converged (learning stopped, policy held), s; NaN (null) if it did not.
    pub axis_converged_s: [f64; 3],
    /// `λ_min(N)` per axis at its last accepted update (0 if none).
    pub sigma_accepted: [f64; 3],
    /// `λ_min(N)/(tr N/3)` per axis at its last accepted update.
    pub sigma_rel_accepted: [f64; 3],
    /// The relative Bellman residual per axis at T, and when the axis converged.
    pub bellman_residual: [f64; 3],
    /// See `bellman_residual`.
    pub bellman_residual_at_convergence: [f64; 3],
    /// When the residual guard put an axis back on u_e = 0 (NaN/null: never).
    pub axis_fallback_s: [f64; 3],
    /// Counters and times of the learner.
    pub stats: crate::control::IrlStats,
    /// What it learnt, as the next episode loads it.
    pub snapshot: crate::control::IrlSnapshot,
}

impl IrlMetrics {
    /// From the learner at the end of the run `spec`.
    fn of(c: &crate::control::IrlCritic, spec: &RunSpec) -> Self {
        let k = &spec.controller;
        let want = crate::control::lqr::closed_loop_model_riccati_qr(
            k.reading,
            &k.kp,
            &k.kv,
            &k.critic.q,
            &k.critic.r,
        );
        let got = c.p();
        let flat = |p: &nalgebra::Matrix2<f64>| [p[(0, 0)], p[(0, 1)], p[(1, 1)]];
        let acc = c.sigma_accepted();
        IrlMetrics {
            p_learned: std::array::from_fn(|a| flat(&got[a])),
            p_riccati: std::array::from_fn(|a| flat(&want[a])),
            p_rel_err: std::array::from_fn(|a| (got[a] - want[a]).norm() / want[a].norm()),
            gains: c.gains(),
            axis_converged_s: c.axis_converged_s(),
            sigma_accepted: acc.map(|x| x.0),
            sigma_rel_accepted: acc.map(|x| x.1),
            bellman_residual: c.bellman_residual().map(|x| x.0),
            bellman_residual_at_convergence: c.bellman_residual().map(|x| x.1),
            axis_fallback_s: c.axis_fallback_s(),
            stats: *c.stats(),
            snapshot: c.snapshot(),
        }
    }
}

/// Time series of one run, sampled every `sample_every` steps (for CSVs and figures).
#[derive(Clone, Debug, Default)]
pub struct Trace {
    /// Time, s.
    pub t: Vec<f64>,
    /// Position, ENU, m.
    pub p: Vec<Vec3>,
    /// Reference position, ENU, m.
    pub p_d: Vec<Vec3>,
    /// Error e = X − X_d.
    pub e: Vec<Vec6>,
    /// Total virtual acceleration u.
    pub u: Vec<Vec3>,
    /// Disturbance-rejection part u_d.
    pub u_d: Vec<Vec3>,
    /// Learned part u_e.
    pub u_e: Vec<Vec3>,
    /// ESO estimate of the velocity-row lumped disturbance δ̂_v, m/s².
    pub delta_hat_v: Vec<Vec3>,
    /// True velocity-row lumped disturbance δ_v = (−Π v + d)/m, m/s².
    pub delta_v: Vec<Vec3>,
    /// ∫_0^t eᵀQe + uᵀRu (the value function of Figures 9 and 12).
    pub j_u: Vec<f64>,
    /// ∫_0^t eᵀQe + u_eᵀRu_e.
    pub j_e: Vec<f64>,
    /// Critic weights Ŵ.
    pub w: Vec<Vec<f64>>,
    /// Actor weights (ADP2 only).
    pub w_actor: Vec<Vec<f64>>,
    /// σ = λ_min(N) (critic only).
    pub sigma: Vec<f64>,
}

/// The result of one run.
#[derive(Clone, Debug)]
pub struct RunResult {
    /// What was run.
    pub spec: RunSpec,
    /// Integrated indices.
    pub metrics: Metrics,
    /// Sampled series.
    pub trace: Trace,
}

/// Runs the closed loop of `spec`, recording a trace sample every `trace_period` seconds.
pub fn simulate(spec: &RunSpec, trace_period: f64) -> Result<RunResult> {
    let mut run = ClosedLoop::new(spec, trace_period)?;
    for k in 0..run.schedule.steps {
        run.step(k);
    }
    Ok(run.finish())
}

/// The step counts of a run: its length, how often it is sampled, where its windows start.
struct Schedule {
    /// Control steps over the horizon.
    steps: usize,
    /// Steps between two trace samples.
    sample_every: usize,
    /// Steps between two samples of σ and the weights (10 ms).
    sigma_every: usize,
    /// First step of the steady-state window [T_i, T].
    steady_from: usize,
    /// First step of [10 s, T].
    after10_from: usize,
}

impl Schedule {
    /// The schedule of `spec` with a trace sample every `trace_period` seconds.
    fn new(spec: &RunSpec, trace_period: f64) -> Self {
        let dt = spec.dt;
        Schedule {
            steps: (spec.horizon / dt).round() as usize,
            sample_every: ((trace_period / dt).round() as usize).max(1),
            sigma_every: ((0.01 / dt).round() as usize).max(1),
            steady_from: (T_STEADY / dt).round() as usize,
            after10_from: (10.0 / dt).round() as usize,
        }
    }
}

/// The running sums and extrema behind the indices known only at the end of a run.
///
/// Quadrature: u is held over each step, so ∫u² is the exact sum ū_k²·dt; the error e(t) is
/// continuous, so its integrals use the trapezoid rule on the samples t_k = k·dt,
/// k = 0..=steps (e(T) is taken from the plant after the last step). For E: weighted Σ e and
/// Σ e² over the steady window (the variance form of ∫(e − ē)²).
struct Accumulators {
    /// ∫ e_p dt over the steady window, per axis.
    sum_e: Vec3,
    /// ∫ e_p² dt over the steady window, per axis.
    sum_e2: Vec3,
    /// The steady window's total weight, T − T_i.
    w_steady: f64,
    /// ∫ ‖e_p‖² dt over the steady window.
    sum_ep2_steady: f64,
    /// max ‖e_p‖ over [10 s, T].
    max_after10: f64,
    /// The end of the last step at which ‖e_p‖ ≥ 0.05 m.
    last_unsettled_t: f64,
    /// The first time ‖e_p‖ ≤ 10 % of ‖e_p(0)‖.
    t10: f64,
    /// ‖e_p(0)‖.
    ep0_norm: f64,
    /// The critic weights every 10 ms, for the settling time.
    w_hist: Vec<(f64, Vec<f64>)>,
    /// max_t σ over the 10 ms samples.
    sigma_max: f64,
}

impl Accumulators {
    /// Nothing accumulated yet (the extrema and first times NaN: not seen).
    fn new() -> Self {
        Accumulators {
            sum_e: Vec3::zeros(),
            sum_e2: Vec3::zeros(),
            w_steady: 0.0,
            sum_ep2_steady: 0.0,
            max_after10: f64::NAN,
            last_unsettled_t: 0.0,
            t10: f64::NAN,
            ep0_norm: f64::NAN,
            w_hist: Vec::new(),
            sigma_max: f64::NAN,
        }
    }

    /// Add the position error `ep` of step `k` (at time `t`) to the windows it falls in and to
    /// the settling and transient times.
    fn add_error(&mut self, k: usize, t: f64, dt: f64, ep: Vec3, s: &Schedule) {
        if k >= s.steady_from {
            let w = if k == s.steady_from { 0.5 * dt } else { dt };
            self.add_steady(w, ep);
        }
        if k >= s.after10_from {
            self.max_after10 = self.max_after10.max(ep.norm());
        }
        if k == 0 {
            self.ep0_norm = ep.norm();
        }
        if self.t10.is_nan() && ep.norm() <= 0.1 * self.ep0_norm {
            self.t10 = t;
        }
        if ep.norm() >= 0.05 {
            self.last_unsettled_t = t + dt;
        }
    }

    /// Add `ep` with the trapezoid weight `w` to the steady window's sums.
    fn add_steady(&mut self, w: f64, ep: Vec3) {
        self.sum_e += w * ep;
        self.sum_e2 += w * ep.component_mul(&ep);
        self.sum_ep2_steady += w * ep.norm_squared();
        self.w_steady += w;
    }

    /// Record the critic's σ and weights at time `t` (every 10 ms).
    fn add_critic(&mut self, t: f64, sigma: f64, weights: &[f64]) {
        self.sigma_max = if self.sigma_max.is_nan() {
            sigma
        } else {
            self.sigma_max.max(sigma)
        };
        self.w_hist.push((t, weights.to_vec()));
    }

    /// Write the indices these sums give into `m` (E, the steady RMS, the times, σ's max).
    fn write_into(&self, m: &mut Metrics, horizon: f64) {
        if self.w_steady > 0.0 {
            for a in 0..3 {
                // ∫(e − ē)² dt = ∫e² − (∫e)²/(T − T_i).
                m.e_index[a] =
                    (self.sum_e2[a] - self.sum_e[a] * self.sum_e[a] / self.w_steady).max(0.0);
            }
            m.rms_pos_error_steady = (self.sum_ep2_steady / self.w_steady).sqrt();
        }
        m.max_pos_error_after_10s = self.max_after10;
        m.t10_s = self.t10;
        m.pos_settle_s = if self.last_unsettled_t >= horizon {
            f64::NAN
        } else {
            self.last_unsettled_t
        };
        m.sigma_max = self.sigma_max;
        m.w_settle_s = weight_settling_time(&self.w_hist);
    }
}

/// One run in progress: the plant, the controller, and what is recorded of them.
struct ClosedLoop<'a> {
    spec: &'a RunSpec,
    params: Params,
    dist: DisturbanceModel,
    reference: PaperTrajectory,
    ctrl: Controller,
    plant: PointMass,
    schedule: Schedule,
    metrics: Metrics,
    acc: Accumulators,
    trace: Trace,
    /// Whether the controller has a critic (σ and weights to record).
    has_critic: bool,
    /// The previous step's samples (u_d, u_e), for the midpoint hold.
    previous: Option<(Vec3, Vec3)>,
}

impl<'a> ClosedLoop<'a> {
    /// The run of `spec` at t = 0: the plant at rest at [`P0`], the controller reset on it.
    fn new(spec: &'a RunSpec, trace_period: f64) -> Result<Self> {
        let mut ctrl = Controller::new(&spec.controller)
            .with_context(|| format!("controller configuration of {}", spec.key))?;
        let plant = PointMass::at_rest(Vec3::from(P0));
        ctrl.reset(&MeasuredState {
            p: plant.p,
            v: plant.v,
        });
        if let Some(s) = &spec.critic_in {
            ctrl.load_critic(s)
                .with_context(|| format!("the critic snapshot of {}", spec.key))?;
        }
        let has_critic = !ctrl.weights().is_empty();
        Ok(ClosedLoop {
            spec,
            params: Params::default(),
            dist: spec.disturbance.model(),
            reference: PaperTrajectory { altitude: ALTITUDE },
            ctrl,
            plant,
            schedule: Schedule::new(spec, trace_period),
            metrics: Metrics {
                horizon_s: spec.horizon,
                dt_s: spec.dt,
                hold: spec.hold,
                ..Metrics::default()
            },
            acc: Accumulators::new(),
            trace: Trace::default(),
            has_critic,
            previous: None,
        })
    }

    /// Control step `k`: the controller's output, held; the indices and samples recorded; the
    /// plant advanced over the step.
    fn step(&mut self, k: usize) {
        let dt = self.spec.dt;
        let t = k as f64 * dt;
        let r = self.reference.sample(t);
        let x = MeasuredState {
            p: self.plant.p,
            v: self.plant.v,
        };
        let mut out = self.ctrl.step(&x, &r, dt);
        if !out.status.is_ok() {
            self.metrics.held_steps += 1;
        }
        self.hold(&mut out);
        self.integrate(k, t, &out);
        if self.has_critic && k.is_multiple_of(self.schedule.sigma_every) {
            self.acc
                .add_critic(t, self.ctrl.sigma(), self.ctrl.weights());
        }
        if k.is_multiple_of(self.schedule.sample_every) {
            self.sample(t, r.p, &out);
        }
        let f = self.params.thrust_force_for(&out.u);
        self.plant.step_rk4(&self.params, &self.dist, &f, t, dt);
    }

    /// Replace the output's parts by what the hold applies over the step (nothing for ZOH).
    fn hold(&mut self, out: &mut Output) {
        if self.spec.hold == Hold::Zoh {
            return;
        }
        // Hold the prediction of both parts (u = u_d + u_e is linear in them), and tell the
        // observer what the plant gets.
        let hold = self.spec.hold;
        let samples = (out.u_d, out.u_e);
        out.u_d = hold.held(&samples.0, self.previous.as_ref().map(|p| &p.0));
        out.u_e = hold.held(&samples.1, self.previous.as_ref().map(|p| &p.1));
        out.u = out.u_d + out.u_e;
        self.previous = Some(samples);
        self.ctrl.record_applied(&out.u);
    }

    /// Add step `k`'s contribution to the indices (see [`Accumulators`] for the quadrature).
    fn integrate(&mut self, k: usize, t: f64, out: &Output) {
        let dt = self.spec.dt;
        let m = &mut self.metrics;
        if out.weight_clamped {
            m.weight_clamped_steps += 1;
        }
        if k == 0 {
            m.e0 = out.e.into();
        }
        let ep = Vec3::new(out.e[0], out.e[1], out.e[2]);
        let c = &self.spec.controller.critic;
        let ee = weighted(&out.e, &c.q);
        let w_e = if k == 0 { 0.5 * dt } else { dt };
        m.j_e += ee * w_e + weighted(&out.u_e, &c.r) * dt;
        m.j_u += ee * w_e + weighted(&out.u, &c.r) * dt;
        for a in 0..3 {
            m.u_index[a] += out.u[a] * out.u[a] * dt;
        }
        m.max_abs_ue = m.max_abs_ue.max(out.u_e.amax());
        self.acc.add_error(k, t, dt, ep, &self.schedule);
    }

    /// Append a trace sample at time `t` (reference position `p_d`, this step's output).
    fn sample(&mut self, t: f64, p_d: Vec3, out: &Output) {
        let d = self.dist.force(t);
        let trace = &mut self.trace;
        trace.t.push(t);
        trace.p.push(self.plant.p);
        trace.p_d.push(p_d);
        trace.e.push(out.e);
        trace.u.push(out.u);
        trace.u_d.push(out.u_d);
        trace.u_e.push(out.u_e);
        trace.delta_hat_v.push(Vec3::new(
            out.delta_hat[3],
            out.delta_hat[4],
            out.delta_hat[5],
        ));
        trace
            .delta_v
            .push(self.params.lumped_disturbance(&self.plant.v, &d));
        trace.j_u.push(self.metrics.j_u);
        trace.j_e.push(self.metrics.j_e);
        trace.w.push(self.ctrl.weights().to_vec());
        trace.w_actor.push(
            self.ctrl
                .actor_weights()
                .map(<[f64]>::to_vec)
                .unwrap_or_default(),
        );
        trace.sigma.push(if self.has_critic {
            self.ctrl.sigma()
        } else {
            f64::NAN
        });
    }

    /// The run's result: the trapezoid's last half-weight at t = T (e(T) from the plant after
    /// the last step), then the indices known only at the end.
    fn finish(mut self) -> RunResult {
        let dt = self.spec.dt;
        let steps = self.schedule.steps;
        let r_end = self.reference.sample(steps as f64 * dt);
        let (ep_end, ev_end) = (self.plant.p - r_end.p, self.plant.v - r_end.v);
        let c = &self.spec.controller.critic;
        let ee_end = weighted(&ep_end, &c.q.fixed_rows::<3>(0).into_owned())
            + weighted(&ev_end, &c.q.fixed_rows::<3>(3).into_owned());
        let m = &mut self.metrics;
        m.j_e += 0.5 * dt * ee_end;
        m.j_u += 0.5 * dt * ee_end;
        if steps > self.schedule.steady_from {
            self.acc.add_steady(0.5 * dt, ep_end);
        }
        self.acc.write_into(m, self.spec.horizon);
        m.sigma_final = if self.has_critic {
            self.ctrl.sigma()
        } else {
            f64::NAN
        };
        m.irl = self.ctrl.irl().map(|c| IrlMetrics::of(c, self.spec));
        RunResult {
            spec: self.spec.clone(),
            metrics: self.metrics,
            trace: self.trace,
        }
    }
}

/// `xᵀ diag(w) x`. With unit weights it is exactly `x.norm_squared()` (the same products,
/// summed in the same order), so the paper's Q = R = I runs are unchanged to the last bit.
fn weighted<const N: usize>(x: &nalgebra::SVector<f64, N>, w: &nalgebra::SVector<f64, N>) -> f64 {
    let mut s = 0.0;
    for i in 0..N {
        s += w[i] * x[i] * x[i];
    }
    s
}

/// The last time ‖Ŵ(t) − Ŵ(T)‖ exceeds 5 % of max_t ‖Ŵ(t)‖; 0 with no or all-zero weights.
fn weight_settling_time(hist: &[(f64, Vec<f64>)]) -> f64 {
    let Some((_, last)) = hist.last() else {
        return 0.0;
    };
    let norm = |w: &[f64]| w.iter().map(|x| x * x).sum::<f64>().sqrt();
    let max_norm = hist.iter().map(|(_, w)| norm(w)).fold(0.0, f64::max);
    if max_norm == 0.0 {
        return 0.0;
    }
    let tol = 0.05 * max_norm;
    let mut settle = 0.0;
    for (t, w) in hist {
        let d = w
            .iter()
            .zip(last)
            .map(|(a, b)| (a - b) * (a - b))
            .sum::<f64>()
            .sqrt();
        if d > tol {
            settle = *t;
        }
    }
    settle
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn settling_time_is_the_last_excursion_beyond_five_percent() {
        let hist: Vec<(f64, Vec<f64>)> = (0..100)
            .map(|i| {
                let t = i as f64 * 0.1;
                (t, vec![if t < 3.0 { t } else { 3.0 }, 0.0])
            })
            .collect();
        // ‖Ŵ(t) − Ŵ(T)‖ = 3 − t for t < 3; 5 % of the max norm (3) is 0.15 → last t with
        // 3 − t > 0.15 is t = 2.8.
        let s = weight_settling_time(&hist);
        assert!((s - 2.8).abs() < 1e-9, "{s}");
        assert_eq!(weight_settling_time(&[]), 0.0);
    }
}
