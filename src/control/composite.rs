//! The composite controller (12) `u = u_d + u_e`: ESO (7) → disturbance rejection (13) →
//! optimal regulation (25) with critic-only ADP (ADP1, (24)–(31)) or the ADP2 actor–critic
//! baseline, or no learning (DR, eq. (45)). ENU, SI units; `u` is the virtual acceleration
//! (m/s², net of gravity, the paper's `u_x, u_y, u_z`); feed it to [`super::allocate`].
//!
//! # Step order
//! 1. ESO update with the new measurement and the input applied over the last step (the previous
//!    `u`, or what [`Controller::record_applied`] set);
//! 2. `e = [p − p_d; v − v_d]`; 3. `u_d` (13); 4. `u_e` (25) with the current weights, then the
//!    weight/filter update; 5. `u = u_d + u_e`, stored as the applied input for the next step.
//!
//! # Invalid input
//! `step` never panics and never returns a non-finite `u`. If `dt` is not finite, `≤ 0` or
//! `> dt_max` ([`StepStatus::HeldBadDt`]), if any field of the state or reference (including
//! `yaw`) is NaN/±inf ([`StepStatus::HeldNonFiniteInput`]), or if the computed output would be
//! non-finite or overflow ([`StepStatus::HeldNonFiniteOutput`]), the step returns the **last good
//! output** (initially all zeros, so `u = 0`) with that status, and **no internal state changes**
//! (ESO, weights, filters and the stored applied input are only committed after the whole step
//! succeeded). The caller (the daemon) must fail safe on a persistent non-`Ok` status and should
//! [`Controller::reset`] after long gaps.

use super::actor_critic::{ActorCritic, ActorCriticConfig};
use super::basis::{Basis, BasisKind, Gaussian15, QuadraticAll, QuadraticPerAxis};
use super::critic::{Critic, CriticConfig, CriticLaw, ErrorDynamics, Gamma};
use super::dr::{DrReading, dr_law};
use super::eso::{self, Eso};
use super::irl::IrlCritic;
use super::{ControlError, MeasuredState, RefSample, Vec3, Vec6, all_finite3, positive, stack};
use multiversion::multiversion;
use multiversion::target::selected_target;
use serde::{Deserialize, Serialize};

/// Which controller runs.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ControllerKind {
    /// ESO + DR law only (`u_e = 0`), the paper's (45).
    Dr,
    /// ESO + DR + critic-only ADP, the proposed controller (default).
    #[default]
    Adp1,
    /// ESO + DR + actor–critic ADP2 baseline.
    Adp2,
}

/// Full controller configuration (loaded from TOML by the daemon; unknown keys are rejected,
/// missing keys take the [`ControllerConfig::paper_adp1`] values).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ControllerConfig {
    /// Controller variant.
    pub kind: ControllerKind,
    /// `Kp` (1/s): first three diagonal entries of the paper's K.
    pub kp: Vec3,
    /// `Kv` (1/s): last three diagonal entries of the paper's K.
    pub kv: Vec3,
    /// ESO bandwidth w0 (rad/s).
    pub w0: f64,
    /// Reading of (13).
    pub reading: DrReading,
    /// Critic (ADP1) parameters; `q`, `r` also define the cost diagnostics for every kind.
    pub critic: CriticConfig,
    /// ADP2 parameters.
    pub adp2: ActorCriticConfig,
    /// Largest accepted step (s); `w0 · dt_max ≤ 1`. Default 0.05 (a 50 Hz loop with jitter
    /// still passes; longer gaps are held, see the module docs).
    pub dt_max: f64,
}

impl Default for ControllerConfig {
    /// What flies: [`ControllerConfig::flight`].
    fn default() -> Self {
        Self::flight()
    }
}

impl ControllerConfig {
    fn base(kind: ControllerKind, kv: f64) -> Self {
        Self {
            kind,
            kp: Vec3::repeat(1.0),
            kv: Vec3::repeat(kv),
            w0: 10.0,
            reading: DrReading::Backstepping,
            critic: CriticConfig::default(),
            adp2: ActorCriticConfig::default(),
            dt_max: 0.05,
        }
    }

    /// DR baseline, eq. (45): `K = diag(1,1,1,4,4,4)`, `w0 = 10`.
    pub fn paper_dr() -> Self {
        Self::base(ControllerKind::Dr, 4.0)
    }

    /// ADP1 (Section IV): `K = diag(1,1,1,2,2,2)`, `c = 1`, `Γ = I`, 15 Gaussians, `Q = R = I`.
    /// The paper does not state w0 for ADP1; we use the DR value `w0 = 10`.
    pub fn paper_adp1() -> Self {
        Self::base(ControllerKind::Adp1, 2.0)
    }

    /// What the bridge flies: the paper's ADP1 with the full backstepping reading of (13)
    /// ([`DrReading::BacksteppingFull`]: the ESO's position rows too, since a real vehicle's
    /// position and velocity estimates disagree), accepting steps up to `dt_max = 0.1` s (the
    /// longest `w0 = 10` allows: a 10 Hz position link steps at its own period instead of
    /// being clamped to half of it). The reproduction uses [`Self::paper_adp1`].
    pub fn flight() -> Self {
        Self {
            reading: DrReading::BacksteppingFull,
            dt_max: 0.1,
            ..Self::paper_adp1()
        }
    }

    /// ADP2: ADP1's K, `w0 = 10`, `Γc = Γa = I` (F1, F2: see [`super::actor_critic`]).
    pub fn paper_adp2() -> Self {
        Self::base(ControllerKind::Adp2, 2.0)
    }

    /// Ablation: DR with ADP1's gains `K = diag(1,1,1,2,2,2)` and `u_e = 0`.
    pub fn dr_with_adp1_gains() -> Self {
        Self::base(ControllerKind::Dr, 2.0)
    }

    /// Check every field; errors name the field and the reason.
    pub fn validate(&self) -> Result<(), ControlError> {
        for i in 0..3 {
            positive("kp", self.kp[i])?;
            positive("kv", self.kv[i])?;
        }
        eso::check_sampling(self.w0, self.dt_max)?;
        self.critic.validate()?;
        self.adp2.validate()?;
        if self.kind == ControllerKind::Adp2 && self.critic.law == CriticLaw::Irl {
            return Err(ControlError::Invalid {
                name: "critic.law",
                reason: "irl is a critic-only law: use it with kind = \"adp1\"",
            });
        }
        if let Gamma::Diag(v) = &self.critic.gamma {
            let l = match self.critic.basis {
                BasisKind::Gaussian15 => 15,
                BasisKind::QuadraticPerAxis => 9,
                BasisKind::QuadraticAll => 21,
            };
            if v.len() != l {
                return Err(ControlError::BadLength {
                    name: "critic.gamma",
                    got: v.len(),
                    expected: l,
                });
            }
        }
        Ok(())
    }
}

/// Outcome flag of one [`Controller::step`].
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, Serialize, Deserialize)]
pub enum StepStatus {
    /// Normal step.
    #[default]
    Ok,
    /// NaN/±inf in the measured state or the reference: output held, state untouched.
    HeldNonFiniteInput,
    /// `dt` non-finite, `≤ 0` or `> dt_max`: output held, state untouched.
    HeldBadDt,
    /// The computed output was non-finite/overflowing: output held, state untouched.
    HeldNonFiniteOutput,
}

impl StepStatus {
    /// `true` for [`StepStatus::Ok`].
    pub fn is_ok(self) -> bool {
        self == StepStatus::Ok
    }
}

/// Result and diagnostics of one step (m/s² for accelerations, ENU).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Output {
    /// Total virtual acceleration `u = u_d + u_e` (always finite).
    pub u: Vec3,
    /// Disturbance-rejection part (13).
    pub u_d: Vec3,
    /// Optimal-regulation part (25) (zero for DR).
    pub u_e: Vec3,
    /// Tracking error `[p − p_d; v − v_d]`.
    pub e: Vec6,
    /// ESO estimate δ̂ after this step's update.
    pub delta_hat: Vec6,
    /// `eᵀQe + u_eᵀRu_e` (the critic's cost rate, (15)).
    pub cost_e: f64,
    /// `eᵀQe + uᵀRu` (the paper's (46)).
    pub cost_u: f64,
    /// Step outcome.
    pub status: StepStatus,
    /// Whether the weight norm was clamped to `critic.weight_bound` in this step.
    pub weight_clamped: bool,
}

impl Output {
    fn neutral() -> Self {
        Self {
            u: Vec3::zeros(),
            u_d: Vec3::zeros(),
            u_e: Vec3::zeros(),
            e: Vec6::zeros(),
            delta_hat: Vec6::zeros(),
            cost_e: 0.0,
            cost_u: 0.0,
            status: StepStatus::Ok,
            weight_clamped: false,
        }
    }
}

/// The learned part of a step, shared by the learners: evaluate `u_e`, check `u = u_d + u_e` is
/// finite, then commit. `Err` leaves the learner untouched (so a failed step changes nothing).
/// `F`: use fused multiply-adds (only inside the AVX2 + FMA build of the step).
trait Learn {
    fn learn<const F: bool>(
        &mut self,
        e: &Vec6,
        u_d: &Vec3,
        dt: f64,
    ) -> Result<(Vec3, bool), StepStatus>;

    /// What the vehicle got beyond the DR law over the step just ended (`u_applied − u_d`);
    /// only the IRL law, which learns from measured intervals, reads it.
    #[inline(always)]
    fn note_applied(&mut self, _beyond: &Vec3) {}
}

impl Learn for IrlCritic {
    #[inline(always)]
    fn learn<const F: bool>(
        &mut self,
        e: &Vec6,
        u_d: &Vec3,
        dt: f64,
    ) -> Result<(Vec3, bool), StepStatus> {
        let u_e = self
            .evaluate(e, dt)
            .ok_or(StepStatus::HeldNonFiniteOutput)?;
        if !all_finite3(&(u_d + u_e)) {
            return Err(StepStatus::HeldNonFiniteOutput);
        }
        Ok(self.commit(e, dt))
    }

    #[inline(always)]
    fn note_applied(&mut self, beyond: &Vec3) {
        IrlCritic::note_applied(self, beyond);
    }
}

impl<B: Basis<L>, const L: usize> Learn for Critic<B, L> {
    #[inline(always)]
    fn learn<const F: bool>(
        &mut self,
        e: &Vec6,
        u_d: &Vec3,
        dt: f64,
    ) -> Result<(Vec3, bool), StepStatus> {
        // The critic's own fused form (its first pass over N overlaps the evaluation).
        Critic::learn::<F>(self, e, u_d, dt)
            .map(|(ev, clamped)| (ev.u_e, clamped))
            .ok_or(StepStatus::HeldNonFiniteOutput)
    }
}

impl<B: Basis<L>, const L: usize> Learn for ActorCritic<B, L> {
    #[inline(always)]
    fn learn<const F: bool>(
        &mut self,
        e: &Vec6,
        u_d: &Vec3,
        dt: f64,
    ) -> Result<(Vec3, bool), StepStatus> {
        let ev = self.evaluate(e).ok_or(StepStatus::HeldNonFiniteOutput)?;
        if !all_finite3(&(u_d + ev.u_e)) {
            return Err(StepStatus::HeldNonFiniteOutput);
        }
        Ok((ev.u_e, self.commit(&ev, dt)))
    }
}

// Inline variants on purpose: no heap, and the controller is built once and never moved in the
// hot loop (the largest variant is ~4.5 kB).
#[allow(clippy::large_enum_variant)]
#[derive(Clone, Debug)]
enum Learner {
    None,
    Adp1G(Critic<Gaussian15, 15>),
    Adp1Qp(Critic<QuadraticPerAxis, 9>),
    Adp1Qa(Critic<QuadraticAll, 21>),
    Adp2G(ActorCritic<Gaussian15, 15>),
    Adp2Qp(ActorCritic<QuadraticPerAxis, 9>),
    Adp2Qa(ActorCritic<QuadraticAll, 21>),
    Irl(IrlCritic),
}

macro_rules! each_learner {
    ($l:expr, $x:ident => $body:expr, none => $none:expr) => {
        match $l {
            Learner::None => $none,
            Learner::Adp1G($x) => $body,
            Learner::Adp1Qp($x) => $body,
            Learner::Adp1Qa($x) => $body,
            Learner::Adp2G($x) => $body,
            Learner::Adp2Qp($x) => $body,
            Learner::Adp2Qa($x) => $body,
            Learner::Irl($x) => $body,
        }
    };
}

/// The learner of the DR controller (`u_e = 0`).
struct NoLearner;

impl Learn for NoLearner {
    #[inline(always)]
    fn learn<const F: bool>(
        &mut self,
        _e: &Vec6,
        _u_d: &Vec3,
        _dt: f64,
    ) -> Result<(Vec3, bool), StepStatus> {
        Ok((Vec3::zeros(), false))
    }
}

/// The controller's state apart from the learner (disjoint borrows for [`step_with`]).
struct StepCtx<'a> {
    cfg: &'a ControllerConfig,
    eso: &'a mut Eso,
    u_applied: &'a mut Vec3,
    last: &'a mut Output,
    initialized: &'a mut bool,
    steps: &'a mut u64,
}

impl StepCtx<'_> {
    #[inline(always)]
    fn held(&self, status: StepStatus) -> Output {
        Output {
            status,
            weight_clamped: false,
            ..*self.last
        }
    }
}

/// [`step_with`] in the best build this CPU runs ([`step_best`]) when `best`, else the portable
/// one (`best = false` only in tests that compare the two).
#[inline(always)]
fn dispatch<T: Learn>(
    best: bool,
    ctx: StepCtx<'_>,
    l: &mut T,
    x: &MeasuredState,
    x_ctl: &MeasuredState,
    r: &RefSample,
    dt: f64,
) -> Output {
    if best {
        step_best(ctx, l, x, x_ctl, r, dt)
    } else {
        step_plain(ctx, l, x, x_ctl, r, dt)
    }
}

// `step_plain` and `step_best` deliberately repeat one signature: two compiled entry points
// (baseline; AVX2 + FMA via `multiversion`) to the one body, `step_with`.
/// [`step_with`] for the baseline target (kept out of line so [`Controller::step`] stays a
/// small dispatcher that inlines into the caller's loop).
#[inline(never)]
fn step_plain<T: Learn>(
    ctx: StepCtx<'_>,
    l: &mut T,
    x: &MeasuredState,
    x_ctl: &MeasuredState,
    r: &RefSample,
    dt: f64,
) -> Output {
    step_with::<false, T>(ctx, l, x, x_ctl, r, dt)
}

/// [`step_with`] compiled for AVX2 + FMA where the CPU has both, else portable (the
/// `multiversion` crate detects the CPU once and dispatches; the same code, only the encoding
/// differs, and the critic's kernels use fused multiply-adds in the FMA build).
#[multiversion(targets("x86_64+avx2+fma"))]
fn step_best<T: Learn>(
    ctx: StepCtx<'_>,
    l: &mut T,
    x: &MeasuredState,
    x_ctl: &MeasuredState,
    r: &RefSample,
    dt: f64,
) -> Output {
    const FMA: bool = selected_target!().supports_feature_str("fma");
    step_with::<FMA, T>(ctx, l, x, x_ctl, r, dt)
}

/// The body of [`Controller::step`] for one learner type (see the module docs for the order
/// and the invalid-input policy): the observer steps on the measurement `x`, the law on
/// `x_ctl` (the same state, or its prediction: [`Controller::step_split`]).
#[inline(always)]
fn step_with<const F: bool, T: Learn>(
    ctx: StepCtx<'_>,
    l: &mut T,
    x: &MeasuredState,
    x_ctl: &MeasuredState,
    r: &RefSample,
    dt: f64,
) -> Output {
    let cfg = ctx.cfg;
    if !(dt.is_finite() && dt > 0.0 && dt <= cfg.dt_max) {
        return ctx.held(StepStatus::HeldBadDt);
    }
    if !x.is_finite() || !x_ctl.is_finite() || !r.is_finite() {
        return ctx.held(StepStatus::HeldNonFiniteInput);
    }
    if !*ctx.initialized {
        ctx.eso.reset(x);
        *ctx.initialized = true;
    }
    // Inputs checked above; `u_applied` is finite by construction.
    let (xh, dh) = ctx.eso.propose_unchecked(x, ctx.u_applied, dt);
    let e = stack(&(x_ctl.p - r.p), &(x_ctl.v - r.v));
    let u_d = dr_law(cfg.reading, &cfg.kp, &cfg.kv, &e, &r.a, &dh);
    if !all_finite3(&u_d) {
        return ctx.held(StepStatus::HeldNonFiniteOutput);
    }
    l.note_applied(&(*ctx.u_applied - ctx.last.u_d));
    let (u_e, weight_clamped) = match l.learn::<F>(&e, &u_d, dt) {
        Ok(v) => v,
        Err(s) => return ctx.held(s),
    };
    ctx.eso.commit(x, xh, dh);
    let u = u_d + u_e;
    let q = &cfg.critic.q;
    let rr = &cfg.critic.r;
    let eqe = e.component_mul(q).dot(&e);
    let cost_e = eqe + u_e.component_mul(rr).dot(&u_e);
    let cost_u = eqe + u.component_mul(rr).dot(&u);
    *ctx.u_applied = u;
    // Field by field from the computed values: a whole-struct copy of the returned `Output`
    // reads back the bytes just written into the return slot (a store-forwarding stall).
    let last = &mut *ctx.last;
    last.u = u;
    last.u_d = u_d;
    last.u_e = u_e;
    last.e = e;
    last.delta_hat = dh;
    last.cost_e = cost_e;
    last.cost_u = cost_u;
    last.status = StepStatus::Ok;
    last.weight_clamped = weight_clamped;
    *ctx.steps += 1;
    Output {
        u,
        u_d,
        u_e,
        e,
        delta_hat: dh,
        cost_e,
        cost_u,
        status: StepStatus::Ok,
        weight_clamped,
    }
}

/// The composite controller. See the module docs for the step order and invalid-input policy.
#[derive(Clone, Debug)]
pub struct Controller {
    cfg: ControllerConfig,
    eso: Eso,
    learner: Learner,
    u_applied: Vec3,
    last: Output,
    initialized: bool,
    steps: u64,
    last_sigma: f64,
    /// Run [`Controller::step`] in the CPU's best build (`false` only in tests: portable).
    best: bool,
}

impl Controller {
    /// Validate `cfg` and build. The ESO is initialised from the first valid measurement
    /// (or call [`Controller::reset`]).
    pub fn new(cfg: &ControllerConfig) -> Result<Self, ControlError> {
        cfg.validate()?;
        let mut eso = Eso::new(cfg.w0, cfg.dt_max)?;
        eso.set_known_velocity(cfg.reading == DrReading::BacksteppingFull);
        let model =
            ErrorDynamics::from_model(cfg.critic.error_model, cfg.reading, &cfg.kp, &cfg.kv);
        let c = &cfg.critic;
        let learner = match (cfg.kind, c.basis) {
            (ControllerKind::Dr, _) => Learner::None,
            (ControllerKind::Adp1, _) if c.law == CriticLaw::Irl => {
                Learner::Irl(IrlCritic::new(&c.irl, &c.q, &c.r)?)
            }
            (ControllerKind::Adp1, BasisKind::Gaussian15) => Learner::Adp1G(Critic::new(c, model)?),
            (ControllerKind::Adp1, BasisKind::QuadraticPerAxis) => {
                Learner::Adp1Qp(Critic::new(c, model)?)
            }
            (ControllerKind::Adp1, BasisKind::QuadraticAll) => {
                Learner::Adp1Qa(Critic::new(c, model)?)
            }
            (ControllerKind::Adp2, BasisKind::Gaussian15) => {
                Learner::Adp2G(ActorCritic::new(&cfg.adp2, c, model)?)
            }
            (ControllerKind::Adp2, BasisKind::QuadraticPerAxis) => {
                Learner::Adp2Qp(ActorCritic::new(&cfg.adp2, c, model)?)
            }
            (ControllerKind::Adp2, BasisKind::QuadraticAll) => {
                Learner::Adp2Qa(ActorCritic::new(&cfg.adp2, c, model)?)
            }
        };
        Ok(Self {
            cfg: cfg.clone(),
            eso,
            learner,
            u_applied: Vec3::zeros(),
            last: Output::neutral(),
            initialized: false,
            steps: 0,
            last_sigma: 0.0,
            best: true,
        })
    }

    /// Fly on with `cfg` from this step: a new learner (its weights start at 0), and the
    /// observer with `cfg.w0` *keeping its estimates*, the input last applied and the held
    /// output, so the command does not jump (the stability guard's safer law). Errors as
    /// [`Controller::new`]; on an error nothing changes.
    pub fn switch_to(&mut self, cfg: &ControllerConfig) -> Result<(), ControlError> {
        let mut next = Controller::new(cfg)?;
        let mut eso = self.eso.clone();
        eso.set_bandwidth(cfg.w0)?;
        eso.set_known_velocity(cfg.reading == DrReading::BacksteppingFull);
        next.eso = eso;
        next.u_applied = self.u_applied;
        next.last = self.last;
        next.initialized = self.initialized;
        next.steps = self.steps;
        next.best = self.best;
        *self = next;
        Ok(())
    }

    /// `x̂(0) = x(0)`, `δ̂(0) = 0`, weights and filters to 0, applied input and held output to 0.
    pub fn reset(&mut self, x0: &MeasuredState) {
        self.eso.reset(x0);
        each_learner!(&mut self.learner, l => l.reset(), none => ());
        self.u_applied = Vec3::zeros();
        self.last = Output::neutral();
        self.initialized = x0.is_finite();
        self.steps = 0;
        self.last_sigma = 0.0;
    }

    /// One control step of length `dt` (s) at measurement `x` and reference sample `r`.
    #[inline]
    pub fn step(&mut self, x: &MeasuredState, r: &RefSample, dt: f64) -> Output {
        self.step_split(x, x, r, dt)
    }

    /// [`Self::step`] with the observer stepped on the measurement `x` and the law (error,
    /// `u_d`, `u_e`, learning) on `x_ctl`: a prediction of the state at the time the command
    /// takes effect, with `r` the reference then (`super::flight`'s delay compensation).
    /// `x_ctl = x` is [`Self::step`].
    #[inline]
    pub fn step_split(
        &mut self,
        x: &MeasuredState,
        x_ctl: &MeasuredState,
        r: &RefSample,
        dt: f64,
    ) -> Output {
        let Self {
            cfg,
            eso,
            learner,
            u_applied,
            last,
            initialized,
            steps,
            best,
            ..
        } = self;
        let ctx = StepCtx {
            cfg,
            eso,
            u_applied,
            last,
            initialized,
            steps,
        };
        // One monomorphised step per learner (a compact path each), each dispatched to its
        // AVX2 + FMA build when the CPU has it.
        let out = match learner {
            // `critic.learn = false`: the same controller with u_e held at 0 and no update.
            _ if !cfg.critic.learn => step_with::<false, _>(ctx, &mut NoLearner, x, x_ctl, r, dt),
            Learner::None => step_with::<false, _>(ctx, &mut NoLearner, x, x_ctl, r, dt),
            Learner::Adp1G(l) => dispatch(*best, ctx, l, x, x_ctl, r, dt),
            Learner::Adp1Qp(l) => dispatch(*best, ctx, l, x, x_ctl, r, dt),
            Learner::Adp1Qa(l) => dispatch(*best, ctx, l, x, x_ctl, r, dt),
            Learner::Adp2G(l) => dispatch(*best, ctx, l, x, x_ctl, r, dt),
            Learner::Adp2Qp(l) => dispatch(*best, ctx, l, x, x_ctl, r, dt),
            Learner::Adp2Qa(l) => dispatch(*best, ctx, l, x, x_ctl, r, dt),
            Learner::Irl(l) => step_with::<false, _>(ctx, l, x, x_ctl, r, dt),
        };
        let every = self.cfg.critic.sigma_every as u64;
        if out.status.is_ok() && every > 0 && self.steps.is_multiple_of(every) {
            self.last_sigma = self.sigma();
        }
        out
    }

    /// Override the input the ESO assumes was applied over the coming step (e.g. the
    /// acceleration actually achieved after allocation saturation, see
    /// [`super::acceleration_from`]). Non-finite values are ignored (returns `false`).
    pub fn record_applied(&mut self, u_applied: &Vec3) -> bool {
        if all_finite3(u_applied) {
            self.u_applied = *u_applied;
            true
        } else {
            false
        }
    }

    /// The input the ESO will assume for the next step.
    pub fn applied(&self) -> Vec3 {
        self.u_applied
    }

    /// Critic weights Ŵ (ADP1) or Ŵc (ADP2); empty for DR.
    pub fn weights(&self) -> &[f64] {
        match &self.learner {
            Learner::None => &[],
            Learner::Adp1G(c) => c.weights(),
            Learner::Adp1Qp(c) => c.weights(),
            Learner::Adp1Qa(c) => c.weights(),
            Learner::Adp2G(a) => a.critic_weights(),
            Learner::Adp2Qp(a) => a.critic_weights(),
            Learner::Adp2Qa(a) => a.critic_weights(),
            Learner::Irl(c) => c.weights(),
        }
    }

    /// Tell the learner the error jumped without the loop moving (an estimator reset, a held
    /// step, a gap): the IRL critic drops the interval in progress; the others ignore it.
    pub fn learner_break(&mut self) {
        if let Learner::Irl(c) = &mut self.learner {
            c.break_interval();
        }
    }

    /// Start the IRL critic from a snapshot of an earlier flight (after [`Self::reset`], which
    /// clears it). Errors as [`IrlCritic::load`]; `critic.law` must be `irl`.
    pub fn load_critic(&mut self, snap: &super::irl::IrlSnapshot) -> Result<(), ControlError> {
        match &mut self.learner {
            Learner::Irl(c) => c.load(snap),
            _ => Err(ControlError::Invalid {
                name: "critic.law",
                reason: "a critic snapshot loads into law = \"irl\" only",
            }),
        }
    }

    /// The IRL critic (`critic.law = "irl"`), for its P, gains, σ and counters.
    pub fn irl(&self) -> Option<&IrlCritic> {
        match &self.learner {
            Learner::Irl(c) => Some(c),
            _ => None,
        }
    }

    /// Actor weights Ŵa (ADP2 only).
    pub fn actor_weights(&self) -> Option<&[f64]> {
        match &self.learner {
            Learner::Adp2G(a) => Some(a.actor_weights()),
            Learner::Adp2Qp(a) => Some(a.actor_weights()),
            Learner::Adp2Qa(a) => Some(a.actor_weights()),
            _ => None,
        }
    }

    /// PE monitor `σ = λ_min(N)` computed now (ADP1: the critic's N (29); ADP2: its σ̄ filter,
    /// see [`super::actor_critic`]; DR: 0, no regressor). Not part of the hot step.
    pub fn sigma(&mut self) -> f64 {
        each_learner!(&mut self.learner, l => l.sigma(), none => 0.0)
    }

    /// σ as last computed by the periodic monitor (`critic.sigma_every > 0`), else 0.
    pub fn last_sigma(&self) -> f64 {
        self.last_sigma
    }

    /// `V(e) = Ŵᵀφ(e)` (ADP1) or `Ŵcᵀφ(e)` (ADP2); 0 for DR.
    pub fn value(&self, e: &Vec6) -> f64 {
        each_learner!(&self.learner, l => l.value(e), none => 0.0)
    }

    /// Number of weight-bound clamps since the last reset.
    pub fn clamp_count(&self) -> u64 {
        each_learner!(&self.learner, l => l.clamp_count(), none => 0)
    }

    /// Controller variant.
    pub fn kind(&self) -> ControllerKind {
        self.cfg.kind
    }

    /// The validated configuration.
    pub fn config(&self) -> &ControllerConfig {
        &self.cfg
    }

    /// The observer.
    pub fn eso(&self) -> &Eso {
        &self.eso
    }

    /// The last good output (what a held step returns).
    pub fn last_output(&self) -> &Output {
        &self.last
    }

    /// Number of successful steps since reset.
    pub fn steps(&self) -> u64 {
        self.steps
    }
}

#[cfg(test)]
mod tests;

#[cfg(test)]
mod dispatch_tests {
    use super::*;

    /// The portable build of the step and the AVX2 + FMA one (when this CPU has it) agree to
    /// round-off for every learner, and both hold on bad input.
    #[test]
    fn portable_and_dispatched_steps_agree() {
        let mut adp1_q = ControllerConfig::paper_adp1();
        adp1_q.critic.basis = BasisKind::QuadraticAll;
        for cfg in [
            ControllerConfig::paper_dr(),
            ControllerConfig::paper_adp1(),
            adp1_q,
            ControllerConfig::paper_adp2(),
        ] {
            let x0 = MeasuredState {
                p: Vec3::new(-5.0, 3.0, 2.0),
                v: Vec3::zeros(),
            };
            let mut fast = Controller::new(&cfg).unwrap();
            let mut plain = Controller::new(&cfg).unwrap();
            plain.best = false;
            fast.reset(&x0);
            plain.reset(&x0);
            let (mut xf, mut xp) = (x0, x0);
            let r = super::super::PaperTrajectory::default();
            for k in 0..3000 {
                let t = k as f64 * 1e-3;
                let rs = super::super::Reference::sample(&r, t);
                let (of, op) = if k % 997 == 5 {
                    let bad = MeasuredState {
                        p: Vec3::new(f64::NAN, 0.0, 0.0),
                        v: Vec3::zeros(),
                    };
                    (fast.step(&bad, &rs, 1e-3), plain.step(&bad, &rs, 1e-3))
                } else {
                    (fast.step(&xf, &rs, 1e-3), plain.step(&xp, &rs, 1e-3))
                };
                assert_eq!(of.status, op.status, "{:?} k={k}", cfg.kind);
                assert!(of.u.iter().all(|v| v.is_finite()));
                assert!(
                    (of.u - op.u).norm() <= 1e-9 * (1.0 + op.u.norm()),
                    "{:?} k={k}: {:?} vs {:?}",
                    cfg.kind,
                    of.u,
                    op.u
                );
                xf.v += of.u * 1e-3;
                xf.p += xf.v * 1e-3;
                xp.v += op.u * 1e-3;
                xp.p += xp.v * 1e-3;
            }
        }
    }
}
