//! Off-policy integral reinforcement learning (IRL, Vrabie–Lewis; off-policy form of Jiang &
//! Jiang 2012, Kleinman's policy iteration) on the quadratic value of each axis' error: a
//! critic-only law beside the paper's (24)–(31) (`critic.law = "irl"`), issue 19.
//!
//! Per axis `k`, `z = [e_p, e_v]` (m, m/s) and the applied correction `u_e` (m/s²) enter the
//! velocity error (`g = [0; 1]`, the paper's (43)): `ż = A z + B u_e + …`, **A unknown** (no
//! model of the closed loop is used: the inner loop's lag or a different reading of (13) just
//! change A). The value is `V = zᵀPz = wᵀφ(z)`, `φ = [e_p², e_p e_v, e_v²]`,
//! `P = [[w1, w2/2], [w2/2, w3]]` (the layout of [`super::QuadraticPerAxis`]); the policy (25)
//! with `g = [0; 1]` is `u_π = −K z`, `K = r⁻¹[p12, p22]`.
//!
//! # The identity learnt from
//! Over each measured interval `[t, t + T]` (T = `interval_s`), for any gain `K_j` and the
//! value `P_j` of `u = −K_j z` (the Lyapunov solution `A_jᵀP_j + P_jA_j = −(Q_k + K_jᵀr K_j)`,
//! `A_j = A − BK_j`), along the measured `z` and whatever correction `u_e` was applied:
//! `Δ(zᵀP_jz) − 2∫zᵀP_jB(u_e + K_j z) = −∫zᵀ(Q_k + K_jᵀrK_j)z`, i.e. `θᵀw_j = −ρ` with
//! ```text
//! θ = Δφ − [0, M_p + k1 Z_pp + k2 Z_pv, 2(M_v + k1 Z_pv + k2 Z_vv)]
//! ρ = q_p Z_pp + q_v Z_vv + r (k1² Z_pp + 2 k1 k2 Z_pv + k2² Z_vv)
//! ```
//! (`Z = ∫zzᵀ`, `M = ∫z u_e`, trapezoid at control rate). It is exact for any A and any
//! behaviour policy (off-policy): that is the paper's (27) `ψ = −ΦᵀW` integrated over an
//! interval, with `Φ → θ`, `ψ → ρ`. `θ, ρ` are linear in the 8 measured numbers
//! `s = [Δφ (3), Z_pp, Z_pv, Z_vv, M_p, M_v]` of an interval, so one filtered Gram matrix
//! `G = Σ e^{−c·age} s sᵀ` (8×8 per axis; the paper's filters (29) sampled per interval) gives
//! `N(K) = Σ θθᵀ` and `S(K) = Σ θρ` for **every** K without a data ring: `w_j = −N⁻¹S` (the
//! fixed point `NŴ + S = 0` of (30)–(31), solved directly), then `K_{j+1} = r⁻¹[p12, p22]`,
//! iterated from the gain flying (Kleinman) until P moves by ≤ 1e-4 relative.
//!
//! # What is not modelled, and the guards
//! - The observer's residual δ̃ (and any other unmeasured input in the B channel) is missing
//!   from the identity: it biases P by ~ `2∫zᵀPBδ̃ / ∫ρ`, small where the error is large against
//!   δ̃. G is not normalised, so large-error intervals (the transient, the probe) dominate.
//! - **PE**: `σ = λ_min(N)` per axis, reported; an update needs `σ/(tr N/3) ≥ sigma_min` and
//!   `min_intervals` intervals. A **probe** `ν(t) = a√(2/3) Σᵢ sin(ωᵢt + φ_{k,i})` (three tones:
//!   Δφ kills constants, one tone gives rank 2 < 3) is added while learning, ramped in and out.
//! - **P > 0**: a Kleinman iterate that is not positive definite refuses the update (counted;
//!   the flying policy is kept). **u_e bounded** by `ue_max` per axis (clips counted).
//! - **Convergence**: `converge_updates` consecutive updates with ‖ΔP‖_F ≤ `converge_tol`‖P‖_F
//!   on an axis → learning stops there, the policy is held, its probe ramps out.
//! - **Monitors** (time constant `monitor_s`, counted in [`IrlStats`]): the relative Bellman
//!   residual `ρ_B = √(Σε²/Σρ²)`, `ε = θᵀw + ρ` of the policy flying, is scored on every
//!   interval. On a converged axis, `ρ_B > max(fallback_ratio·ρ*, residual_floor)` **falls
//!   back to u_e = 0** there (the value no longer explains the data: the loop changed); ρ* is
//!   `ρ_B` when the axis converged. It is judged only on data comparable to the reference's:
//!   while the monitor's window is at least as excited as the window ρ* was measured on,
//!   `X ≥ X*`, `X = Σρ/monitor_s` the cost the window holds per second of a full window (with
//!   the residual's weights: an empty window holds nothing, a quiet one little, and one not
//!   yet full less than it will). `ρ_B` depends on the data as well as on the loop:
//!   the unmeasured input weighs more against a small error than against a large one, so the
//!   same policy on the same loop reads a larger residual once the probe is off (on the demo,
//!   the monitor logged per interval: ρ* 0.28–0.36 under the probe; a second flight from the
//!   snapshot, no probe, `ρ_B` 0.75–1.35 on windows holding 13–79 % of X*; a guard that judged
//!   those windows fell back on a loop that had not changed). A loop whose
//!   error the policy holds less well than while learning is judged, against the reference it
//!   converged with. (A sliding-window-J guard while learning is not built: a running average
//!   of the cost rate is dominated by the transients and the probe's ramp, so it cannot judge
//!   a policy change; see docs/controller.md.)
//! - **Snapshots** ([`IrlSnapshot`]) carry ρ* and X* per converged axis: a loaded axis is
//!   judged by the same rule, with the reference it converged with; its monitor starts
//!   empty, so the first intervals of a flight (the error near 0, the observer settling) are
//!   not judged on their own. An axis that fell back is saved as nothing learnt.
//!
//! Sans-IO: plain structs stepped with `dt`; no heap in the step (8×8 static matrices).

use super::{ControlError, Vec3, Vec6, positive};
use nalgebra::{Matrix2, Matrix3, SMatrix, SVector, Vector3};
use serde::{Deserialize, Serialize};

/// The probing signal (see the module docs).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ProbeConfig {
    /// RMS amplitude per axis, m/s² (0: no probe).
    pub amp: f64,
    /// The three tones, rad/s (distinct, > 0).
    pub rad_s: [f64; 3],
    /// Seed of the tones' phases (deterministic; different per axis).
    pub seed: u64,
    /// Ramp in from the first step and out after convergence over this long, s.
    pub ramp_s: f64,
    /// Longest the probe runs, s (then it ramps out even if not converged).
    pub max_s: f64,
}

impl Default for ProbeConfig {
    fn default() -> Self {
        Self {
            amp: 0.2,
            rad_s: [1.4, 2.1, 3.0],
            seed: 1,
            ramp_s: 1.0,
            max_s: 20.0,
        }
    }
}

/// The IRL law's parameters (`[controller.critic.irl]`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct IrlConfig {
    /// Length T of each integral interval, s.
    pub interval_s: f64,
    /// Period of the policy updates, s (≥ `interval_s`).
    pub update_s: f64,
    /// Forgetting rate c of the Gram filter, 1/s (0: none).
    pub forget: f64,
    /// Bound on |u_e| per axis, m/s².
    pub ue_max: f64,
    /// Least relative PE `λ_min(N)/(tr N/3)` for an update, in (0, 1).
    pub sigma_min: f64,
    /// Least number of intervals before the first update (≥ 3, the unknowns per axis).
    pub min_intervals: u32,
    /// Relative ‖ΔP‖_F between updates counted as converged.
    pub converge_tol: f64,
    /// Consecutive converged updates after which learning stops (the policy is held).
    pub converge_updates: u32,
    /// Most Kleinman iterations per update.
    pub kleinman_max: u32,
    /// Time constant of the Bellman-residual monitor, s.
    pub monitor_s: f64,
    /// After an axis converged: fall back to u_e = 0 on it when its relative Bellman residual
    /// exceeds `max(fallback_ratio × its value at convergence, residual_floor)`, on a window
    /// holding at least the cost of the one it converged on (see the module docs).
    pub fallback_ratio: f64,
    /// See `fallback_ratio`.
    pub residual_floor: f64,
    /// The probing signal.
    pub probe: ProbeConfig,
}

impl Default for IrlConfig {
    fn default() -> Self {
        Self {
            interval_s: 0.05,
            update_s: 0.25,
            forget: 0.3,
            ue_max: 3.0,
            sigma_min: 1e-3,
            min_intervals: 6,
            converge_tol: 0.01,
            converge_updates: 3,
            kleinman_max: 8,
            monitor_s: 3.0,
            fallback_ratio: 3.0,
            residual_floor: 0.25,
            probe: ProbeConfig::default(),
        }
    }
}

fn check_range(
    name: &'static str,
    value: f64,
    ok: bool,
    reason: &'static str,
) -> Result<(), ControlError> {
    if ok && value.is_finite() {
        Ok(())
    } else {
        Err(ControlError::OutOfRange {
            name,
            value,
            reason,
        })
    }
}

impl IrlConfig {
    /// Checks every field; errors name it.
    pub fn validate(&self) -> Result<(), ControlError> {
        positive("critic.irl.interval_s", self.interval_s)?;
        let u = self.update_s;
        check_range(
            "critic.irl.update_s",
            u,
            u >= self.interval_s,
            "must be ≥ interval_s",
        )?;
        let c = self.forget;
        check_range("critic.irl.forget", c, c >= 0.0, "must be ≥ 0")?;
        positive("critic.irl.ue_max", self.ue_max)?;
        let s = self.sigma_min;
        check_range(
            "critic.irl.sigma_min",
            s,
            s > 0.0 && s < 1.0,
            "must be in (0, 1)",
        )?;
        let m = self.min_intervals as f64;
        check_range(
            "critic.irl.min_intervals",
            m,
            m >= 3.0,
            "at least the 3 unknowns per axis",
        )?;
        positive("critic.irl.converge_tol", self.converge_tol)?;
        let n = self.converge_updates as f64;
        check_range("critic.irl.converge_updates", n, n >= 1.0, "must be ≥ 1")?;
        let k = self.kleinman_max as f64;
        check_range("critic.irl.kleinman_max", k, k >= 1.0, "must be ≥ 1")?;
        positive("critic.irl.monitor_s", self.monitor_s)?;
        let f = self.fallback_ratio;
        check_range("critic.irl.fallback_ratio", f, f >= 1.0, "must be ≥ 1")?;
        positive("critic.irl.residual_floor", self.residual_floor)?;
        let p = &self.probe;
        let a = p.amp;
        check_range(
            "critic.irl.probe.amp",
            a,
            a >= 0.0 && a <= 0.5 * self.ue_max,
            "must be in [0, ue_max/2]",
        )?;
        let w = p.rad_s;
        let distinct = w[0] != w[1] && w[1] != w[2] && w[0] != w[2];
        for x in w {
            check_range(
                "critic.irl.probe.rad_s",
                x,
                x > 0.0 && distinct,
                "three distinct tones > 0 (PE needs three)",
            )?;
        }
        positive("critic.irl.probe.ramp_s", p.ramp_s)?;
        positive("critic.irl.probe.max_s", p.max_s)
    }
}

/// splitmix64: the probe's phases from its seed (deterministic, no dependency).
fn splitmix64(state: &mut u64) -> u64 {
    *state = state.wrapping_add(0x9E37_79B9_7F4A_7C15);
    let mut z = *state;
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// `x` if `keep` and `x` is finite, else 0 (a snapshot field: JSON has no NaN).
fn finite_if(keep: bool, x: f64) -> f64 {
    if keep && x.is_finite() { x } else { 0.0 }
}

/// The Gram matrix of one axis' interval statistics.
type Gram = SMatrix<f64, 8, 8>;

/// One axis of the learner.
#[derive(Clone, Debug)]
struct Axis {
    /// `q_p`, `q_v`, `r` of this axis.
    qp: f64,
    qv: f64,
    r: f64,
    /// z at the start of the current interval.
    z_start: [f64; 2],
    /// `Z_pp, Z_pv, Z_vv, M_p, M_v` of the current interval so far.
    acc: [f64; 5],
    /// Time in the current interval, s.
    span: f64,
    /// `G = Σ e^{−c·age} s sᵀ`.
    g: Gram,
    /// Intervals in G.
    intervals: u32,
    /// The policy flying, `u_π = −K z`.
    k: [f64; 2],
    /// The learned value `P` (the last accepted update; 0 before the first).
    p: Matrix2<f64>,
    /// `λ_min(N)` and `λ_min(N)/(tr N/3)` at the last update attempt.
    sigma: f64,
    sigma_rel: f64,
    /// Consecutive updates with ‖ΔP‖ ≤ tol.
    stable: u32,
    /// When this axis converged (learning stopped, policy held), s; NaN while learning.
    frozen_at: f64,
    /// `λ_min(N)`, relative σ at the last accepted update.
    sigma_accepted: f64,
    sigma_rel_accepted: f64,
    /// Bellman residual monitor: exponentially weighted `Σε²`, `Σρ²` of the closed intervals
    /// (`ε = θᵀw + ρ` for the policy flying), and `Σρ` (the cost the window holds).
    mon_e2: f64,
    mon_r2: f64,
    mon_r1: f64,
    /// The relative residual when the axis stopped learning, or the snapshot's for a loaded
    /// axis: the guard's reference (NaN before).
    rho_star: f64,
    /// The monitor window's excitation at that moment (see [`Axis::excitation`]; NaN
    /// before).
    x_star: f64,
    /// When the residual guard fell back to u_e = 0 on this axis (NaN: never).
    fallback_at: f64,
}

/// `N(K) = T G Tᵀ`, `S(K) = T G c` (see the module docs), for the gain `k`.
fn n_s(g: &Gram, k: [f64; 2], qp: f64, qv: f64, r: f64) -> (Matrix3<f64>, Vector3<f64>) {
    let (t, c) = t_c(k, qp, qv, r);
    let tg = t * g;
    (tg * t.transpose(), tg * c)
}

/// `θ = T s`, `ρ = cᵀs` for an interval's statistics `s` and the gain `k`.
fn t_c(k: [f64; 2], qp: f64, qv: f64, r: f64) -> (SMatrix<f64, 3, 8>, SVector<f64, 8>) {
    let (k1, k2) = (k[0], k[1]);
    #[rustfmt::skip]
    let t = SMatrix::<f64, 3, 8>::from_row_slice(&[
        1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0,
        0.0, 1.0, 0.0, -k1, -k2, 0.0, -1.0, 0.0,
        0.0, 0.0, 1.0, 0.0, -2.0 * k1, -2.0 * k2, 0.0, -2.0,
    ]);
    let c = SVector::<f64, 8>::from_column_slice(&[
        0.0,
        0.0,
        0.0,
        qp + r * k1 * k1,
        2.0 * r * k1 * k2,
        qv + r * k2 * k2,
        0.0,
        0.0,
    ]);
    (t, c)
}

fn p_of(w: &Vector3<f64>) -> Matrix2<f64> {
    Matrix2::new(w[0], 0.5 * w[1], 0.5 * w[1], w[2])
}

fn positive_definite(p: &Matrix2<f64>) -> bool {
    p[(0, 0)] > 0.0 && p.determinant() > 0.0 && p.iter().all(|x| x.is_finite())
}

/// What one update attempt of an axis gave.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Update {
    /// Not enough excitation (σ_rel < sigma_min) or data: nothing changed.
    NotPe,
    /// A Kleinman iterate was not positive definite: refused, nothing changed.
    NotPd,
    /// Accepted; `true` if P moved by ≤ tol.
    Accepted(bool),
}

impl Axis {
    fn new(qp: f64, qv: f64, r: f64) -> Self {
        Self {
            qp,
            qv,
            r,
            z_start: [0.0; 2],
            acc: [0.0; 5],
            span: 0.0,
            g: Gram::zeros(),
            intervals: 0,
            k: [0.0; 2],
            p: Matrix2::zeros(),
            sigma: 0.0,
            sigma_rel: 0.0,
            stable: 0,
            frozen_at: f64::NAN,
            sigma_accepted: 0.0,
            sigma_rel_accepted: 0.0,
            mon_e2: 0.0,
            mon_r2: 0.0,
            mon_r1: 0.0,
            rho_star: f64::NAN,
            x_star: f64::NAN,
            fallback_at: f64::NAN,
        }
    }

    /// Add the step `[z0, z1]` of length `dt` with `u` applied over it (trapezoid).
    fn accumulate(&mut self, z0: [f64; 2], z1: [f64; 2], u: f64, dt: f64) {
        let h = 0.5 * dt;
        let a = &mut self.acc;
        a[0] += h * (z0[0] * z0[0] + z1[0] * z1[0]);
        a[1] += h * (z0[0] * z0[1] + z1[0] * z1[1]);
        a[2] += h * (z0[1] * z0[1] + z1[1] * z1[1]);
        a[3] += h * u * (z0[0] + z1[0]);
        a[4] += h * u * (z0[1] + z1[1]);
        self.span += dt;
    }

    /// Close the interval at `z`: its statistics into G, a new interval from `z`.
    fn close(&mut self, z: [f64; 2], forget: f64, monitor_s: f64) {
        let phi = |z: [f64; 2]| [z[0] * z[0], z[0] * z[1], z[1] * z[1]];
        let (f1, f0) = (phi(z), phi(self.z_start));
        let a = self.acc;
        let s = SVector::<f64, 8>::from_column_slice(&[
            f1[0] - f0[0],
            f1[1] - f0[1],
            f1[2] - f0[2],
            a[0],
            a[1],
            a[2],
            a[3],
            a[4],
        ]);
        let decay = (-forget * self.span).exp();
        self.g = self.g * decay + s * s.transpose();
        self.intervals += 1;
        if self.p != Matrix2::zeros() {
            // The Bellman residual of the policy flying and its value (P, K = r⁻¹BᵀP).
            let (t, c) = t_c(self.k, self.qp, self.qv, self.r);
            let w = Vector3::new(self.p[(0, 0)], 2.0 * self.p[(0, 1)], self.p[(1, 1)]);
            let rho = c.dot(&s);
            let eps = (t * s).dot(&w) + rho;
            let m = (-self.span / monitor_s).exp();
            self.mon_e2 = m * self.mon_e2 + eps * eps;
            self.mon_r2 = m * self.mon_r2 + rho * rho;
            self.mon_r1 = m * self.mon_r1 + rho;
        }
        self.restart(z);
    }

    /// The relative Bellman residual `√(Σε²/Σρ²)` (0 before any).
    fn rho_b(&self) -> f64 {
        if self.mon_r2 > 0.0 {
            (self.mon_e2 / self.mon_r2).sqrt()
        } else {
            0.0
        }
    }

    /// The monitor window's excitation `X = Σρ/monitor_s`: the cost it holds per second of a
    /// full window (one not yet full holds less: 0 before any interval).
    fn excitation(&self, monitor_s: f64) -> f64 {
        self.mon_r1 / monitor_s
    }

    /// Whether the guard judges a held axis now (see the module docs): while its monitor's
    /// window is at least as excited as the one its reference was measured on (`>=`: never
    /// for a NaN reference).
    fn judged(&self, cfg: &IrlConfig) -> bool {
        self.excitation(cfg.monitor_s) >= self.x_star
    }

    /// The residual guard after a closed interval at time `t` (see [`IrlConfig`]): `true` if
    /// it fell back to u_e = 0 on this axis now.
    fn guard(&mut self, cfg: &IrlConfig, t: f64) -> bool {
        let held = !self.frozen_at.is_nan() && self.fallback_at.is_nan();
        if !held || !self.judged(cfg) {
            return false;
        }
        let limit = (cfg.fallback_ratio * self.rho_star).max(cfg.residual_floor);
        if self.rho_b() > limit {
            self.fallback_at = t;
            self.k = [0.0; 2];
            return true;
        }
        false
    }

    /// Start a new interval at `z` (nothing accumulated).
    fn restart(&mut self, z: [f64; 2]) {
        self.z_start = z;
        self.acc = [0.0; 5];
        self.span = 0.0;
    }

    /// One policy update: Kleinman iteration on G from the gain flying.
    fn update(&mut self, cfg: &IrlConfig) -> Update {
        let (n, _) = n_s(&self.g, self.k, self.qp, self.qv, self.r);
        let sigma = n.symmetric_eigenvalues().min();
        let tr = n.trace() / 3.0;
        self.sigma = sigma;
        self.sigma_rel = if tr > 0.0 { sigma / tr } else { 0.0 };
        let pe = self.sigma_rel >= cfg.sigma_min; // false for NaN too
        if self.intervals < cfg.min_intervals || !pe {
            return Update::NotPe;
        }
        let mut k = self.k;
        let mut p = Matrix2::zeros();
        for j in 0..cfg.kleinman_max {
            let (n, s) = n_s(&self.g, k, self.qp, self.qv, self.r);
            let Some(ch) = n.cholesky() else {
                return Update::NotPe;
            };
            let pn = p_of(&-ch.solve(&s));
            if !positive_definite(&pn) {
                return Update::NotPd;
            }
            k = [pn[(0, 1)] / self.r, pn[(1, 1)] / self.r];
            let done = j > 0 && (pn - p).norm() <= 1e-4 * pn.norm();
            p = pn;
            if done {
                break;
            }
        }
        let moved = (p - self.p).norm() / p.norm();
        let small = moved <= cfg.converge_tol;
        self.p = p;
        self.k = k;
        self.sigma_accepted = self.sigma;
        self.sigma_rel_accepted = self.sigma_rel;
        self.stable = if small { self.stable + 1 } else { 0 };
        Update::Accepted(small)
    }
}

/// Counters and times of the learner (for summaries and the reproduction).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct IrlStats {
    /// Accepted policy updates (all axes together).
    pub updates: u64,
    /// Update attempts refused because σ_rel < sigma_min or too few intervals.
    pub not_pe: u64,
    /// Updates refused because a Kleinman iterate was not positive definite.
    pub not_pd: u64,
    /// Steps in which some axis' u_e was clipped to `ue_max`.
    pub ue_clips: u64,
    /// Axes the Bellman-residual guard put back on u_e = 0 after they converged.
    pub fallbacks: u64,
    /// Time the last axis converged (learning stopped on all three, policy held), s since
    /// reset; NaN if some axis never did. Each axis stops on its own ([`IrlCritic::axis_converged_s`]).
    pub converged_s: f64,
    /// Time the probe was off (ramped out), s; NaN while it runs.
    pub probe_off_s: f64,
}

/// The `format` of an [`IrlSnapshot`] [`IrlCritic::snapshot`] writes.
pub const SNAPSHOT_FORMAT: &str = "adp-bridge-irl/2";

/// The first format (no guard reference): still read, see [`IrlSnapshot::upgrade`].
pub const SNAPSHOT_FORMAT_1: &str = "adp-bridge-irl/1";

/// What the IRL critic learnt, to start the next flight from it (serde; the daemon's
/// `--critic-out` / `--critic-in` write and read it as JSON — no I/O here).
///
/// Format `adp-bridge-irl/2` ([`SNAPSHOT_FORMAT`]) adds `residual` and `excitation` to `/1`:
/// without them a loaded axis had no reference for the residual guard, which then compared
/// it with `residual_floor` alone. A `/1` snapshot still loads, through [`Self::upgrade`]: its
/// converged axes learn on from their P (probe on) and earn their reference in flight,
/// instead of being held without one.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct IrlSnapshot {
    /// [`SNAPSHOT_FORMAT`] (or [`SNAPSHOT_FORMAT_1`]).
    pub format: String,
    /// The cost it was learnt for: `Q = diag(q)`, `R = diag(r)` (a load for another cost is
    /// refused: the value would be another problem's).
    pub q: [f64; 6],
    /// See `q`.
    pub r: [f64; 3],
    /// The learned P per axis, `[p11, p12, p22]` (zeros: nothing learnt on that axis, or the
    /// residual guard fell back to u_e = 0 there: the next flight starts it from K = 0).
    pub p: [[f64; 3]; 3],
    /// Whether each axis had converged and still flew its policy at the end (a loaded
    /// converged axis flies its policy at once, holds it and does not probe; the others go on
    /// learning from their P). An axis the residual guard put back on u_e = 0 is not.
    pub converged: [bool; 3],
    /// Per converged axis, the guard's reference: the relative Bellman residual `ρ_B` when
    /// it converged (0 on the others). `/2` only (`None` in a `/1` snapshot).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub residual: Option<[f64; 3]>,
    /// Per converged axis, the excitation of the monitor's window when `residual` was
    /// measured, `Σρ/monitor_s`: the cost it held per second of a full window (0 on the
    /// others). `/2` only.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub excitation: Option<[f64; 3]>,
}

impl IrlSnapshot {
    /// The snapshot in [`SNAPSHOT_FORMAT`]: itself if it is one (with a finite `residual` and
    /// `excitation` ≥ 0 on every converged axis); a [`SNAPSHOT_FORMAT_1`] one with its
    /// converged axes learning (`converged` false: no reference to hold them with, so they
    /// earn one in flight; their P is kept as the start); refused otherwise.
    pub fn upgrade(&self) -> Result<IrlSnapshot, ControlError> {
        let bad = |name, reason| Err(ControlError::Invalid { name, reason });
        let ok =
            |v: &[f64; 3]| (0..3).all(|k| !self.converged[k] || (v[k].is_finite() && v[k] >= 0.0));
        match (self.format.as_str(), &self.residual, &self.excitation) {
            (SNAPSHOT_FORMAT, Some(res), Some(exc)) => {
                if !ok(res) {
                    return bad(
                        "critic snapshot residual",
                        "not finite and ≥ 0 on a converged axis",
                    );
                }
                if !ok(exc) {
                    return bad(
                        "critic snapshot excitation",
                        "not finite and ≥ 0 on a converged axis",
                    );
                }
                Ok(self.clone())
            }
            (SNAPSHOT_FORMAT, None, _) => bad(
                "critic snapshot residual",
                "missing (adp-bridge-irl/2 holds the guard's reference of each converged axis)",
            ),
            (SNAPSHOT_FORMAT, _, None) => bad(
                "critic snapshot excitation",
                "missing (adp-bridge-irl/2 holds the guard's reference of each converged axis)",
            ),
            (SNAPSHOT_FORMAT_1, None, None) => Ok(IrlSnapshot {
                format: SNAPSHOT_FORMAT.into(),
                converged: [false; 3],
                residual: Some([0.0; 3]),
                excitation: Some([0.0; 3]),
                ..self.clone()
            }),
            (SNAPSHOT_FORMAT_1, _, _) => bad(
                "critic snapshot residual",
                "residual and excitation are not fields of adp-bridge-irl/1",
            ),
            _ => bad(
                "critic snapshot format",
                "neither adp-bridge-irl/2 nor adp-bridge-irl/1",
            ),
        }
    }
}

/// The IRL critic (see the module docs): three independent axes, one probe, one clock.
#[derive(Clone, Debug)]
pub struct IrlCritic {
    cfg: IrlConfig,
    axes: [Axis; 3],
    /// Tone phases per axis.
    phase: [[f64; 3]; 3],
    /// Time since reset, s (sum of the steps' dt).
    t: f64,
    /// Time since the last update attempt, s.
    since_update: f64,
    /// The previous sample's z per axis and the correction applied since (beyond u_d).
    prev: Option<([[f64; 2]; 3], Vec3)>,
    /// The learned weights in [`super::QuadraticPerAxis`]'s layout.
    w: SVector<f64, 9>,
    stats: IrlStats,
}

impl IrlCritic {
    /// A learner with `K = 0` (the DR law) on every axis. `q`, `r` are the cost's diagonals.
    pub fn new(cfg: &IrlConfig, q: &Vec6, r: &Vec3) -> Result<Self, ControlError> {
        cfg.validate()?;
        let mut seed = cfg.probe.seed;
        let phase = std::array::from_fn(|_| {
            std::array::from_fn(|_| {
                (splitmix64(&mut seed) >> 11) as f64 / (1u64 << 53) as f64 * std::f64::consts::TAU
            })
        });
        Ok(Self {
            cfg: cfg.clone(),
            axes: std::array::from_fn(|k| Axis::new(q[k], q[k + 3], r[k])),
            phase,
            t: 0.0,
            since_update: 0.0,
            prev: None,
            w: SVector::zeros(),
            stats: IrlStats {
                converged_s: f64::NAN,
                probe_off_s: f64::NAN,
                ..IrlStats::default()
            },
        })
    }

    /// Back to `K = 0`, no data, the clock at 0.
    pub fn reset(&mut self) {
        let (q, r) = self.cost();
        *self = Self::new(&self.cfg, &q, &r).expect("validated at construction");
    }

    /// What was learnt, for the next flight ([`IrlSnapshot`]). An axis the residual guard put
    /// back on u_e = 0 is saved as nothing learnt (P = 0, not converged): the guard found that
    /// its value no longer explains the loop, and Kleinman's iteration needs a stabilising start,
    /// which K = 0 (the DR law it fell back to) is and the rejected K is not known to be.
    pub fn snapshot(&self) -> IrlSnapshot {
        let (q, r) = self.cost();
        let flying = |a: &Axis| a.fallback_at.is_nan();
        let held = |a: &Axis| !a.frozen_at.is_nan() && flying(a);
        IrlSnapshot {
            format: SNAPSHOT_FORMAT.into(),
            q: q.into(),
            r: r.into(),
            p: self.axes.each_ref().map(|a| match flying(a) {
                true => [a.p[(0, 0)], a.p[(0, 1)], a.p[(1, 1)]],
                false => [0.0; 3],
            }),
            converged: self.axes.each_ref().map(held),
            residual: Some(self.axes.each_ref().map(|a| finite_if(held(a), a.rho_star))),
            excitation: Some(self.axes.each_ref().map(|a| finite_if(held(a), a.x_star))),
        }
    }

    /// Start from a snapshot (call after construction or [`Self::reset`]; a `/1` one through
    /// [`IrlSnapshot::upgrade`]): each axis flies `K = r⁻¹[p12, p22]` of its loaded P at once;
    /// converged axes hold it (no probe) under the residual guard with the snapshot's
    /// reference (the same limit as an axis that converged in flight; judged on windows
    /// comparable to the one it was measured on, see the module docs), the others learn on
    /// from it. Refused, nothing changed, if the format or the cost differ, a P is not finite
    /// and positive definite (zeros: nothing learnt there, K = 0), or a converged axis has no
    /// valid reference.
    pub fn load(&mut self, snap: &IrlSnapshot) -> Result<(), ControlError> {
        let bad = |name, reason| Err(ControlError::Invalid { name, reason });
        let snap = &snap.upgrade()?;
        let residual = snap.residual.unwrap_or_default();
        let excitation = snap.excitation.unwrap_or_default();
        let (q, r) = self.cost();
        // Equal up to a text format's last-digit round trip (serde_json may be 1 ulp off).
        let same = |a: &[f64], b: &[f64]| {
            a.iter()
                .zip(b)
                .all(|(x, y)| (x - y).abs() <= 1e-12 * y.abs())
        };
        if !same(&snap.q, q.as_slice()) {
            return bad("critic snapshot q", "learnt for another Q: refused");
        }
        if !same(&snap.r, r.as_slice()) {
            return bad("critic snapshot r", "learnt for another R: refused");
        }
        let ps: [Matrix2<f64>; 3] = snap.p.map(|[a, b, c]| Matrix2::new(a, b, b, c));
        if ps
            .iter()
            .any(|p| *p != Matrix2::zeros() && !positive_definite(p))
        {
            return bad("critic snapshot p", "not finite and positive definite");
        }
        let t = self.t;
        for (k, ax) in self.axes.iter_mut().enumerate() {
            ax.p = ps[k];
            ax.k = [ps[k][(0, 1)] / ax.r, ps[k][(1, 1)] / ax.r];
            let held = snap.converged[k] && ps[k] != Matrix2::zeros();
            ax.frozen_at = if held { t } else { f64::NAN };
            if held {
                (ax.rho_star, ax.x_star) = (residual[k], excitation[k]);
            }
        }
        self.w = super::QuadraticPerAxis::from_p(&self.p());
        if self.converged() {
            self.stats.converged_s = t;
        }
        Ok(())
    }

    /// The cost's diagonals `(q, r)` this learner was built for.
    fn cost(&self) -> (Vec6, Vec3) {
        let a = &self.axes;
        (
            Vec6::new(a[0].qp, a[1].qp, a[2].qp, a[0].qv, a[1].qv, a[2].qv),
            Vec3::new(a[0].r, a[1].r, a[2].r),
        )
    }

    /// The probe's envelope on axis `k` at time `t` (ramp in, out after that axis converged
    /// or after `max_s`; none on an axis loaded converged).
    fn envelope(&self, t: f64, k: usize) -> f64 {
        let p = &self.cfg.probe;
        let frozen = self.axes[k].frozen_at;
        if frozen <= 0.0 {
            return 0.0; // converged before the first step: loaded from a snapshot
        }
        let off_from = if frozen.is_nan() {
            p.max_s
        } else {
            frozen.min(p.max_s)
        };
        let up = (t / p.ramp_s).min(1.0);
        let down = (1.0 - (t - off_from) / p.ramp_s).clamp(0.0, 1.0);
        up.min(down)
    }

    /// The probe ν(t) on each axis, m/s².
    pub fn probe(&self, t: f64) -> Vec3 {
        let p = &self.cfg.probe;
        Vec3::from_fn(|k, _| {
            let env = self.envelope(t, k);
            if env == 0.0 || p.amp == 0.0 {
                return 0.0;
            }
            (0..3)
                .map(|i| (p.rad_s[i] * t + self.phase[k][i]).sin())
                .sum::<f64>()
                * (p.amp * (2.0f64 / 3.0).sqrt() * env)
        })
    }

    /// `u_e = sat(−K z + ν(t))` for the error `e` at the learner's current time, and whether
    /// some axis was clipped.
    fn output(&self, e: &Vec6, t: f64) -> (Vec3, bool) {
        let nu = self.probe(t);
        let mut clipped = false;
        let u = Vec3::from_fn(|k, _| {
            let a = &self.axes[k];
            let u = -(a.k[0] * e[k] + a.k[1] * e[k + 3]) + nu[k];
            let m = self.cfg.ue_max;
            clipped |= u.abs() > m;
            u.clamp(-m, m)
        });
        (u, clipped)
    }

    /// The correction for `e` without changing any state (`None` if non-finite).
    pub fn evaluate(&self, e: &Vec6, dt: f64) -> Option<Vec3> {
        let (u, _) = self.output(e, self.t + dt);
        super::all_finite3(&u).then_some(u)
    }

    /// Drop the interval in progress on every axis (the error jumped: an estimator reset, a
    /// held step, a gap): the next step starts new intervals, nothing else changes.
    pub fn break_interval(&mut self) {
        self.prev = None;
    }

    /// Tell the learner what was applied beyond the DR law over the step just ended (the
    /// controller passes `u_applied − u_d`: the correction as the vehicle got it).
    pub fn note_applied(&mut self, beyond: &Vec3) {
        if let Some((_, u)) = &mut self.prev
            && super::all_finite3(beyond)
        {
            *u = *beyond;
        }
    }

    /// One step: the last step's statistics (length `dt`, ending at `e`), an interval closed
    /// and a policy update when due, then `u_e` for this step. `e` must be finite and `dt > 0`
    /// (checked by the caller).
    pub fn commit(&mut self, e: &Vec6, dt: f64) -> (Vec3, bool) {
        self.t += dt;
        let z: [[f64; 2]; 3] = std::array::from_fn(|k| [e[k], e[k + 3]]);
        match self.prev {
            Some((z0, u)) => {
                for k in 0..3 {
                    let ax = &mut self.axes[k];
                    ax.accumulate(z0[k], z[k], u[k], dt);
                    if ax.span >= self.cfg.interval_s * (1.0 - 1e-9) {
                        ax.close(z[k], self.cfg.forget, self.cfg.monitor_s);
                        self.stats.fallbacks += ax.guard(&self.cfg, self.t) as u64;
                    }
                }
            }
            None => self.axes.iter_mut().zip(z).for_each(|(a, z)| a.restart(z)),
        }
        self.since_update += dt;
        if !self.converged() && self.since_update >= self.cfg.update_s * (1.0 - 1e-9) {
            self.since_update = 0.0;
            self.update();
        }
        if self.stats.probe_off_s.is_nan()
            && self.t > self.cfg.probe.ramp_s
            && (0..3).all(|k| self.envelope(self.t, k) == 0.0)
        {
            self.stats.probe_off_s = self.t;
        }
        let (u, clipped) = self.output(e, self.t);
        self.stats.ue_clips += clipped as u64;
        self.prev = Some((z, u));
        (u, clipped)
    }

    /// A policy update on every axis still learning; an axis stops (its policy held, its
    /// probe ramped out) after `converge_updates` consecutive small moves.
    fn update(&mut self) {
        for ax in self.axes.iter_mut().filter(|a| a.frozen_at.is_nan()) {
            match ax.update(&self.cfg) {
                Update::NotPe => self.stats.not_pe += 1,
                Update::NotPd => self.stats.not_pd += 1,
                Update::Accepted(_) => self.stats.updates += 1,
            }
            if ax.stable >= self.cfg.converge_updates {
                ax.frozen_at = self.t;
                ax.rho_star = ax.rho_b();
                ax.x_star = ax.excitation(self.cfg.monitor_s);
            }
        }
        self.w = super::QuadraticPerAxis::from_p(&self.p());
        if self.converged() {
            self.stats.converged_s = self.t;
        }
    }

    /// The relative Bellman residual `√(Σε²/Σρ²)` per axis now, and the guard's reference ρ*
    /// (at convergence, or loaded with the snapshot; NaN before).
    pub fn bellman_residual(&self) -> [(f64, f64); 3] {
        std::array::from_fn(|k| (self.axes[k].rho_b(), self.axes[k].rho_star))
    }

    /// When the residual guard put each axis back on u_e = 0 (NaN: never).
    pub fn axis_fallback_s(&self) -> [f64; 3] {
        std::array::from_fn(|k| self.axes[k].fallback_at)
    }

    /// When each axis converged (s since reset; NaN while it learns).
    pub fn axis_converged_s(&self) -> [f64; 3] {
        std::array::from_fn(|k| self.axes[k].frozen_at)
    }

    /// `λ_min(N_k)` and `λ_min(N_k)/(tr N_k/3)` per axis at its last accepted update (0 before).
    pub fn sigma_accepted(&self) -> [(f64, f64); 3] {
        std::array::from_fn(|k| (self.axes[k].sigma_accepted, self.axes[k].sigma_rel_accepted))
    }

    /// The learned value matrices per axis (0 before the first accepted update).
    pub fn p(&self) -> [Matrix2<f64>; 3] {
        std::array::from_fn(|k| self.axes[k].p)
    }

    /// The gains flying per axis, `u_π = −K z`.
    pub fn gains(&self) -> [[f64; 2]; 3] {
        std::array::from_fn(|k| self.axes[k].k)
    }

    /// The learned weights (layout of [`super::QuadraticPerAxis`]).
    pub fn weights(&self) -> &[f64] {
        self.w.as_slice()
    }

    /// `V(e) = Σ_k z_kᵀ P_k z_k`.
    pub fn value(&self, e: &Vec6) -> f64 {
        (0..3)
            .map(|k| {
                let z = nalgebra::Vector2::new(e[k], e[k + 3]);
                (z.transpose() * self.axes[k].p * z)[0]
            })
            .sum()
    }

    /// `σ = min_k λ_min(N_k)` at the last update attempt (0 before).
    pub fn sigma(&self) -> f64 {
        self.axes
            .iter()
            .map(|a| a.sigma)
            .fold(f64::INFINITY, f64::min)
    }

    /// `min_k λ_min(N_k)/(tr N_k/3)` at the last update attempt.
    pub fn sigma_rel(&self) -> f64 {
        self.axes
            .iter()
            .map(|a| a.sigma_rel)
            .fold(f64::INFINITY, f64::min)
    }

    /// Whether learning has stopped on every axis (converged).
    pub fn converged(&self) -> bool {
        self.axes.iter().all(|a| !a.frozen_at.is_nan())
    }

    /// Counters and times.
    pub fn stats(&self) -> &IrlStats {
        &self.stats
    }

    /// Steps in which u_e was clipped.
    pub fn clamp_count(&self) -> u64 {
        self.stats.ue_clips
    }
}

#[cfg(test)]
mod tests;
