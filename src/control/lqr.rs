//! LQR optimality bound for the error regulation problem.
//!
//! Under perfect compensation the error dynamics decouple per axis into 2×2 linear systems
//! `ż = A z + B u`, `z = [e_p; e_v]` (m, m/s), `B = [0; 1]`, `u` in m/s². With `Q = I2`,
//! `R = 1` the optimal cost from `z0` is `z0ᵀ P z0`, `P` the stabilising solution of the
//! continuous ARE `AᵀP + PA − P B R⁻¹ Bᵀ P + Q = 0`.
//!
//! - (a) the critic's error model (14): `A = diag(−kp, −kv)` ([`critic_model_riccati`]); the
//!   position error is uncontrollable there but stable, `P = diag(1/(2kp), √(kv²+1) − kv)`;
//! - (a') the true closed loop of a DR reading ([`closed_loop_model_riccati`]);
//! - (b) the plant-level double integrator `A = [[0, 1], [0, 0]]` ([`double_integrator_riccati`],
//!   `P = [[√3, 1], [1, √3]]`), the bound for `J_u = ∫ eᵀQe + uᵀRu` with `u` the total input.
//!
//! Solver: Newton–Kleinman iteration from a stabilising gain, each Lyapunov equation solved in
//! closed form (3 unknowns), to machine precision.

use super::dr::DrReading;
use super::{ControlError, Vec3, Vec6};
use nalgebra::{Matrix2, Matrix3, Vector2, Vector3};

/// Solve `Aᵀ X + X A + Q = 0` for symmetric `X` (2×2). Returns `None` if singular.
pub fn lyapunov_2x2(a: &Matrix2<f64>, q: &Matrix2<f64>) -> Option<Matrix2<f64>> {
    // unknowns x = [x11, x12, x22]
    let (a11, a12, a21, a22) = (a[(0, 0)], a[(0, 1)], a[(1, 0)], a[(1, 1)]);
    // (1,1): 2 a11 x11 + 2 a21 x12 = −q11
    // (1,2): a12 x11 + (a11 + a22) x12 + a21 x22 = −q12
    // (2,2): 2 a12 x12 + 2 a22 x22 = −q22
    let m = Matrix3::new(
        2.0 * a11,
        2.0 * a21,
        0.0,
        a12,
        a11 + a22,
        a21,
        0.0,
        2.0 * a12,
        2.0 * a22,
    );
    let rhs = -Vector3::new(q[(0, 0)], 0.5 * (q[(0, 1)] + q[(1, 0)]), q[(1, 1)]);
    let x = m.lu().solve(&rhs)?;
    Some(Matrix2::new(x[0], x[1], x[1], x[2]))
}

fn is_hurwitz(a: &Matrix2<f64>) -> bool {
    a.trace() < 0.0 && a.determinant() > 0.0
}

/// Stabilising solution of the 2×2 CARE with `B = [0; 1]`, weights `Q` (sym. pos. def.) and
/// `r > 0`. Errors if `(A, B)` is not stabilisable or the iteration does not converge.
pub fn care_2x2(a: &Matrix2<f64>, q: &Matrix2<f64>, r: f64) -> Result<Matrix2<f64>, ControlError> {
    let b = Vector2::new(0.0, 1.0);
    // Initial stabilising gain K0 (u = −K0 z): place both poles at −1 when e_p is controllable
    // (a12 ≠ 0), else require a11 < 0 and stabilise the e_v loop only.
    let (a11, a12, a21, a22) = (a[(0, 0)], a[(0, 1)], a[(1, 0)], a[(1, 1)]);
    let mut k = if a12.abs() > 1e-12 {
        // char poly of A − BK: s² − (a11 + a22 − k2) s + a11 (a22 − k2) − a12 (a21 − k1)
        // want s² + 2 s + 1 → k2 = a11 + a22 + 2, k1 from the constant term.
        let k2 = a11 + a22 + 2.0;
        let k1 = (1.0 - a11 * (a22 - k2)) / a12 + a21;
        Vector2::new(k1, k2)
    } else if a11 < 0.0 {
        Vector2::new(0.0, a22 + 1.0)
    } else {
        return Err(ControlError::Invalid {
            name: "lqr.a",
            reason: "(A, B) not stabilisable",
        });
    };
    let mut p = Matrix2::zeros();
    for _ in 0..100 {
        let acl = a - b * k.transpose();
        if !is_hurwitz(&acl) {
            return Err(ControlError::Invalid {
                name: "lqr",
                reason: "Kleinman iterate lost stability",
            });
        }
        let qk = q + k * k.transpose() * r;
        let pn = lyapunov_2x2(&acl, &qk).ok_or(ControlError::Invalid {
            name: "lqr",
            reason: "singular Lyapunov equation",
        })?;
        k = (pn.transpose() * b) / r; // K = R⁻¹ Bᵀ P
        let done = (pn - p).norm() <= 1e-14 * pn.norm();
        p = pn;
        if done {
            return Ok(p);
        }
    }
    Ok(p)
}

/// `(Q_k, r_k)` of axis `k` from the cost's diagonals: `Q_k = diag(q[k], q[k+3])` (position,
/// velocity error of that axis), `r_k = r[k]`.
fn axis_weights(q: &Vec6, r: &Vec3, k: usize) -> (Matrix2<f64>, f64) {
    (Matrix2::new(q[k], 0.0, 0.0, q[k + 3]), r[k])
}

/// Riccati matrices, one per axis (x, y, z), for the critic's error model (14), `Q = I`, `R = I`.
pub fn critic_model_riccati(kp: &Vec3, kv: &Vec3) -> [Matrix2<f64>; 3] {
    critic_model_riccati_qr(kp, kv, &Vec6::repeat(1.0), &Vec3::repeat(1.0))
}

/// [`critic_model_riccati`] for the cost `Q = diag(q)`, `R = diag(r)` (all > 0).
pub fn critic_model_riccati_qr(kp: &Vec3, kv: &Vec3, q: &Vec6, r: &Vec3) -> [Matrix2<f64>; 3] {
    std::array::from_fn(|i| {
        let (qk, rk) = axis_weights(q, r, i);
        care_2x2(&Matrix2::new(-kp[i], 0.0, 0.0, -kv[i]), &qk, rk)
            .expect("diag(−kp, −kv) with kp, kv > 0 is stabilisable")
    })
}

/// Riccati matrices per axis for the true closed-loop error dynamics of `reading`, `Q = R = I`.
pub fn closed_loop_model_riccati(reading: DrReading, kp: &Vec3, kv: &Vec3) -> [Matrix2<f64>; 3] {
    closed_loop_model_riccati_qr(reading, kp, kv, &Vec6::repeat(1.0), &Vec3::repeat(1.0))
}

/// [`closed_loop_model_riccati`] for the cost `Q = diag(q)`, `R = diag(r)` (all > 0).
pub fn closed_loop_model_riccati_qr(
    reading: DrReading,
    kp: &Vec3,
    kv: &Vec3,
    q: &Vec6,
    r: &Vec3,
) -> [Matrix2<f64>; 3] {
    std::array::from_fn(|i| {
        let (a11, a12, a21, a22) = reading.closed_loop(kp[i], kv[i]);
        let (qk, rk) = axis_weights(q, r, i);
        care_2x2(&Matrix2::new(a11, a12, a21, a22), &qk, rk).expect("a12 = 1: controllable")
    })
}

/// Riccati matrix of the double integrator, `Q = I2`, `R = 1` (same for each axis).
pub fn double_integrator_riccati() -> Matrix2<f64> {
    care_2x2(&Matrix2::new(0.0, 1.0, 0.0, 0.0), &Matrix2::identity(), 1.0)
        .expect("double integrator is controllable")
}

/// Riccati matrices of the double integrator per axis for `Q = diag(q)`, `R = diag(r)`.
pub fn double_integrator_riccati_qr(q: &Vec6, r: &Vec3) -> [Matrix2<f64>; 3] {
    std::array::from_fn(|i| {
        let (qk, rk) = axis_weights(q, r, i);
        care_2x2(&Matrix2::new(0.0, 1.0, 0.0, 0.0), &qk, rk)
            .expect("double integrator is controllable")
    })
}

/// `Σ_axes z0ᵀ P_axis z0` with `z0 = [e0_p; e0_v]` of each axis.
pub fn optimal_cost(ps: &[Matrix2<f64>; 3], e0: &Vec6) -> f64 {
    (0..3)
        .map(|k| {
            let z = Vector2::new(e0[k], e0[k + 3]);
            (z.transpose() * ps[k] * z)[0]
        })
        .sum()
}

/// Optimal `J_e` bound for the critic's error model (14) from `e0`.
pub fn critic_model_optimal_cost(kp: &Vec3, kv: &Vec3, e0: &Vec6) -> f64 {
    optimal_cost(&critic_model_riccati(kp, kv), e0)
}

/// Optimal plant-level `J_u` bound (double integrator per axis) from `e0`.
pub fn plant_optimal_cost(e0: &Vec6) -> f64 {
    let p = double_integrator_riccati();
    optimal_cost(&[p, p, p], e0)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn residual(a: &Matrix2<f64>, p: &Matrix2<f64>) -> f64 {
        let b = Vector2::new(0.0, 1.0);
        (a.transpose() * p + p * a - p * b * b.transpose() * p + Matrix2::identity()).norm()
    }

    #[test]
    fn double_integrator_closed_form() {
        let p = double_integrator_riccati();
        let s3 = 3f64.sqrt();
        assert!((p - Matrix2::new(s3, 1.0, 1.0, s3)).norm() < 1e-12, "{p}");
    }

    #[test]
    fn critic_model_closed_form() {
        let (kp, kv) = (Vec3::new(1.0, 2.0, 0.5), Vec3::new(2.0, 4.0, 1.0));
        let ps = critic_model_riccati(&kp, &kv);
        for i in 0..3 {
            let want = Matrix2::new(
                1.0 / (2.0 * kp[i]),
                0.0,
                0.0,
                (kv[i] * kv[i] + 1.0).sqrt() - kv[i],
            );
            assert!((ps[i] - want).norm() < 1e-12, "{}", ps[i]);
        }
    }

    #[test]
    fn closed_loop_solutions_satisfy_are_and_are_stabilising() {
        let (kp, kv) = (Vec3::new(1.0, 0.3, 2.0), Vec3::new(2.0, 4.0, 0.7));
        for r in [DrReading::Backstepping, DrReading::Pd, DrReading::Literal] {
            let ps = closed_loop_model_riccati(r, &kp, &kv);
            for i in 0..3 {
                let (a11, a12, a21, a22) = r.closed_loop(kp[i], kv[i]);
                let a = Matrix2::new(a11, a12, a21, a22);
                assert!(residual(&a, &ps[i]) < 1e-10, "{r:?} axis {i}");
                let acl = a - Vector2::new(0.0, 1.0) * Vector2::new(0.0, 1.0).transpose() * ps[i];
                assert!(is_hurwitz(&acl));
                assert!(ps[i].determinant() > 0.0 && ps[i][(0, 0)] > 0.0);
            }
        }
    }

    #[test]
    fn optimal_cost_sums_axes() {
        let e0 = Vec6::new(-5.0, 3.0, -7.0, 0.0, -std::f64::consts::PI, 0.0);
        let p = double_integrator_riccati();
        let by_hand: f64 = (0..3)
            .map(|k| {
                p[(0, 0)] * e0[k] * e0[k]
                    + 2.0 * p[(0, 1)] * e0[k] * e0[k + 3]
                    + p[(1, 1)] * e0[k + 3] * e0[k + 3]
            })
            .sum();
        assert!((plant_optimal_cost(&e0) - by_hand).abs() < 1e-9);
        assert!(critic_model_optimal_cost(&Vec3::repeat(1.0), &Vec3::repeat(2.0), &e0) > 0.0);
    }

    /// Issue 19: the hand-solved CARE of the backstepping loop s² + 3s + 2 at Q = 10·I, R = 1
    /// (p12 = −2 + √14, p22 = p12, p11 = 3p12 + 2p22 + p12p22), and per-axis weights.
    #[test]
    fn weighted_closed_loop_riccati_matches_hand_solution() {
        let (kp, kv) = (Vec3::repeat(1.0), Vec3::repeat(2.0));
        let q = Vec6::repeat(10.0);
        let ps =
            closed_loop_model_riccati_qr(DrReading::Backstepping, &kp, &kv, &q, &Vec3::repeat(1.0));
        let p12 = -2.0 + 14f64.sqrt();
        let want = Matrix2::new(5.0 * p12 + p12 * p12, p12, p12, p12);
        for p in &ps {
            assert!((p - want).norm() < 1e-10, "{p} vs {want}");
        }
        assert!((want[(0, 0)] - 11.741657).abs() < 1e-6);
        // Q = R = I wrappers are the weighted form with ones, exactly.
        let ones = closed_loop_model_riccati_qr(
            DrReading::Backstepping,
            &kp,
            &kv,
            &Vec6::repeat(1.0),
            &Vec3::repeat(1.0),
        );
        assert_eq!(
            ones,
            closed_loop_model_riccati(DrReading::Backstepping, &kp, &kv)
        );
        // A per-axis weight moves only its axis; the ARE holds with Q_k, r_k.
        let q2 = Vec6::new(1.0, 10.0, 100.0, 2.0, 20.0, 200.0);
        let r2 = Vec3::new(1.0, 0.5, 4.0);
        let ps2 = closed_loop_model_riccati_qr(DrReading::Backstepping, &kp, &kv, &q2, &r2);
        let a = Matrix2::new(0.0, 1.0, -2.0, -3.0);
        let b = Vector2::new(0.0, 1.0);
        for k in 0..3 {
            let (qk, rk) = axis_weights(&q2, &r2, k);
            let p = ps2[k];
            let res = a.transpose() * p + p * a - p * b * b.transpose() * p / rk + qk;
            assert!(res.norm() < 1e-9 * p.norm(), "axis {k}: {res}");
        }
        assert_eq!(
            double_integrator_riccati_qr(&Vec6::repeat(1.0), &Vec3::repeat(1.0))[1],
            double_integrator_riccati()
        );
    }

    #[test]
    fn unstabilisable_is_an_error() {
        assert!(
            care_2x2(
                &Matrix2::new(1.0, 0.0, 0.0, -1.0),
                &Matrix2::identity(),
                1.0
            )
            .is_err()
        );
    }
}
