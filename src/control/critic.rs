//! Critic-only ADP ("ADP1"), the paper's (24)–(31), on the tracking error `e ∈ R⁶` (m, m/s).
//!
//! - Value `V(e) = Ŵᵀφ(e)` (24); regulation law `u_e = −½ R⁻¹ gᵀ ∇φᵀ Ŵ` (25), `g = [0; I3]`,
//!   so only the velocity rows of `∇φᵀŴ` enter; `u_e` in m/s², ENU.
//! - Regressor `Φ = ∇φ · ė_model(e, u_e)` (26)–(27): [`ErrorModel::Paper`] uses the paper's
//!   `ė = −K e + g u_e` (14) (no `δ̃`); [`ErrorModel::ClosedLoop`] uses the true closed-loop error
//!   dynamics of the chosen [`DrReading`] (for Backstepping `ė_p = e_v`,
//!   `ė_v = −KpKv e_p − (Kp+Kv) e_v + u_e`). Cost rate `ψ = eᵀQe + u_eᵀRu_e`.
//! - Filters (29) `N' = −cN + ΦΦᵀ`, `S' = −cS + Φψ`, `N(0) = S(0) = 0`, discretised exactly for
//!   the decay with `Φ, ψ` held over the step: `N ← e^{−c h} N + (1 − e^{−c h})/c · ΦΦᵀ`.
//! - `P = NŴ + S` (30); update (31) `Ŵ' = −Γ NᵀP / (‖P‖ + ε)`, forward Euler with the filters of
//!   the *start* of the step (so the very first step has `N = S = 0`, `P = 0`).
//!
//! # Guards and choices (documented deviations from the printed equations)
//! - **‖P‖ guard**: (31) divides by `‖P‖`, which is exactly 0 at the start (`N = S = 0`) and
//!   whenever `Ŵ` solves `NŴ = −S`. We use `‖P‖ + ε` (`ε = 1e-6` default, must be > 0):
//!   the update is then `0` instead of `0/0`, and near the fixed point it becomes the linear
//!   law `−Γ N P/ε` instead of a discontinuous sign-like one. Each Euler step moves `Ŵ` by at most
//!   `h Γ ‖N‖`.
//! - **Normalisation** ([`PhiNormalization`]): with a quadratic basis `Φ = O(|e|²)` and so
//!   `‖N‖ = O(|e|⁴)`: the per-step gain `h Γ ‖N‖` could exceed 1. With normalisation on, the
//!   filters are fed `Φ/m` and `ψ/m`, `m = 1 + ΦᵀΦ`; this keeps the HJB relation
//!   `ψ = −ΦᵀW` (27) (both sides scale), hence the same fixed point, and bounds
//!   `‖ΦΦᵀ‖/m² ≤ ¼`, so `‖N‖ ≤ 1/(4c)` and `h Γ ‖N‖ ≤ h Γ/(4c) ≪ 1`. `Auto` (default) turns it on
//!   for quadratic bases and off for the paper's Gaussians (faithful to (29)).
//! - **Weight bound**: after each update `‖Ŵ‖` is clamped to `weight_bound` (a projection onto a
//!   ball; the step reports `clamped`).
//! - **PE monitor** `σ = λ_min(N)` (symmetric eigen-decomposition) is computed on demand
//!   ([`Critic::sigma`]), never in the hot step. With the paper's settings it is ≈ 0.
//!
//! Per step cost is O(L²): two passes over the column-major `N` (first `NP`, then the rank-1
//! update fused with the next step's `P`), the decay applied lazily through a scalar (see
//! [`Critic::commit`]); the basis products are O(L) (see [`super::basis`]). The textbook dense
//! step is kept in the tests and the fast path is checked against it to 1e-9.
//!
//! The passes are compiled twice: portable, and for AVX2 + FMA (fused multiply-adds), chosen by
//! the `multiversion` crate's CPU detection (`commit_best`), so a given machine always takes the
//! same path (deterministic); the two agree to round-off (tested). In the composite
//! controller the read-only first pass is issued before the basis evaluation so the two overlap
//! (`Critic::learn`). Reductions (`‖P‖²`, `‖Ŵ‖²`, `ΦᵀΦ`) use four interleaved partial sums.

use super::basis::{Basis, Column};
use super::dr::DrReading;
use super::{
    BasisKind, ControlError, Vec3, Vec6, all_finite6, dot_tree, fmadd, positive, stack, wdot6,
};
use multiversion::multiversion;
use multiversion::target::selected_target;
use nalgebra::{SMatrix, SVector};
use serde::{Deserialize, Serialize};

/// The adaptation gain Γ (diagonal): one scalar for all weights, or one value per weight.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum Gamma {
    /// `Γ = γ I`.
    Scalar(f64),
    /// `Γ = diag(γ_1, …, γ_L)`; the length must equal the basis size L.
    Diag(Vec<f64>),
}

impl Default for Gamma {
    fn default() -> Self {
        Gamma::Scalar(1.0)
    }
}

impl Gamma {
    pub(crate) fn to_vector<const L: usize>(
        &self,
        name: &'static str,
    ) -> Result<SVector<f64, L>, ControlError> {
        match self {
            Gamma::Scalar(g) => {
                positive(name, *g)?;
                Ok(SVector::<f64, L>::repeat(*g))
            }
            Gamma::Diag(v) => {
                if v.len() != L {
                    return Err(ControlError::BadLength {
                        name,
                        got: v.len(),
                        expected: L,
                    });
                }
                for &g in v {
                    positive(name, g)?;
                }
                Ok(SVector::<f64, L>::from_column_slice(v))
            }
        }
    }
}

/// Which error model defines `Φ` in (26)–(27).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ErrorModel {
    /// The paper's `ė = −K e + g u_e` (14) (default).
    #[default]
    Paper,
    /// The true closed-loop error dynamics of the selected [`DrReading`] under exact
    /// compensation (see [`DrReading::closed_loop`]).
    ClosedLoop,
}

/// Whether the filters are fed the normalised `Φ/(1+ΦᵀΦ)`, `ψ/(1+ΦᵀΦ)` (see module docs).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PhiNormalization {
    /// On for quadratic bases, off for the Gaussians (default).
    #[default]
    Auto,
    /// Never normalise (the printed (29)).
    Off,
    /// Always normalise.
    On,
}

/// Which critic-only law runs for `kind = "adp1"`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CriticLaw {
    /// The paper's (24)–(31) on the chosen basis (default; the reproduction's ADP1).
    #[default]
    Paper,
    /// Off-policy integral RL on the per-axis quadratic value ([`super::irl`]); needs
    /// `basis = "quadratic_per_axis"`.
    Irl,
}

/// Critic (ADP1) parameters. Also supplies `basis`, `error_model`, `q`, `r`, `weight_bound` to
/// the ADP2 baseline and `q`, `r` to the cost diagnostics of every controller.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CriticConfig {
    /// Filter forgetting rate `c` of (29), 1/s (paper: 1).
    pub c: f64,
    /// Adaptation gain Γ of (31) (paper: I).
    pub gamma: Gamma,
    /// The ‖P‖ guard ε of (31) (default 1e-6, must be > 0).
    pub eps: f64,
    /// Regressors (paper: the 15 Gaussians of (44)).
    pub basis: BasisKind,
    /// Error model defining Φ (paper: (14)).
    pub error_model: ErrorModel,
    /// `Q = diag(q)` of the cost (15), ordered `[e_px, e_py, e_pz, e_vx, e_vy, e_vz]` (paper:
    /// I6). In TOML a scalar (`q = 10`, all six) or six numbers; serialised as six.
    #[serde(deserialize_with = "scalar_or_array::<_, 6>")]
    pub q: Vec6,
    /// `R = diag(r)` of (15), one weight per axis x, y, z (paper: I3). A scalar or three.
    #[serde(deserialize_with = "scalar_or_array::<_, 3>")]
    pub r: Vec3,
    /// `false`: fly the very same controller with the learned part held at its start (`u_e = 0`
    /// for the paper's critic: the DR law bit for bit), no weight update — the ablation.
    pub learn: bool,
    /// The critic-only law (`paper` | `irl`).
    pub law: CriticLaw,
    /// The IRL law's parameters (`law = "irl"`).
    pub irl: super::irl::IrlConfig,
    /// Maximum ‖Ŵ‖ (projection onto a ball; default 1e3).
    pub weight_bound: f64,
    /// If > 0, the controller recomputes σ = λ_min(N) every this many steps (0: on demand only).
    pub sigma_every: u32,
    /// Φ normalisation (see module docs).
    pub normalization: PhiNormalization,
}

impl Default for CriticConfig {
    fn default() -> Self {
        Self {
            c: 1.0,
            gamma: Gamma::Scalar(1.0),
            eps: 1e-6,
            basis: BasisKind::Gaussian15,
            error_model: ErrorModel::Paper,
            q: Vec6::repeat(1.0),
            r: Vec3::repeat(1.0),
            weight_bound: 1e3,
            sigma_every: 0,
            normalization: PhiNormalization::Auto,
            learn: true,
            law: CriticLaw::Paper,
            irl: super::irl::IrlConfig::default(),
        }
    }
}

/// Deserialise `N` numbers from a scalar (repeated) or an array of exactly `N`.
fn scalar_or_array<'de, D, const N: usize>(d: D) -> Result<SVector<f64, N>, D::Error>
where
    D: serde::Deserializer<'de>,
{
    #[derive(Deserialize)]
    #[serde(untagged)]
    enum ScalarOr {
        Scalar(f64),
        Array(Vec<f64>),
    }
    match ScalarOr::deserialize(d)? {
        ScalarOr::Scalar(x) => Ok(SVector::<f64, N>::repeat(x)),
        ScalarOr::Array(v) if v.len() == N => Ok(SVector::<f64, N>::from_column_slice(&v)),
        ScalarOr::Array(v) => Err(serde::de::Error::custom(format!(
            "expected a number or {N} numbers, got {} numbers",
            v.len()
        ))),
    }
}

impl CriticConfig {
    /// The cost's weights and whether the learning is on, in words (for summaries and logs):
    /// `Q = diag(10, 10, 10, 10, 10, 10), R = diag(1, 1, 1); learning on`.
    pub fn cost_text(&self) -> String {
        let list = |v: &[f64]| {
            v.iter()
                .map(|x| format!("{x}"))
                .collect::<Vec<_>>()
                .join(", ")
        };
        format!(
            "Q = diag({}), R = diag({}); learning {}",
            list(self.q.as_slice()),
            list(self.r.as_slice()),
            if self.learn { "on" } else { "off" }
        )
    }

    /// Checks every field (Γ's length is checked against the basis when the critic is built).
    pub fn validate(&self) -> Result<(), ControlError> {
        positive("critic.c", self.c)?;
        positive("critic.eps", self.eps)?;
        positive("critic.weight_bound", self.weight_bound)?;
        for i in 0..6 {
            positive("critic.q", self.q[i])?;
        }
        for i in 0..3 {
            positive("critic.r", self.r[i])?;
        }
        if self.law == CriticLaw::Irl && self.basis != BasisKind::QuadraticPerAxis {
            return Err(ControlError::Invalid {
                name: "critic.basis",
                reason: "law = \"irl\" learns the per-axis quadratic value: set basis = \"quadratic_per_axis\"",
            });
        }
        self.irl.validate()?;
        match &self.gamma {
            Gamma::Scalar(g) => positive("critic.gamma", *g),
            Gamma::Diag(v) => v.iter().try_for_each(|&g| positive("critic.gamma", g)),
        }
    }
}

/// Linear per-axis error dynamics `ė_p = a11 e_p + a12 e_v`, `ė_v = a21 e_p + a22 e_v + u_e`
/// (componentwise over the three axes; `g = [0; I3]`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ErrorDynamics {
    /// ∂ė_p/∂e_p per axis (1/s).
    pub a11: Vec3,
    /// ∂ė_p/∂e_v per axis.
    pub a12: Vec3,
    /// ∂ė_v/∂e_p per axis (1/s²).
    pub a21: Vec3,
    /// ∂ė_v/∂e_v per axis (1/s).
    pub a22: Vec3,
}

impl ErrorDynamics {
    /// The paper's (14): `ė = −K e + g u_e`, `K = diag(kp, kv)`.
    pub fn paper(kp: &Vec3, kv: &Vec3) -> Self {
        Self {
            a11: -kp,
            a12: Vec3::zeros(),
            a21: Vec3::zeros(),
            a22: -kv,
        }
    }

    /// The closed loop of `reading` under exact compensation.
    pub fn closed_loop(reading: DrReading, kp: &Vec3, kv: &Vec3) -> Self {
        let mut d = Self::paper(kp, kv);
        for i in 0..3 {
            let (a11, a12, a21, a22) = reading.closed_loop(kp[i], kv[i]);
            d.a11[i] = a11;
            d.a12[i] = a12;
            d.a21[i] = a21;
            d.a22[i] = a22;
        }
        d
    }

    /// Selected by config.
    pub fn from_model(model: ErrorModel, reading: DrReading, kp: &Vec3, kv: &Vec3) -> Self {
        match model {
            ErrorModel::Paper => Self::paper(kp, kv),
            ErrorModel::ClosedLoop => Self::closed_loop(reading, kp, kv),
        }
    }

    /// `ė(e, u_e)`.
    #[inline(always)]
    pub fn f(&self, e: &Vec6, u_e: &Vec3) -> Vec6 {
        let ep = super::top(e);
        let ev = super::bottom(e);
        let fp = self.a11.component_mul(&ep) + self.a12.component_mul(&ev);
        let fv = self.a21.component_mul(&ep) + self.a22.component_mul(&ev) + u_e;
        stack(&fp, &fv)
    }

    /// Per-axis `(A, B)` with `B = [0; 1]`.
    pub fn axis(&self, k: usize) -> nalgebra::Matrix2<f64> {
        nalgebra::Matrix2::new(self.a11[k], self.a12[k], self.a21[k], self.a22[k])
    }
}

/// Result of evaluating the critic at one error, before any state is changed.
#[derive(Clone, Copy, Debug)]
pub struct CriticEval<const L: usize> {
    /// `u_e` (m/s², ENU).
    pub u_e: Vec3,
    /// `ψ = eᵀQe + u_eᵀRu_e`.
    pub psi: f64,
    /// The regressor `Φ` as fed to the filters (normalised if enabled).
    pub phi_f: SVector<f64, L>,
    /// `ψ` as fed to the filters (normalised if enabled).
    pub psi_f: f64,
}

/// Critic-only ADP (24)–(31) over basis `B` with `L` regressors. See the module docs.
#[derive(Clone, Debug)]
pub struct Critic<B: Basis<L>, const L: usize> {
    basis: B,
    model: ErrorDynamics,
    w: SVector<f64, L>,
    /// Symmetric `N = alpha · n`, stored as full columns `n[j][i] = N_ij / alpha` (lazy decay),
    /// each padded with zero rows to whole 256-bit vectors ([`Basis::Col`]).
    n: [B::Col; L],
    /// Scale of the lazily decayed `n` (see [`Critic::commit`]).
    alpha: f64,
    /// `P = NŴ + S` for the current state (computed eagerly at the end of each update).
    p: SVector<f64, L>,
    /// `‖P‖²` of the cached `P`.
    p_norm2: f64,
    s: SVector<f64, L>,
    gamma: SVector<f64, L>,
    eps: f64,
    c: f64,
    q: Vec6,
    r: Vec3,
    r_inv: Vec3,
    bound: f64,
    normalize: bool,
    decay_dt: f64,
    decay_a: f64,
    decay_b: f64,
    sigma_cache: Option<f64>,
    clamp_count: u64,
    /// Run the kernels in the CPU's best build (`false` only in tests: portable).
    fma: bool,
}

/// [`Critic::commit`] compiled for AVX2 + FMA where the CPU has both, else portable (the
/// `multiversion` crate detects the CPU once and dispatches).
#[multiversion(targets("x86_64+avx2+fma"))]
fn commit_best<B: Basis<L>, const L: usize>(
    c: &mut Critic<B, L>,
    ev: &CriticEval<L>,
    dt: f64,
) -> bool {
    const FMA: bool = selected_target!().supports_feature_str("fma");
    c.commit_impl::<FMA>(ev, dt)
}

impl<B: Basis<L>, const L: usize> Critic<B, L> {
    /// A critic with zero weights and filters. Errors name the offending config field.
    pub fn new(cfg: &CriticConfig, model: ErrorDynamics) -> Result<Self, ControlError> {
        cfg.validate()?;
        let gamma = cfg.gamma.to_vector::<L>("critic.gamma")?;
        let normalize = match cfg.normalization {
            PhiNormalization::Auto => B::QUADRATIC,
            PhiNormalization::Off => false,
            PhiNormalization::On => true,
        };
        Ok(Self {
            basis: B::default(),
            model,
            w: SVector::zeros(),
            n: [B::Col::default(); L],
            alpha: 1.0,
            p: SVector::zeros(),
            p_norm2: 0.0,
            s: SVector::zeros(),
            gamma,
            eps: cfg.eps,
            c: cfg.c,
            q: cfg.q,
            r: cfg.r,
            r_inv: cfg.r.map(|x| 1.0 / x),
            bound: cfg.weight_bound,
            normalize,
            decay_dt: f64::NAN,
            decay_a: 1.0,
            decay_b: 0.0,
            sigma_cache: Some(0.0),
            clamp_count: 0,
            fma: true,
        })
    }

    /// `Ŵ = 0`, `N = S = 0`.
    pub fn reset(&mut self) {
        self.w = SVector::zeros();
        self.n = [B::Col::default(); L];
        self.alpha = 1.0;
        self.p = SVector::zeros();
        self.p_norm2 = 0.0;
        self.s = SVector::zeros();
        self.sigma_cache = Some(0.0);
        self.clamp_count = 0;
    }

    /// The error model used for Φ.
    pub fn model(&self) -> &ErrorDynamics {
        &self.model
    }

    /// `u_e(e) = −½ R⁻¹ gᵀ ∇φ(e)ᵀ Ŵ` (25) for the current weights, without any update.
    pub fn policy(&self, e: &Vec6) -> Vec3 {
        let ev = self.basis.eval(e);
        self.u_e_of(&ev)
    }

    #[inline(always)]
    fn u_e_of(&self, ev: &B::Eval) -> Vec3 {
        let gv = self.basis.grad_t(ev, &self.w);
        Vec3::new(gv[3], gv[4], gv[5]).component_mul(&self.r_inv) * -0.5
    }

    /// Evaluate `u_e`, `Φ`, `ψ` at `e` without changing any state. `None` if `e` is non-finite
    /// or the results are non-finite or beyond 1e150 (overflow guard for the filters).
    #[inline(always)]
    pub fn evaluate(&self, e: &Vec6) -> Option<CriticEval<L>> {
        if !all_finite6(e) {
            return None;
        }
        let ev = self.basis.eval(e);
        let u_e = self.u_e_of(&ev);
        let f = self.model.f(e, &u_e);
        let mut phi = self.basis.grad_mul(&ev, &f);
        let psi = wdot6(e, &self.q)
            + ((u_e.x * self.r.x * u_e.x + u_e.y * self.r.y * u_e.y) + u_e.z * self.r.z * u_e.z);
        let pp = dot_tree(&phi.data.0[0], &phi.data.0[0]);
        let ok = pp.is_finite()
            && psi.is_finite()
            && pp < 1e150
            && psi < 1e150
            && super::all_finite3(&u_e);
        if !ok {
            return None;
        }
        let mut psi_f = psi;
        if self.normalize {
            let m = 1.0 / (1.0 + pp);
            phi *= m;
            psi_f *= m;
        }
        Some(CriticEval {
            u_e,
            psi,
            phi_f: phi,
            psi_f,
        })
    }

    /// Apply (31) then advance the filters (29) by `dt` (s, must be > 0 and finite: checked by
    /// the caller). Returns `true` if `‖Ŵ‖` was clamped to the bound.
    ///
    /// Implementation (same arithmetic as the textbook step, reordered):
    /// - *lazy decay*: `N = α Ñ`; the decay `N ← aN` is `α ← aα`, so the rank-1 update is
    ///   `Ñ ← Ñ + (b/α) ΦΦᵀ` with no pass over `N` for the decay (`Ñ` is rescaled when `α` gets
    ///   below 1e-100, i.e. every ~230/c s);
    /// - *eager P*: `P_{k+1} = N_{k+1}Ŵ_{k+1} + S_{k+1}` is accumulated in the same pass as the
    ///   rank-1 update and kept for the next step, so each step makes two passes over `N`
    ///   (`NP`, then update + next `P`).
    #[inline]
    pub fn commit(&mut self, ev: &CriticEval<L>, dt: f64) -> bool {
        if self.fma {
            return commit_best(self, ev, dt);
        }
        self.commit_impl::<false>(ev, dt)
    }

    #[inline(always)]
    fn commit_impl<const F: bool>(&mut self, ev: &CriticEval<L>, dt: f64) -> bool {
        let np = self.pass1::<F>();
        self.commit_with::<F>(ev, &np, dt)
    }

    /// Pass 1 of [`Critic::commit`]: `Ñ P` (the caller scales by α) with the filters at the
    /// start of the step. Read-only, so the fused step issues it before the basis evaluation
    /// and the two overlap.
    #[inline(always)]
    pub(crate) fn pass1<const F: bool>(&self) -> B::Col {
        let p = &self.p.data.0[0];
        // The padding rows are zero in every column, so they stay zero here.
        let mut np = B::Col::default();
        let acc = np.lanes_mut();
        for j in 0..L {
            let pj = p[j];
            let col = self.n[j].lanes();
            for i in 0..acc.len() {
                acc[i] = fmadd::<F>(col[i], pj, acc[i]);
            }
        }
        np
    }

    /// Evaluate at `e`, check `u_d + u_e` is finite, then commit (the composite controller's
    /// step): `None` leaves the state untouched. Same arithmetic as `evaluate` + `commit`.
    #[inline(always)]
    pub(crate) fn learn<const F: bool>(
        &mut self,
        e: &Vec6,
        u_d: &Vec3,
        dt: f64,
    ) -> Option<(CriticEval<L>, bool)> {
        let np = self.pass1::<F>();
        let ev = self.evaluate(e)?;
        if !super::all_finite3(&(u_d + ev.u_e)) {
            return None;
        }
        let clamped = self.commit_with::<F>(&ev, &np, dt);
        Some((ev, clamped))
    }

    /// [`Critic::commit`] given pass 1's `Ñ P`.
    #[inline(always)]
    fn commit_with<const F: bool>(&mut self, ev: &CriticEval<L>, np: &B::Col, dt: f64) -> bool {
        if dt != self.decay_dt {
            self.decay_dt = dt;
            self.decay_a = (-self.c * dt).exp();
            self.decay_b = -(-self.c * dt).exp_m1() / self.c;
        }
        let (a, b) = (self.decay_a, self.decay_b);
        let alpha = self.alpha;
        // (31) with the ‖P‖ guard (‖P‖² was formed with P at the end of the last update).
        let k = alpha * dt / (self.p_norm2.sqrt() + self.eps);
        let phi = &ev.phi_f.data.0[0];
        let gamma = &self.gamma.data.0[0];
        {
            let w = &mut self.w.data.0[0];
            let np = np.lanes();
            for i in 0..L {
                w[i] = fmadd::<F>(-(k * gamma[i]), np[i], w[i]);
            }
        }
        // Compared squared: the square root is only taken when the bound bites.
        let wn2 = dot_tree(&self.w.data.0[0], &self.w.data.0[0]);
        let clamped = wn2 > self.bound * self.bound;
        if clamped {
            self.w *= self.bound / wn2.sqrt();
            self.clamp_count += 1;
        }
        // S ← aS + bψΦ.
        let bpsi = b * ev.psi_f;
        {
            let s = &mut self.s.data.0[0];
            for i in 0..L {
                s[i] = fmadd::<F>(a, s[i], bpsi * phi[i]);
            }
        }
        // Pass 2: Ñ ← Ñ + (b/α') ΦΦᵀ, α' = aα, fused with P' = α' Ñ Ŵ + S; Φ padded with
        // zeros like the columns. One accumulator: a second one (even/odd columns) spills
        // registers and measured slower (347 vs 318 ns per ADP1 step).
        let alpha_n = alpha * a;
        let cb = b / alpha_n;
        let w = &self.w.data.0[0];
        let mut phi_p = B::Col::default();
        phi_p.lanes_mut()[..L].copy_from_slice(phi);
        let phi_p = phi_p.lanes();
        let mut pt = B::Col::default();
        let acc = pt.lanes_mut();
        for j in 0..L {
            let (cj, wj) = (cb * phi[j], w[j]);
            let col = self.n[j].lanes_mut();
            for i in 0..col.len() {
                col[i] = fmadd::<F>(cj, phi_p[i], col[i]);
                acc[i] = fmadd::<F>(col[i], wj, acc[i]);
            }
        }
        let s = &self.s.data.0[0];
        let pnew = &mut self.p.data.0[0];
        for i in 0..L {
            pnew[i] = fmadd::<F>(alpha_n, acc[i], s[i]);
        }
        self.p_norm2 = dot_tree(pnew, pnew);
        self.alpha = alpha_n;
        if alpha_n < 1e-100 {
            for col in self.n.iter_mut() {
                for x in col.lanes_mut() {
                    *x *= alpha_n;
                }
            }
            self.alpha = 1.0;
        }
        self.sigma_cache = None;
        clamped
    }

    /// Recompute the cached `P = NŴ + S` (after the weights were set from outside).
    fn refresh_p(&mut self) {
        let mut pt = [0.0; L];
        for j in 0..L {
            let wj = self.w[j];
            for i in 0..L {
                pt[i] += self.n[j].lanes()[i] * wj;
            }
        }
        for i in 0..L {
            self.p[i] = self.alpha * pt[i] + self.s[i];
        }
        self.p_norm2 = dot_tree(&self.p.data.0[0], &self.p.data.0[0]);
    }

    /// Evaluate and commit in one call (for use outside the composite controller). Returns
    /// `(u_e, ψ, clamped)`, or `None` (state untouched) for a non-finite `e` or a bad `dt`.
    pub fn step(&mut self, e: &Vec6, dt: f64) -> Option<(Vec3, f64, bool)> {
        if !(dt.is_finite() && dt > 0.0) {
            return None;
        }
        let ev = self.evaluate(e)?;
        let clamped = self.commit(&ev, dt);
        Some((ev.u_e, ev.psi, clamped))
    }

    /// The weights Ŵ.
    pub fn weights(&self) -> &[f64] {
        self.w.as_slice()
    }

    /// The weights Ŵ as a static vector.
    pub fn weight_vector(&self) -> &SVector<f64, L> {
        &self.w
    }

    /// Overwrite the weights (e.g. to warm-start); non-finite entries are rejected.
    pub fn set_weights(&mut self, w: &SVector<f64, L>) -> bool {
        if w.iter().all(|x| x.is_finite()) {
            self.w = *w;
            self.refresh_p();
            true
        } else {
            false
        }
    }

    /// `V(e) = Ŵᵀφ(e)` (24).
    pub fn value(&self, e: &Vec6) -> f64 {
        self.w.dot(&self.basis.phi(&self.basis.eval(e)))
    }

    /// The filter matrix N (29).
    pub fn n_matrix(&self) -> SMatrix<f64, L, L> {
        SMatrix::<f64, L, L>::from_fn(|i, j| self.alpha * self.n[j].lanes()[i])
    }

    /// The filter vector S (29).
    pub fn s_vector(&self) -> &SVector<f64, L> {
        &self.s
    }

    /// The PE monitor `σ = λ_min(N)` (symmetric eigen-decomposition; cached until the next
    /// update). ≈ 0 means Φ is not persistently exciting (Theorem 1's assumption fails).
    pub fn sigma(&mut self) -> f64 {
        if let Some(s) = self.sigma_cache {
            return s;
        }
        // Dynamic-size copy (heap, off the hot path): nalgebra's eigen-solver needs typenum dims.
        let m = nalgebra::DMatrix::from_fn(L, L, |i, j| self.alpha * self.n[j].lanes()[i]);
        let s = nalgebra::SymmetricEigen::new(m).eigenvalues.min();
        self.sigma_cache = Some(s);
        s
    }

    /// How many updates have been clamped to the weight bound since the last reset.
    pub fn clamp_count(&self) -> u64 {
        self.clamp_count
    }

    /// Whether Φ is normalised (resolved from [`PhiNormalization`]).
    pub fn normalized(&self) -> bool {
        self.normalize
    }
}

#[cfg(test)]
mod tests {
    use super::super::basis::{Gaussian15, QuadraticAll, QuadraticPerAxis};
    use super::super::lqr;
    use super::super::testutil::lcg;
    use super::*;

    /// Plain reference of one critic step: dense ∇φ, dense N, textbook (25)–(31).
    struct Plain<const L: usize> {
        w: SVector<f64, L>,
        n: SMatrix<f64, L, L>,
        s: SVector<f64, L>,
    }

    fn plain_step<B: Basis<L>, const L: usize>(
        pl: &mut Plain<L>,
        b: &B,
        model: &ErrorDynamics,
        cfg: &CriticConfig,
        e: &Vec6,
        dt: f64,
    ) -> Vec3 {
        let j = b.jacobian(e); // L×6
        let gw = j.transpose() * pl.w;
        let u_e = Vec3::new(gw[3] / cfg.r[0], gw[4] / cfg.r[1], gw[5] / cfg.r[2]) * -0.5;
        let mut phi = j * model.f(e, &u_e);
        let mut psi = e.component_mul(&cfg.q).dot(e) + u_e.component_mul(&cfg.r).dot(&u_e);
        if B::QUADRATIC {
            let m = 1.0 + phi.norm_squared();
            phi /= m;
            psi /= m;
        }
        let p = pl.n * pl.w + pl.s;
        let g = match &cfg.gamma {
            Gamma::Scalar(g) => *g,
            Gamma::Diag(_) => unreachable!(),
        };
        pl.w -= (pl.n.transpose() * p) * (g * dt / (p.norm() + cfg.eps));
        let a = (-cfg.c * dt).exp();
        let bb = (1.0 - a) / cfg.c;
        pl.n = pl.n * a + phi * phi.transpose() * bb;
        pl.s = pl.s * a + phi * (psi * bb);
        u_e
    }

    fn compare_with_plain<B: Basis<L>, const L: usize>(scale: f64, c: f64) {
        let cfg = CriticConfig {
            gamma: Gamma::Scalar(3.0),
            c,
            ..Default::default()
        };
        let model = ErrorDynamics::paper(&Vec3::repeat(1.0), &Vec3::repeat(2.0));
        let mut c = Critic::<B, L>::new(&cfg, model).unwrap();
        let mut pl = Plain::<L> {
            w: SVector::zeros(),
            n: SMatrix::zeros(),
            s: SVector::zeros(),
        };
        let mut seed = 5;
        let mut e = Vec6::from_fn(|_, _| scale * lcg(&mut seed));
        for k in 0..400 {
            let dt = if k % 3 == 0 { 0.002 } else { 0.001 };
            let (u, _, _) = c.step(&e, dt).unwrap();
            let up = plain_step(&mut pl, &B::default(), &model, &cfg, &e, dt);
            assert!(
                (u - up).norm() <= 1e-9 * (1.0 + up.norm()),
                "k={k}: {u:?} vs {up:?}"
            );
            let wdiff = (c.weight_vector() - pl.w).norm();
            assert!(
                wdiff <= 1e-9 * (1.0 + pl.w.norm()),
                "k={k}: weights differ by {wdiff}"
            );
            e += model.f(&e, &u) * dt + Vec6::from_fn(|_, _| 0.05 * lcg(&mut seed));
        }
        assert!(pl.w.norm() > 1e-4 / cfg.c, "weights moved");
        if cfg.c > 100.0 {
            // without rescaling α would be e^{−c Σdt} ≈ 1e-139 here
            assert!(c.alpha >= 1e-100, "rescaling path taken");
        }
        assert!((c.n_matrix() - pl.n).norm() <= 1e-9 * (1.0 + pl.n.norm()));
    }

    /// The fused O(L²) step with the O(L) basis products equals the textbook dense step.
    #[test]
    fn fast_step_matches_plain_reference() {
        compare_with_plain::<Gaussian15, 15>(2.0, 1.0);
        compare_with_plain::<QuadraticPerAxis, 9>(1.0, 1.0);
        compare_with_plain::<QuadraticAll, 21>(1.0, 1.0);
        // c = 600: the lazy-decay scale α drops below 1e-100 within the run (rescaling path).
        compare_with_plain::<Gaussian15, 15>(2.0, 600.0);
        compare_with_plain::<QuadraticAll, 21>(1.0, 600.0);
    }

    /// The portable kernels and the AVX2 + FMA ones (when this CPU has them) agree to round-off,
    /// and each is deterministic.
    #[test]
    fn portable_and_fma_kernels_agree() {
        fn run(fma: bool) -> (SVector<f64, 15>, SMatrix<f64, 15, 15>) {
            let model = ErrorDynamics::paper(&Vec3::repeat(1.0), &Vec3::repeat(2.0));
            let mut c = Critic::<Gaussian15, 15>::new(&CriticConfig::default(), model).unwrap();
            c.fma = fma;
            let mut seed = 11;
            let mut e = Vec6::from_fn(|_, _| 2.0 * lcg(&mut seed));
            for _ in 0..2000 {
                let (u, _, _) = c.step(&e, 0.001).unwrap();
                e += model.f(&e, &u) * 0.001 + Vec6::from_fn(|_, _| 0.02 * lcg(&mut seed));
            }
            (*c.weight_vector(), c.n_matrix())
        }
        let (w0, n0) = run(false);
        let (w1, n1) = run(true);
        assert_eq!((w0, n0), run(false), "portable path is deterministic");
        assert_eq!((w1, n1), run(true), "dispatched path is deterministic");
        assert!(w0.norm() > 1e-6, "weights moved");
        assert!((w0 - w1).norm() <= 1e-9 * w0.norm(), "{w0:?} vs {w1:?}");
        assert!((n0 - n1).norm() <= 1e-12 * (1.0 + n0.norm()));
    }

    /// The ‖P‖ guard: at the first step N = S = 0 so P = 0; without the ε guard (31) is 0/0.
    #[test]
    fn first_step_with_zero_filters_is_finite() {
        let model = ErrorDynamics::paper(&Vec3::repeat(1.0), &Vec3::repeat(2.0));
        let mut c = Critic::<Gaussian15, 15>::new(&CriticConfig::default(), model).unwrap();
        let e = Vec6::new(-5.0, 3.0, -7.0, 0.0, -3.1, 0.0);
        let (u, psi, _) = c.step(&e, 0.001).unwrap();
        assert!(u.iter().all(|x| x.is_finite()) && psi.is_finite());
        assert!(c.weights().iter().all(|x| x.is_finite()));
        // P was 0 at the first step: the weights did not move, the filters did.
        assert!(c.weights().iter().all(|&x| x == 0.0));
        assert!(c.s_vector().norm() > 0.0);
        // The same update without the guard is NaN: this is what the guard is for.
        let p = SVector::<f64, 15>::zeros();
        let n = SMatrix::<f64, 15, 15>::zeros();
        let unguarded = (n.transpose() * p) / p.norm();
        assert!(unguarded.iter().any(|x| x.is_nan()));
        // And an ε of zero is rejected at construction.
        let bad = CriticConfig {
            eps: 0.0,
            ..Default::default()
        };
        assert!(matches!(
            Critic::<Gaussian15, 15>::new(&bad, model),
            Err(ControlError::NonPositive {
                name: "critic.eps",
                ..
            })
        ));
    }

    /// Starting at zero error keeps P = 0 for several steps (Φ = 0, ψ = 0): still finite.
    #[test]
    fn zero_error_keeps_p_zero_and_weights_finite() {
        let model = ErrorDynamics::paper(&Vec3::repeat(1.0), &Vec3::repeat(2.0));
        for_each_basis_zero(model);
    }

    fn for_each_basis_zero(model: ErrorDynamics) {
        let mut g = Critic::<Gaussian15, 15>::new(&CriticConfig::default(), model).unwrap();
        let mut q = Critic::<QuadraticAll, 21>::new(&CriticConfig::default(), model).unwrap();
        for _ in 0..10 {
            let (u, _, _) = g.step(&Vec6::zeros(), 0.001).unwrap();
            assert!(u.iter().all(|x| x.is_finite()));
            let (u, _, _) = q.step(&Vec6::zeros(), 0.001).unwrap();
            assert!(u.iter().all(|x| x.is_finite()));
        }
        assert!(g.weights().iter().chain(q.weights()).all(|x| *x == 0.0));
    }

    #[test]
    fn weight_bound_clamps_and_reports() {
        let model = ErrorDynamics::paper(&Vec3::repeat(1.0), &Vec3::repeat(2.0));
        let cfg = CriticConfig {
            weight_bound: 0.05,
            gamma: Gamma::Scalar(50.0),
            basis: BasisKind::QuadraticPerAxis,
            ..Default::default()
        };
        let mut c = Critic::<QuadraticPerAxis, 9>::new(&cfg, model).unwrap();
        let mut any = false;
        let mut seed = 1;
        for _ in 0..5000 {
            let e = Vec6::from_fn(|_, _| lcg(&mut seed));
            let (_, _, cl) = c.step(&e, 0.001).unwrap();
            any |= cl;
            assert!(c.weight_vector().norm() <= 0.05 * (1.0 + 1e-12));
        }
        assert!(any && c.clamp_count() > 0);
    }

    #[test]
    fn config_validation_names_fields() {
        let model = ErrorDynamics::paper(&Vec3::repeat(1.0), &Vec3::repeat(2.0));
        let cases: Vec<(CriticConfig, &str)> = vec![
            (
                CriticConfig {
                    c: 0.0,
                    ..Default::default()
                },
                "critic.c",
            ),
            (
                CriticConfig {
                    c: f64::NAN,
                    ..Default::default()
                },
                "critic.c",
            ),
            (
                CriticConfig {
                    gamma: Gamma::Scalar(-1.0),
                    ..Default::default()
                },
                "critic.gamma",
            ),
            (
                CriticConfig {
                    weight_bound: 0.0,
                    ..Default::default()
                },
                "critic.weight_bound",
            ),
            (
                CriticConfig {
                    q: Vec6::new(1.0, 1.0, 0.0, 1.0, 1.0, 1.0),
                    ..Default::default()
                },
                "critic.q",
            ),
            (
                CriticConfig {
                    r: Vec3::new(1.0, -1.0, 1.0),
                    ..Default::default()
                },
                "critic.r",
            ),
        ];
        for (cfg, name) in cases {
            match Critic::<Gaussian15, 15>::new(&cfg, model) {
                Err(ControlError::NonPositive { name: n, .. }) => assert_eq!(n, name),
                other => panic!("{name}: {other:?}"),
            }
        }
        let wrong_len = CriticConfig {
            gamma: Gamma::Diag(vec![1.0; 9]),
            ..Default::default()
        };
        assert!(matches!(
            Critic::<Gaussian15, 15>::new(&wrong_len, model),
            Err(ControlError::BadLength {
                got: 9,
                expected: 15,
                ..
            })
        ));
        assert!(Critic::<QuadraticPerAxis, 9>::new(&wrong_len, model).is_ok());
    }

    /// Trains a quadratic critic on `ė = A e + B u_e` with periodic resets to random initial
    /// errors (rich excitation); returns the learned per-axis P matrices.
    fn train_per_axis(model: ErrorDynamics, seconds: f64) -> [nalgebra::Matrix2<f64>; 3] {
        let cfg = CriticConfig {
            basis: BasisKind::QuadraticPerAxis,
            gamma: Gamma::Scalar(20.0),
            c: 1.0,
            ..Default::default()
        };
        let mut c = Critic::<QuadraticPerAxis, 9>::new(&cfg, model).unwrap();
        let dt = 0.002;
        let mut seed = 42;
        let mut e = Vec6::zeros();
        let steps = (seconds / dt) as usize;
        let reset_every = (0.5 / dt) as usize;
        for k in 0..steps {
            if k % reset_every == 0 {
                e = Vec6::from_fn(|_, _| 2.0 * lcg(&mut seed));
            }
            let (u, _, _) = c.step(&e, dt).unwrap();
            // exact-enough integration of the linear model (RK2)
            let k1 = model.f(&e, &u);
            let k2 = model.f(&(e + k1 * dt), &u);
            e += (k1 + k2) * (dt / 2.0);
        }
        assert!(c.sigma() > 1e-6, "excitation is rich: σ = {}", c.sigma());
        QuadraticPerAxis::to_p(c.weight_vector())
    }

    fn assert_within_1pct(
        learned: &[nalgebra::Matrix2<f64>; 3],
        riccati: &[nalgebra::Matrix2<f64>; 3],
    ) {
        for k in 0..3 {
            let err = (learned[k] - riccati[k]).norm() / riccati[k].norm();
            eprintln!("axis {k}: relative error to Riccati P = {err:.2e}");
            assert!(
                err < 0.01,
                "axis {k}: learned {} vs Riccati {} (rel {err})",
                learned[k],
                riccati[k]
            );
        }
    }

    /// Must-show 3: the quadratic critic on the paper's error model recovers the Riccati P.
    #[test]
    fn quadratic_critic_converges_to_riccati_paper_model() {
        let (kp, kv) = (Vec3::new(1.0, 1.5, 2.0), Vec3::new(2.0, 2.5, 1.0));
        let learned = train_per_axis(ErrorDynamics::paper(&kp, &kv), 60.0);
        let riccati = lqr::critic_model_riccati(&kp, &kv);
        assert_within_1pct(&learned, &riccati);
    }

    /// Same on the true closed loop of the backstepping reading (a coupled 2×2 problem).
    #[test]
    fn quadratic_critic_converges_to_riccati_closed_loop_model() {
        let (kp, kv) = (Vec3::repeat(1.0), Vec3::repeat(2.0));
        let model = ErrorDynamics::closed_loop(DrReading::Backstepping, &kp, &kv);
        let learned = train_per_axis(model, 60.0);
        let riccati = lqr::closed_loop_model_riccati(DrReading::Backstepping, &kp, &kv);
        assert_within_1pct(&learned, &riccati);
    }

    /// The all-pairs quadratic basis (L = 21) recovers the full 6×6 Riccati matrix, including
    /// the zero cross-axis blocks.
    #[test]
    fn quadratic_all_critic_recovers_6x6_riccati() {
        let (kp, kv) = (Vec3::new(1.0, 1.5, 2.0), Vec3::new(2.0, 1.0, 3.0));
        let model = ErrorDynamics::closed_loop(DrReading::Backstepping, &kp, &kv);
        let cfg = CriticConfig {
            basis: BasisKind::QuadraticAll,
            gamma: Gamma::Scalar(100.0),
            ..Default::default()
        };
        let mut c = Critic::<QuadraticAll, 21>::new(&cfg, model).unwrap();
        let (dt, mut seed) = (0.002, 17);
        let mut e = Vec6::zeros();
        for k in 0..(200.0 / dt) as usize {
            if k % 250 == 0 {
                e = Vec6::from_fn(|_, _| 2.0 * lcg(&mut seed));
            }
            let (u, _, _) = c.step(&e, dt).unwrap();
            let k1 = model.f(&e, &u);
            let k2 = model.f(&(e + k1 * dt), &u);
            e += (k1 + k2) * (dt / 2.0);
        }
        let ps = lqr::closed_loop_model_riccati(DrReading::Backstepping, &kp, &kv);
        let mut want = nalgebra::Matrix6::zeros();
        for k in 0..3 {
            for (a, b) in [(0, 0), (0, 1), (1, 0), (1, 1)] {
                want[(k + 3 * a, k + 3 * b)] = ps[k][(a, b)];
            }
        }
        let got = QuadraticAll::to_p(c.weight_vector());
        let rel = (got - want).norm() / want.norm();
        eprintln!("6x6: relative error to Riccati P = {rel:.2e}");
        assert!(rel < 0.01, "learned {got} vs Riccati {want} ({rel})");
    }

    /// Must-show 5: with the paper's settings (15 Gaussians with collinear centres), N is rank
    /// deficient in practice: σ = λ_min(N) ≈ 0 (PE does not hold).
    #[test]
    fn sigma_is_near_zero_with_paper_gaussians() {
        let (kp, kv) = (Vec3::repeat(1.0), Vec3::repeat(2.0));
        let model = ErrorDynamics::paper(&kp, &kv);
        let mut c = Critic::<Gaussian15, 15>::new(&CriticConfig::default(), model).unwrap();
        let mut e = Vec6::new(-5.0, 3.0, -7.0, 0.0, -std::f64::consts::PI, 0.0);
        let dt = 0.001;
        for _ in 0..10000 {
            let (u, _, _) = c.step(&e, dt).unwrap();
            e += model.f(&e, &u) * dt;
        }
        let sigma = c.sigma();
        let n = c.n_matrix();
        let lmax = nalgebra::SymmetricEigen::new(n).eigenvalues.max();
        assert!(
            sigma.abs() < 1e-9 * lmax.max(1e-300) + 1e-12,
            "σ = {sigma}, λmax = {lmax}"
        );
        assert!(lmax > 0.0);
    }
}
