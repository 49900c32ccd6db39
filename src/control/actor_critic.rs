//! ADP2 baseline: synchronous actor–critic in the style of Vamvoudakis & Lewis (2010), the
//! paper's \[27\] (used through \[29\] in Section IV), on the same tracking error `e ∈ R⁶`, basis,
//! error model, `Q`, `R` as the critic-only ADP1 (see [`super::critic`]).
//!
//! - Actor (policy): `u_e = −½ R⁻¹ gᵀ ∇φ(e)ᵀ Ŵa` (m/s², ENU).
//! - `σ = ∇φ(e) · ė_model(e, u_e)` (for [`super::ErrorModel::Paper`], `ė = −Ke + g u_e`),
//!   `ψ = eᵀQe + u_eᵀRu_e`, `σ̄ = σ/(σᵀσ + 1)`, `m̄ = σ/(σᵀσ + 1)²`.
//! - Critic: normalised gradient descent on the Bellman residual `σᵀŴc + ψ`:
//!   `Ŵc' = −Γc m̄ (σᵀŴc + ψ)`.
//! - Actor law ([`ActorLaw::VamvoudakisLewis`], default):
//!   `Ŵa' = −Γa {(F2 Ŵa − F1 σ̄ᵀŴc) − ¼ D̄1 Ŵa m̄ᵀŴc}`, `D̄1 = ∇φ g R⁻¹ gᵀ ∇φᵀ`.
//!   **F1, F2**: VL leave them as design parameters (`F2 > 0` an L×L matrix, `F1` an L-vector).
//!   We take `F2 = f2 · I` and `F1 = f1 · (1, …, 1)ᵀ`, `f1 = f2 = 1` by default.
//!   [`ActorLaw::TrackCritic`] replaces the first bracket by `F2 (Ŵa − Ŵc)` (the actor is pulled
//!   toward the critic, the usual practical variant) for comparison.
//! - `Γc = γc I`, `Γa = γa I` (paper: both I). Forward Euler per step; `‖Ŵc‖`, `‖Ŵa‖` clamped to
//!   the critic config's `weight_bound`.
//! - `D̄1 Ŵa` is formed without matrices: `g R⁻¹ gᵀ ∇φᵀ Ŵa = [0; −2 u_e]`, so
//!   `D̄1 Ŵa = ∇φ [0; −2u_e]`.
//! - PE monitor: ADP2 has no N of its own; for a comparable diagnostic it keeps
//!   `N' = −cN + σ̄σ̄ᵀ` (c from the critic config) and reports `σ = λ_min(N)` on demand.

use super::basis::Basis;
use super::critic::{CriticConfig, ErrorDynamics};
use super::{ControlError, Vec3, Vec6, all_finite6, positive, stack};
use nalgebra::SVector;
use serde::{Deserialize, Serialize};

/// Which actor update is used (see module docs).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ActorLaw {
    /// The VL (2010) law with `F1 = f1·1`, `F2 = f2·I` (default).
    #[default]
    VamvoudakisLewis,
    /// `Ŵa' = −Γa {F2 (Ŵa − Ŵc) − ¼ D̄1 Ŵa m̄ᵀŴc}`.
    TrackCritic,
}

/// ADP2 learning parameters (basis, Q, R, error model and weight bound come from the critic
/// config).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ActorCriticConfig {
    /// Critic gain Γc = γc I (paper: 1).
    pub gamma_c: f64,
    /// Actor gain Γa = γa I (paper: 1).
    pub gamma_a: f64,
    /// `F1 = f1 · (1,…,1)ᵀ`.
    pub f1: f64,
    /// `F2 = f2 · I` (must be > 0).
    pub f2: f64,
    /// Actor update law.
    pub actor_law: ActorLaw,
}

impl Default for ActorCriticConfig {
    fn default() -> Self {
        Self {
            gamma_c: 1.0,
            gamma_a: 1.0,
            f1: 1.0,
            f2: 1.0,
            actor_law: ActorLaw::VamvoudakisLewis,
        }
    }
}

impl ActorCriticConfig {
    /// Field checks.
    pub fn validate(&self) -> Result<(), ControlError> {
        positive("adp2.gamma_c", self.gamma_c)?;
        positive("adp2.gamma_a", self.gamma_a)?;
        positive("adp2.f2", self.f2)?;
        if !self.f1.is_finite() {
            return Err(ControlError::OutOfRange {
                name: "adp2.f1",
                value: self.f1,
                reason: "must be finite",
            });
        }
        Ok(())
    }
}

/// Result of evaluating ADP2 at one error, before any state change.
#[derive(Clone, Copy, Debug)]
pub struct AcEval<const L: usize> {
    /// `u_e` (m/s²).
    pub u_e: Vec3,
    /// `ψ`.
    pub psi: f64,
    sigma: SVector<f64, L>,
    /// `∇φ [0; −2u_e] = D̄1 Ŵa`.
    d1wa: SVector<f64, L>,
}

/// The ADP2 actor–critic. See the module docs.
#[derive(Clone, Debug)]
pub struct ActorCritic<B: Basis<L>, const L: usize> {
    basis: B,
    model: ErrorDynamics,
    wc: SVector<f64, L>,
    wa: SVector<f64, L>,
    cfg: ActorCriticConfig,
    q: Vec6,
    r: Vec3,
    r_inv: Vec3,
    bound: f64,
    c: f64,
    /// PE monitor `N = pe_alpha · n_pe` (lazy decay, as in the critic).
    n_pe: [[f64; L]; L],
    pe_alpha: f64,
    sigma_cache: Option<f64>,
    clamp_count: u64,
    /// `(dt, e^{−c dt}, (1 − e^{−c dt})/c)` for the last step length (recomputed on change).
    decay: (f64, f64, f64),
}

impl<B: Basis<L>, const L: usize> ActorCritic<B, L> {
    /// Zero weights.
    pub fn new(
        cfg: &ActorCriticConfig,
        critic: &CriticConfig,
        model: ErrorDynamics,
    ) -> Result<Self, ControlError> {
        cfg.validate()?;
        critic.validate()?;
        Ok(Self {
            basis: B::default(),
            model,
            wc: SVector::zeros(),
            wa: SVector::zeros(),
            cfg: cfg.clone(),
            q: critic.q,
            r: critic.r,
            r_inv: critic.r.map(|x| 1.0 / x),
            bound: critic.weight_bound,
            c: critic.c,
            n_pe: [[0.0; L]; L],
            pe_alpha: 1.0,
            sigma_cache: Some(0.0),
            clamp_count: 0,
            decay: (f64::NAN, 1.0, 0.0),
        })
    }

    /// Zero weights and PE monitor.
    pub fn reset(&mut self) {
        self.wc = SVector::zeros();
        self.wa = SVector::zeros();
        self.n_pe = [[0.0; L]; L];
        self.pe_alpha = 1.0;
        self.sigma_cache = Some(0.0);
        self.clamp_count = 0;
    }

    /// Evaluate without changing state; `None` on non-finite input/results.
    #[inline(always)]
    pub fn evaluate(&self, e: &Vec6) -> Option<AcEval<L>> {
        if !all_finite6(e) {
            return None;
        }
        let ev = self.basis.eval(e);
        let ga = self.basis.grad_t(&ev, &self.wa);
        let u_e = Vec3::new(ga[3], ga[4], ga[5]).component_mul(&self.r_inv) * -0.5;
        let f = self.model.f(e, &u_e);
        let sigma = self.basis.grad_mul(&ev, &f);
        let d1wa = self
            .basis
            .grad_mul(&ev, &stack(&Vec3::zeros(), &(u_e * -2.0)));
        let psi = e.component_mul(&self.q).dot(e) + u_e.component_mul(&self.r).dot(&u_e);
        let ss = sigma.norm_squared();
        let ok = ss.is_finite()
            && ss < 1e150
            && psi.is_finite()
            && psi < 1e150
            && super::all_finite3(&u_e)
            && d1wa.iter().all(|x| x.is_finite());
        if !ok {
            return None;
        }
        Some(AcEval {
            u_e,
            psi,
            sigma,
            d1wa,
        })
    }

    /// Apply the critic and actor updates over `dt` (> 0, checked by the caller). Returns
    /// whether a weight vector was clamped.
    #[inline(always)]
    pub fn commit(&mut self, ev: &AcEval<L>, dt: f64) -> bool {
        let s = &ev.sigma;
        let den = s.norm_squared() + 1.0;
        let sbar = s / den;
        let mbar = s / (den * den);
        let resid = s.dot(&self.wc) + ev.psi;
        let mw = mbar.dot(&self.wc);
        let first = match self.cfg.actor_law {
            ActorLaw::VamvoudakisLewis => {
                self.wa * self.cfg.f2 - SVector::<f64, L>::repeat(self.cfg.f1 * sbar.dot(&self.wc))
            }
            ActorLaw::TrackCritic => (self.wa - self.wc) * self.cfg.f2,
        };
        let dwa = (first - ev.d1wa * (0.25 * mw)) * (-self.cfg.gamma_a * dt);
        let dwc = mbar * (-self.cfg.gamma_c * dt * resid);
        self.wc += dwc;
        self.wa += dwa;
        // PE monitor N' = −cN + σ̄σ̄ᵀ (exact decay, applied lazily through pe_alpha).
        if dt != self.decay.0 {
            self.decay = (dt, (-self.c * dt).exp(), -(-self.c * dt).exp_m1() / self.c);
        }
        let (_, a, b) = self.decay;
        self.pe_alpha *= a;
        let cb = b / self.pe_alpha;
        let sb = &sbar.data.0[0];
        for j in 0..L {
            let cj = cb * sb[j];
            let col = &mut self.n_pe[j];
            for i in 0..L {
                col[i] += cj * sb[i];
            }
        }
        if self.pe_alpha < 1e-100 {
            for col in self.n_pe.iter_mut() {
                for x in col.iter_mut() {
                    *x *= self.pe_alpha;
                }
            }
            self.pe_alpha = 1.0;
        }
        self.sigma_cache = None;
        let mut clamped = false;
        for w in [&mut self.wc, &mut self.wa] {
            let n = w.norm();
            if n > self.bound {
                *w *= self.bound / n;
                clamped = true;
            }
        }
        if clamped {
            self.clamp_count += 1;
        }
        clamped
    }

    /// Evaluate and commit; `None` (state untouched) on non-finite input or bad `dt`.
    pub fn step(&mut self, e: &Vec6, dt: f64) -> Option<(Vec3, f64, bool)> {
        if !(dt.is_finite() && dt > 0.0) {
            return None;
        }
        let ev = self.evaluate(e)?;
        let cl = self.commit(&ev, dt);
        Some((ev.u_e, ev.psi, cl))
    }

    /// Critic weights Ŵc.
    pub fn critic_weights(&self) -> &[f64] {
        self.wc.as_slice()
    }

    /// Actor weights Ŵa.
    pub fn actor_weights(&self) -> &[f64] {
        self.wa.as_slice()
    }

    /// `V(e) = Ŵcᵀφ(e)`.
    pub fn value(&self, e: &Vec6) -> f64 {
        self.wc.dot(&self.basis.phi(&self.basis.eval(e)))
    }

    /// `λ_min` of the PE monitor filter (see module docs).
    pub fn sigma(&mut self) -> f64 {
        if let Some(s) = self.sigma_cache {
            return s;
        }
        let m = nalgebra::DMatrix::from_fn(L, L, |i, j| self.pe_alpha * self.n_pe[j][i]);
        let s = nalgebra::SymmetricEigen::new(m).eigenvalues.min();
        self.sigma_cache = Some(s);
        s
    }

    /// Number of clamped updates since reset.
    pub fn clamp_count(&self) -> u64 {
        self.clamp_count
    }
}

#[cfg(test)]
mod tests {
    use super::super::basis::{Gaussian15, QuadraticPerAxis};
    use super::super::testutil::lcg;
    use super::super::{BasisKind, lqr};
    use super::*;
    use nalgebra::SMatrix;

    /// One step against the formulas written out with dense matrices.
    #[test]
    fn step_matches_dense_formulas() {
        let crit = CriticConfig::default();
        let (kp, kv) = (Vec3::repeat(1.0), Vec3::repeat(2.0));
        let model = ErrorDynamics::paper(&kp, &kv);
        let cfg = ActorCriticConfig {
            f1: 0.7,
            f2: 1.3,
            ..Default::default()
        };
        let mut ac = ActorCritic::<Gaussian15, 15>::new(&cfg, &crit, model).unwrap();
        let mut seed = 11;
        let wc = SVector::<f64, 15>::from_fn(|_, _| lcg(&mut seed));
        let wa = SVector::<f64, 15>::from_fn(|_, _| lcg(&mut seed));
        ac.wc = wc;
        ac.wa = wa;
        let e = Vec6::new(0.5, -1.0, 2.0, 0.3, -0.2, 0.1);
        let dt = 0.001;
        let (u, psi, _) = ac.step(&e, dt).unwrap();
        let j = Gaussian15::default().jacobian(&e);
        let mut g = SMatrix::<f64, 6, 3>::zeros();
        g.fixed_view_mut::<3, 3>(3, 0)
            .copy_from(&nalgebra::Matrix3::identity());
        let u_ref = -(g.transpose() * j.transpose() * wa) * 0.5;
        assert!((u - u_ref).norm() < 1e-12);
        let sigma = j * model.f(&e, &u_ref);
        assert!((psi - (e.norm_squared() + u_ref.norm_squared())).abs() < 1e-12);
        let den = sigma.norm_squared() + 1.0;
        let (sbar, mbar) = (sigma / den, sigma / (den * den));
        let d1 = j * g * g.transpose() * j.transpose();
        let wc_new = wc - mbar * (dt * (sigma.dot(&wc) + psi));
        let wa_new = wa
            - ((wa * 1.3 - SVector::<f64, 15>::repeat(0.7) * sbar.dot(&wc))
                - d1 * wa * (0.25 * mbar.dot(&wc)))
                * dt;
        assert!(
            (SVector::<f64, 15>::from_column_slice(ac.critic_weights()) - wc_new).norm() < 1e-12
        );
        assert!(
            (SVector::<f64, 15>::from_column_slice(ac.actor_weights()) - wa_new).norm() < 1e-12
        );
        // PE monitor after one step from zero: N = (1 − e^{−c dt})/c · σ̄σ̄ᵀ (c = 1).
        let b = 1.0 - (-dt).exp();
        let want = sbar * sbar.transpose() * b;
        let got = SMatrix::<f64, 15, 15>::from_fn(|i, j| ac.pe_alpha * ac.n_pe[j][i]);
        assert!((got - want).norm() < 1e-12 * (1.0 + want.norm()));
    }

    /// With a quadratic basis and rich excitation the critic's Bellman-residual descent finds
    /// the Riccati matrix of the policy-consistent problem (TrackCritic keeps the actor with it).
    #[test]
    fn track_critic_variant_learns_lqr_on_linear_model() {
        let crit = CriticConfig {
            basis: BasisKind::QuadraticPerAxis,
            ..Default::default()
        };
        let (kp, kv) = (Vec3::repeat(1.0), Vec3::repeat(2.0));
        let model = ErrorDynamics::paper(&kp, &kv);
        let cfg = ActorCriticConfig {
            gamma_c: 20.0,
            gamma_a: 5.0,
            actor_law: ActorLaw::TrackCritic,
            ..Default::default()
        };
        let mut ac = ActorCritic::<QuadraticPerAxis, 9>::new(&cfg, &crit, model).unwrap();
        let mut seed = 4;
        let dt = 0.002;
        let mut e = Vec6::zeros();
        for k in 0..(120.0 / dt) as usize {
            if k % 250 == 0 {
                e = Vec6::from_fn(|_, _| 2.0 * lcg(&mut seed));
            }
            let (u, _, _) = ac.step(&e, dt).unwrap();
            e += model.f(&e, &u) * dt;
        }
        let learned =
            QuadraticPerAxis::to_p(&SVector::<f64, 9>::from_column_slice(ac.critic_weights()));
        let ric = lqr::critic_model_riccati(&kp, &kv);
        for k in 0..3 {
            let rel = (learned[k] - ric[k]).norm() / ric[k].norm();
            assert!(rel < 0.05, "axis {k}: {} vs {} ({rel})", learned[k], ric[k]);
        }
        assert!(ac.sigma() > 0.0);
    }

    #[test]
    fn non_finite_and_bad_config() {
        let crit = CriticConfig::default();
        let model = ErrorDynamics::paper(&Vec3::repeat(1.0), &Vec3::repeat(2.0));
        let mut ac =
            ActorCritic::<Gaussian15, 15>::new(&ActorCriticConfig::default(), &crit, model)
                .unwrap();
        assert!(ac.step(&Vec6::repeat(f64::NAN), 0.001).is_none());
        assert!(ac.step(&Vec6::zeros(), 0.0).is_none());
        for bad in [
            ActorCriticConfig {
                gamma_c: 0.0,
                ..Default::default()
            },
            ActorCriticConfig {
                gamma_a: -1.0,
                ..Default::default()
            },
            ActorCriticConfig {
                f2: 0.0,
                ..Default::default()
            },
            ActorCriticConfig {
                f1: f64::NAN,
                ..Default::default()
            },
        ] {
            assert!(ActorCritic::<Gaussian15, 15>::new(&bad, &crit, model).is_err());
        }
    }
}
