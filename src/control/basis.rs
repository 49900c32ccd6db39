//! Critic regressors `φ(e) ∈ R^L` on the tracking error `e = [e_p; e_v] ∈ R⁶` (m, m/s) and the
//! products with their Jacobian `∇φ = ∂φ/∂e ∈ R^{L×6}` that (25)–(27) need.
//!
//! The hot path never forms `∇φ`: [`Basis::grad_t`] returns `∇φᵀ w` and [`Basis::grad_mul`]
//! returns `∇φ x`, both O(L). [`Basis::jacobian`] is the plain reference used by tests.

use super::{Vec6, dot_tree, sum_tree};
use nalgebra::{Matrix2, Matrix6, SMatrix, SVector};
use serde::{Deserialize, Serialize};

/// A regressor basis of `L` functions on `e ∈ R⁶`.
///
/// `L` is a const generic parameter (not an associated const) so that the critic's static
/// sizes `SVector<f64, L>` work on stable Rust.
pub trait Basis<const L: usize>: Clone + std::fmt::Debug + Default + Send + Sync + 'static {
    /// Per-`e` precomputed data shared by `phi`, `grad_t`, `grad_mul` within one step.
    type Eval: Copy + std::fmt::Debug;
    /// Storage of one column of the critic's `L × L` filter `N`: `L` rows padded with zeros to
    /// a whole number of 256-bit vectors ([`PaddedCol`]).
    type Col: Column;
    /// Whether the regressors are polynomial of degree 2 (the effective adaptation gain then
    /// grows like |e|⁴, see [`crate::control::critic`]).
    const QUADRATIC: bool;
    /// Short name for diagnostics.
    const NAME: &'static str;
    /// Precompute for `e`.
    fn eval(&self, e: &Vec6) -> Self::Eval;
    /// `φ(e)`.
    fn phi(&self, ev: &Self::Eval) -> SVector<f64, L>;
    /// `∇φ(e)ᵀ w ∈ R⁶` (the gradient of `V = wᵀφ`).
    fn grad_t(&self, ev: &Self::Eval, w: &SVector<f64, L>) -> Vec6;
    /// `∇φ(e) x ∈ R^L`.
    fn grad_mul(&self, ev: &Self::Eval, x: &Vec6) -> SVector<f64, L>;
    /// `∇φ(e)` in full (reference implementation, not for the hot path).
    fn jacobian(&self, e: &Vec6) -> SMatrix<f64, L, 6>;
}

/// One column of an `L × L` matrix padded to `P ≥ L` rows (a multiple of 4) and aligned to
/// 32 bytes, so that the critic's O(L²) passes run on whole 256-bit vectors: no scalar tail,
/// no load split across cache lines. Rows `L..P` stay zero.
#[derive(Clone, Copy, Debug, PartialEq)]
#[repr(C, align(32))]
pub struct PaddedCol<const P: usize>(pub [f64; P]);

impl<const P: usize> Default for PaddedCol<P> {
    fn default() -> Self {
        Self([0.0; P])
    }
}

/// A padded column's lanes (see [`PaddedCol`]).
pub trait Column: Copy + Default + std::fmt::Debug + PartialEq + Send + Sync + 'static {
    /// All `P` lanes, padding included.
    fn lanes(&self) -> &[f64];
    /// All `P` lanes, mutable.
    fn lanes_mut(&mut self) -> &mut [f64];
}

impl<const P: usize> Column for PaddedCol<P> {
    #[inline(always)]
    fn lanes(&self) -> &[f64] {
        &self.0
    }
    #[inline(always)]
    fn lanes_mut(&mut self) -> &mut [f64] {
        &mut self.0
    }
}

/// Which basis a critic uses (config-level choice).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum BasisKind {
    /// [`Gaussian15`], the paper's (44) (default).
    #[default]
    Gaussian15,
    /// [`QuadraticPerAxis`], L = 9.
    QuadraticPerAxis,
    /// [`QuadraticAll`], L = 21.
    QuadraticAll,
}

/// Number of Gaussians in the paper's critic (6-15-1 network, Fig. 2).
pub const GAUSS_L: usize = 15;
/// Gaussian width `b` of (44).
pub const GAUSS_WIDTH: f64 = 5.0;
/// Centre scalars `s_i`: 15 evenly spaced values from −5 to 5; `c_i = s_i·(1,…,1)`.
pub const GAUSS_S0: f64 = -5.0;
/// Spacing of the `s_i`.
pub const GAUSS_DS: f64 = 10.0 / 14.0;

/// The paper's (44): `φ_i = exp(−‖e − c_i‖²/b²)`, `b = 5`, `c_i = s_i·(1,…,1) ∈ R⁶`, `s_i` = 15
/// evenly spaced values in `[−5, 5]` (our reading of "centres evenly distributed over [−5, 5]").
///
/// Note: `∇φ(0) ≠ 0` (every centre but the middle one is off the origin), so a weight vector
/// that is not symmetric in `s` gives `u_e ≠ 0` at zero error: the basis itself biases `u_e`.
///
/// Fast path: `‖e − s_i 1‖² = ‖e‖² − 2 s_i Σe + 6 s_i²`, so `q_i = ln φ_i` is quadratic in `i`:
/// `q_i = q_0 + i D1 + i(i−1)/2 D2` with `D2 = −12 Δs²/b²` constant. Hence
/// `φ_i = e^{q_0} · R^i · T_i`, `R = e^{D1}`, `T_i = e^{D2 i(i−1)/2}` precomputed: two `exp`
/// calls per evaluation, the powers `R^i` by a depth-4 product tree (vectorisable, no long
/// dependency chain). Direct evaluation is used when an end value would be below `e^{−600}`
/// (far from every centre), so nothing over- or underflows. `∇φ_iᵀ x = −(2/b²) φ_i (eᵀx − s_i Σx)`.
#[derive(Clone, Copy, Debug)]
pub struct Gaussian15 {
    t: [f64; GAUSS_L],
}

impl Default for Gaussian15 {
    fn default() -> Self {
        let d2 = -12.0 * GAUSS_DS * GAUSS_DS / (GAUSS_WIDTH * GAUSS_WIDTH);
        Self {
            t: std::array::from_fn(|i| (d2 * (i * i.saturating_sub(1)) as f64 / 2.0).exp()),
        }
    }
}

/// The centre scalars `s_i`.
pub const GAUSS_S: [f64; GAUSS_L] = {
    let mut s = [0.0; GAUSS_L];
    let mut i = 0;
    while i < GAUSS_L {
        s[i] = GAUSS_S0 + GAUSS_DS * i as f64;
        i += 1;
    }
    s
};

/// Per-`e` data of [`Gaussian15`].
#[derive(Clone, Copy, Debug)]
pub struct GaussEval {
    e: Vec6,
    phi: [f64; GAUSS_L],
}

impl Gaussian15 {
    /// `s_i`.
    #[inline]
    pub fn s(i: usize) -> f64 {
        GAUSS_S[i]
    }

    /// Plain reference: 15 direct exponentials.
    pub fn phi_direct(e: &Vec6) -> SVector<f64, GAUSS_L> {
        SVector::<f64, GAUSS_L>::from_fn(|i, _| {
            let c = Vec6::repeat(Self::s(i));
            (-(e - c).norm_squared() / (GAUSS_WIDTH * GAUSS_WIDTH)).exp()
        })
    }

    /// Direct evaluation far from every centre (see [`Gaussian15`]).
    #[cold]
    #[inline(never)]
    fn phi_far(n2: f64, sum_e: f64) -> [f64; GAUSS_L] {
        let ib2 = 1.0 / (GAUSS_WIDTH * GAUSS_WIDTH);
        let q = |s: f64| -(n2 - 2.0 * s * sum_e + 6.0 * s * s) * ib2;
        std::array::from_fn(|i| q(GAUSS_S[i]).exp())
    }

    #[inline(always)]
    fn phi_fast(&self, n2: f64, sum_e: f64) -> [f64; GAUSS_L] {
        let ib2 = 1.0 / (GAUSS_WIDTH * GAUSS_WIDTH);
        let q = |s: f64| -(n2 - 2.0 * s * sum_e + 6.0 * s * s) * ib2;
        let q0 = q(GAUSS_S[0]);
        let q_last = q(GAUSS_S[GAUSS_L - 1]);
        let mut out = [0.0; GAUSS_L];
        if q0 < -600.0 || q_last < -600.0 {
            return Self::phi_far(n2, sum_e);
        }
        let d = GAUSS_DS;
        let d1 = (2.0 * d * sum_e - 6.0 * (2.0 * GAUSS_S0 * d + d * d)) * ib2;
        let r = d1.exp();
        let e0 = q0.exp();
        // powers R^0..R^15 by a product tree
        let mut pw = [1.0; 16];
        pw[1] = r;
        pw[2] = r * r;
        pw[3] = pw[2] * r;
        let r4 = pw[2] * pw[2];
        for i in 0..4 {
            pw[4 + i] = pw[i] * r4;
        }
        let r8 = r4 * r4;
        for i in 0..8 {
            pw[8 + i] = pw[i] * r8;
        }
        for i in 0..GAUSS_L {
            out[i] = e0 * self.t[i] * pw[i];
        }
        out
    }
}

impl Basis<GAUSS_L> for Gaussian15 {
    type Eval = GaussEval;
    type Col = PaddedCol<16>;
    const QUADRATIC: bool = false;
    const NAME: &'static str = "gaussian15";

    #[inline(always)]
    fn eval(&self, e: &Vec6) -> GaussEval {
        GaussEval {
            e: *e,
            phi: self.phi_fast(dot_tree(&e.data.0[0], &e.data.0[0]), sum_tree(&e.data.0[0])),
        }
    }

    #[inline(always)]
    fn phi(&self, ev: &GaussEval) -> SVector<f64, GAUSS_L> {
        SVector::from(ev.phi)
    }

    #[inline(always)]
    fn grad_t(&self, ev: &GaussEval, w: &SVector<f64, GAUSS_L>) -> Vec6 {
        // −(2/b²) Σ w_i φ_i (e − s_i 1) = −(2/b²) [A e − B 1], A = Σ w_i φ_i, B = Σ w_i φ_i s_i.
        let w = &w.data.0[0];
        let t: [f64; GAUSS_L] = std::array::from_fn(|i| w[i] * ev.phi[i]);
        let a = sum_tree(&t);
        let b = dot_tree(&t, &GAUSS_S);
        let k = -2.0 / (GAUSS_WIDTH * GAUSS_WIDTH);
        (ev.e * a - Vec6::repeat(b)) * k
    }

    #[inline(always)]
    fn grad_mul(&self, ev: &GaussEval, x: &Vec6) -> SVector<f64, GAUSS_L> {
        let k = -2.0 / (GAUSS_WIDTH * GAUSS_WIDTH);
        let ex = k * ev.e.dot(x);
        let sx = k * x.sum();
        let mut o = [0.0; GAUSS_L];
        for i in 0..GAUSS_L {
            o[i] = ev.phi[i] * (ex - GAUSS_S[i] * sx);
        }
        SVector::from(o)
    }

    fn jacobian(&self, e: &Vec6) -> SMatrix<f64, GAUSS_L, 6> {
        let phi = Self::phi_direct(e);
        let k = -2.0 / (GAUSS_WIDTH * GAUSS_WIDTH);
        SMatrix::<f64, GAUSS_L, 6>::from_fn(|i, j| k * phi[i] * (e[j] - Self::s(i)))
    }
}

/// Per-axis quadratic monomials: for axis k ∈ {x, y, z}, `[e_pk², e_pk e_vk, e_vk²]` (L = 9,
/// index `3k + {0,1,2}`). `V = Σ_k [e_pk e_vk] P_k [e_pk; e_vk]` with
/// `P_k = [[w_{3k}, w_{3k+1}/2], [w_{3k+1}/2, w_{3k+2}]]` (see [`QuadraticPerAxis::to_p`]).
#[derive(Clone, Copy, Debug, Default)]
pub struct QuadraticPerAxis;

impl QuadraticPerAxis {
    /// The per-axis P matrices represented by weights `w`.
    pub fn to_p(w: &SVector<f64, 9>) -> [Matrix2<f64>; 3] {
        std::array::from_fn(|k| {
            Matrix2::new(
                w[3 * k],
                w[3 * k + 1] / 2.0,
                w[3 * k + 1] / 2.0,
                w[3 * k + 2],
            )
        })
    }
    /// Weights representing the per-axis matrices `p` (inverse of [`Self::to_p`]).
    pub fn from_p(p: &[Matrix2<f64>; 3]) -> SVector<f64, 9> {
        SVector::<f64, 9>::from_fn(|i, _| {
            let (k, m) = (i / 3, i % 3);
            match m {
                0 => p[k][(0, 0)],
                1 => p[k][(0, 1)] + p[k][(1, 0)],
                _ => p[k][(1, 1)],
            }
        })
    }
}

impl Basis<9> for QuadraticPerAxis {
    type Eval = Vec6;
    type Col = PaddedCol<12>;
    const QUADRATIC: bool = true;
    const NAME: &'static str = "quadratic_per_axis";

    #[inline]
    fn eval(&self, e: &Vec6) -> Vec6 {
        *e
    }

    #[inline]
    fn phi(&self, e: &Vec6) -> SVector<f64, 9> {
        let mut o = SVector::<f64, 9>::zeros();
        for k in 0..3 {
            let (p, v) = (e[k], e[k + 3]);
            o[3 * k] = p * p;
            o[3 * k + 1] = p * v;
            o[3 * k + 2] = v * v;
        }
        o
    }

    #[inline]
    fn grad_t(&self, e: &Vec6, w: &SVector<f64, 9>) -> Vec6 {
        let mut g = Vec6::zeros();
        for k in 0..3 {
            let (p, v) = (e[k], e[k + 3]);
            g[k] = 2.0 * w[3 * k] * p + w[3 * k + 1] * v;
            g[k + 3] = w[3 * k + 1] * p + 2.0 * w[3 * k + 2] * v;
        }
        g
    }

    #[inline]
    fn grad_mul(&self, e: &Vec6, x: &Vec6) -> SVector<f64, 9> {
        let mut o = SVector::<f64, 9>::zeros();
        for k in 0..3 {
            let (p, v, xp, xv) = (e[k], e[k + 3], x[k], x[k + 3]);
            o[3 * k] = 2.0 * p * xp;
            o[3 * k + 1] = v * xp + p * xv;
            o[3 * k + 2] = 2.0 * v * xv;
        }
        o
    }

    fn jacobian(&self, e: &Vec6) -> SMatrix<f64, 9, 6> {
        let mut j = SMatrix::<f64, 9, 6>::zeros();
        for k in 0..3 {
            let (p, v) = (e[k], e[k + 3]);
            j[(3 * k, k)] = 2.0 * p;
            j[(3 * k + 1, k)] = v;
            j[(3 * k + 1, k + 3)] = p;
            j[(3 * k + 2, k + 3)] = 2.0 * v;
        }
        j
    }
}

/// All quadratic monomials `e_i e_j`, `0 ≤ i ≤ j < 6`, in row-major upper-triangle order
/// (L = 21). `V = eᵀ P e` with `P_ii = w_ii`, `P_ij = P_ji = w_ij / 2` (see [`QuadraticAll::to_p`]).
#[derive(Clone, Copy, Debug, Default)]
pub struct QuadraticAll;

/// `(i, j)` of monomial `m` of [`QuadraticAll`].
pub const QUAD_ALL_PAIRS: [(usize, usize); 21] = {
    let mut out = [(0, 0); 21];
    let mut m = 0;
    let mut i = 0;
    while i < 6 {
        let mut j = i;
        while j < 6 {
            out[m] = (i, j);
            m += 1;
            j += 1;
        }
        i += 1;
    }
    out
};

impl QuadraticAll {
    /// The symmetric 6×6 matrix represented by weights `w`.
    pub fn to_p(w: &SVector<f64, 21>) -> Matrix6<f64> {
        let mut p = Matrix6::zeros();
        for (m, &(i, j)) in QUAD_ALL_PAIRS.iter().enumerate() {
            if i == j {
                p[(i, i)] = w[m];
            } else {
                p[(i, j)] = w[m] / 2.0;
                p[(j, i)] = w[m] / 2.0;
            }
        }
        p
    }
}

impl Basis<21> for QuadraticAll {
    type Eval = Vec6;
    type Col = PaddedCol<24>;
    const QUADRATIC: bool = true;
    const NAME: &'static str = "quadratic_all";

    #[inline]
    fn eval(&self, e: &Vec6) -> Vec6 {
        *e
    }

    #[inline]
    fn phi(&self, e: &Vec6) -> SVector<f64, 21> {
        SVector::<f64, 21>::from_fn(|m, _| {
            let (i, j) = QUAD_ALL_PAIRS[m];
            e[i] * e[j]
        })
    }

    #[inline]
    fn grad_t(&self, e: &Vec6, w: &SVector<f64, 21>) -> Vec6 {
        let mut g = Vec6::zeros();
        for (m, &(i, j)) in QUAD_ALL_PAIRS.iter().enumerate() {
            g[i] += w[m] * e[j];
            g[j] += w[m] * e[i];
        }
        g
    }

    #[inline]
    fn grad_mul(&self, e: &Vec6, x: &Vec6) -> SVector<f64, 21> {
        SVector::<f64, 21>::from_fn(|m, _| {
            let (i, j) = QUAD_ALL_PAIRS[m];
            x[i] * e[j] + e[i] * x[j]
        })
    }

    fn jacobian(&self, e: &Vec6) -> SMatrix<f64, 21, 6> {
        let mut jm = SMatrix::<f64, 21, 6>::zeros();
        for (m, &(i, j)) in QUAD_ALL_PAIRS.iter().enumerate() {
            jm[(m, i)] += e[j];
            jm[(m, j)] += e[i];
        }
        jm
    }
}

#[cfg(test)]
mod tests {
    use super::super::testutil::lcg;
    use super::*;

    fn rand6(seed: &mut u64, scale: f64) -> Vec6 {
        Vec6::from_fn(|_, _| scale * lcg(seed))
    }

    fn rel(a: f64, b: f64) -> f64 {
        (a - b).abs() / (a.abs().max(b.abs()).max(1e-300))
    }

    #[test]
    fn gaussian_centres_span_minus5_to_5() {
        assert_eq!(Gaussian15::s(0), -5.0);
        assert!((Gaussian15::s(14) - 5.0).abs() < 1e-14);
        assert!((Gaussian15::s(7)).abs() < 1e-14);
    }

    /// The recurrence fast path matches 15 direct exponentials to 1e-9 relative, including
    /// errors far from the centres (fallback path) and tiny values.
    #[test]
    fn gaussian_fast_path_matches_direct() {
        let mut seed = 7;
        let g = Gaussian15::default();
        for scale in [1e-3, 0.5, 3.0, 10.0, 40.0, 120.0] {
            for _ in 0..200 {
                let e = rand6(&mut seed, scale);
                let fast = g.phi(&g.eval(&e));
                let slow = Gaussian15::phi_direct(&e);
                for i in 0..GAUSS_L {
                    if slow[i] > 1e-290 {
                        assert!(
                            rel(fast[i], slow[i]) < 1e-9,
                            "e={e:?} i={i}: {} vs {}",
                            fast[i],
                            slow[i]
                        );
                    } else {
                        assert!(fast[i] < 1e-280);
                    }
                }
            }
        }
    }

    fn check_products<B: Basis<L>, const L: usize>(b: &B, scale: f64) {
        let mut seed = 99;
        for _ in 0..200 {
            let e = rand6(&mut seed, scale);
            let x = rand6(&mut seed, 2.0);
            let w = SVector::<f64, L>::from_fn(|_, _| lcg(&mut seed));
            let j = b.jacobian(&e);
            let ev = b.eval(&e);
            let gt = b.grad_t(&ev, &w);
            let gt_ref = j.transpose() * w;
            let gm = b.grad_mul(&ev, &x);
            let gm_ref = j * x;
            let tol = 1e-9 * (1.0 + gt_ref.norm());
            assert!(
                (gt - gt_ref).norm() <= tol,
                "{}: {gt:?} vs {gt_ref:?}",
                B::NAME
            );
            assert!(
                (gm - gm_ref).norm() <= 1e-9 * (1.0 + gm_ref.norm()),
                "{}",
                B::NAME
            );
            // Jacobian against central finite differences of φ.
            let h = 1e-6 * scale.max(1.0);
            for k in 0..6 {
                let mut ep = e;
                let mut em = e;
                ep[k] += h;
                em[k] -= h;
                let fd = (b.phi(&b.eval(&ep)) - b.phi(&b.eval(&em))) / (2.0 * h);
                for i in 0..L {
                    assert!(
                        (fd[i] - j[(i, k)]).abs() < 1e-5 * (1.0 + j[(i, k)].abs()),
                        "{} i={i} k={k}",
                        B::NAME
                    );
                }
            }
        }
    }

    #[test]
    fn gradient_products_match_jacobian() {
        check_products(&Gaussian15::default(), 3.0);
        check_products(&QuadraticPerAxis, 2.0);
        check_products(&QuadraticAll, 2.0);
    }

    #[test]
    fn gaussian_gradient_at_zero_is_nonzero() {
        let g = Gaussian15::default();
        let j = g.jacobian(&Vec6::zeros());
        assert!(
            j.norm() > 0.1,
            "∇φ(0) must be non-zero for off-centre Gaussians"
        );
        // ...but a weight vector symmetric in s gives zero gradient of V at 0.
        let w = SVector::<f64, GAUSS_L>::from_fn(|i, _| 1.0 + (Gaussian15::s(i)).powi(2));
        assert!(g.grad_t(&g.eval(&Vec6::zeros()), &w).norm() < 1e-12);
    }

    #[test]
    fn quadratic_maps_to_p_consistently() {
        let mut seed = 3;
        for _ in 0..50 {
            let e = rand6(&mut seed, 1.0);
            let w9 = SVector::<f64, 9>::from_fn(|_, _| lcg(&mut seed));
            let ps = QuadraticPerAxis::to_p(&w9);
            let v: f64 = (0..3)
                .map(|k| {
                    let z = nalgebra::Vector2::new(e[k], e[k + 3]);
                    (z.transpose() * ps[k] * z)[0]
                })
                .sum();
            assert!((v - w9.dot(&QuadraticPerAxis.phi(&e))).abs() < 1e-12);
            assert!((QuadraticPerAxis::from_p(&ps) - w9).norm() < 1e-12);
            let w21 = SVector::<f64, 21>::from_fn(|_, _| lcg(&mut seed));
            let p = QuadraticAll::to_p(&w21);
            assert!(((e.transpose() * p * e)[0] - w21.dot(&QuadraticAll.phi(&e))).abs() < 1e-12);
        }
    }
}
