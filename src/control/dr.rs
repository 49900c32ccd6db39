//! Disturbance-rejection law, the paper's eq. (13), for the quadrotor position loop (43) with
//! `g = [0; I3]`.
//!
//! As printed, (13) is `u_d = (gᵀg)⁻¹gᵀ[Ẋ_d − δ̂ − K e]`; with `g = [0; I3]` the generalised
//! inverse keeps only the velocity rows, so the position gain drops out and the position error is
//! not regulated ([`DrReading::Literal`]). The default is the backstepping reading of Remark 1:
//! with `K = diag(Kp, Kv)` (first and last three entries of the paper's K), the virtual velocity
//! `v_r = v_d − Kp e_p` and `u_d = v̇_r − δ̂_v − Kv (v − v_r)`, i.e.
//! `u_d = a_d − δ̂_v − Kp·Kv·e_p − (Kp + Kv)·e_v`, giving the closed loop (with exact
//! compensation) `ė_p = e_v`, `ė_v = −KpKv e_p − (Kp + Kv) e_v + u_e`.
//!
//! [`DrReading::BacksteppingFull`] is the same backstepping with the *position* rows of δ̂ used
//! too, as (13)'s `δ̂ ∈ R⁶` has them: the ESO is told the measured velocity in its position rows
//! (`ṗ = v + w`, see [`super::Eso::set_known_velocity`]), so `ŵ = δ̂_p` estimates what the
//! measured velocity does not explain of the measured position's rate (an estimator's
//! position/velocity inconsistency, a velocity bias), and the virtual velocity cancels it:
//! `v_r = v_d − Kp e_p − ŵ`, `u_d = v̇_r − δ̂_v − Kv (v − v_r)` with `v̇_r ≈ a_d − Kp (e_v + ŵ)`
//! (`ŵ` taken as slowly varying), i.e. `u_d = a_d − δ̂_v − Kp·Kv·e_p − (Kp + Kv)·(e_v + ŵ)`.
//! With `w = 0` it is [`DrReading::Backstepping`] (same closed loop); it is what the bridge
//! flies (a real autopilot's position and velocity estimates disagree by tenths of m/s for
//! seconds), the reproduction keeps the paper's [`DrReading::Backstepping`].
//!
//! Units: gains 1/s, `e` in m and m/s, `a_d`, `δ̂_v` and `u_d` in m/s², ENU.

use super::{Vec3, Vec6, bottom, top};
use serde::{Deserialize, Serialize};

/// Which reading of (13) is used. See the module docs.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DrReading {
    /// `u_d = a_d − δ̂_v − Kp·Kv·e_p − (Kp + Kv)·e_v` (Remark 1, default).
    #[default]
    Backstepping,
    /// `u_d = a_d − δ̂_v − Kp·Kv·e_p − (Kp + Kv)·(e_v + δ̂_p)`, the ESO's position rows
    /// estimating `ṗ − v` (see the module docs; what the bridge flies).
    BacksteppingFull,
    /// `u_d = a_d − δ̂_v − Kv e_v` (the printed (13) with `g⁺ = [0 I3]`; no position feedback).
    Literal,
    /// `u_d = a_d − δ̂_v − Kp e_p − Kv e_v` (plain PD).
    Pd,
}

impl DrReading {
    /// Closed-loop error dynamics per axis under exact compensation, as the 2×2 coefficients
    /// `(a11, a12, a21, a22)` of `ė_p = a11 e_p + a12 e_v`, `ė_v = a21 e_p + a22 e_v + u_e`.
    pub fn closed_loop(self, kp: f64, kv: f64) -> (f64, f64, f64, f64) {
        match self {
            DrReading::Backstepping | DrReading::BacksteppingFull => {
                (0.0, 1.0, -kp * kv, -(kp + kv))
            }
            DrReading::Literal => (0.0, 1.0, 0.0, -kv),
            DrReading::Pd => (0.0, 1.0, -kp, -kv),
        }
    }
}

/// The disturbance-rejection law (13) in the chosen reading. `e = [p − p_d; v − v_d]`,
/// `delta_hat = [δ̂_p; δ̂_v]` the ESO's estimate (only [`DrReading::BacksteppingFull`] uses the
/// position rows). Returns `u_d` (m/s², ENU).
#[inline(always)]
pub fn dr_law(
    reading: DrReading,
    kp: &Vec3,
    kv: &Vec3,
    e: &Vec6,
    a_d: &Vec3,
    delta_hat: &Vec6,
) -> Vec3 {
    let ep = top(e);
    let ev = bottom(e);
    let ff = a_d - bottom(delta_hat);
    match reading {
        DrReading::Backstepping => {
            ff - kp.component_mul(kv).component_mul(&ep) - (kp + kv).component_mul(&ev)
        }
        DrReading::BacksteppingFull => {
            ff - kp.component_mul(kv).component_mul(&ep)
                - (kp + kv).component_mul(&(ev + top(delta_hat)))
        }
        DrReading::Literal => ff - kv.component_mul(&ev),
        DrReading::Pd => ff - kp.component_mul(&ep) - kv.component_mul(&ev),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn readings_match_their_formulas() {
        let kp = Vec3::new(1.0, 2.0, 3.0);
        let kv = Vec3::new(4.0, 5.0, 6.0);
        let e = Vec6::new(0.1, -0.2, 0.3, -0.4, 0.5, -0.6);
        let a = Vec3::new(1.0, -1.0, 0.5);
        let d = Vec3::new(0.2, 0.3, -0.1);
        let w = Vec3::new(0.05, -0.1, 0.2);
        let dh = crate::control::stack(&w, &d);
        let b = dr_law(DrReading::Backstepping, &kp, &kv, &e, &a, &dh);
        let bf = dr_law(DrReading::BacksteppingFull, &kp, &kv, &e, &a, &dh);
        let l = dr_law(DrReading::Literal, &kp, &kv, &e, &a, &dh);
        let p = dr_law(DrReading::Pd, &kp, &kv, &e, &a, &dh);
        for i in 0..3 {
            let (ep, ev) = (e[i], e[i + 3]);
            let ff = a[i] - d[i];
            assert!((b[i] - (ff - kp[i] * kv[i] * ep - (kp[i] + kv[i]) * ev)).abs() < 1e-15);
            let full = ff - kp[i] * kv[i] * ep - (kp[i] + kv[i]) * (ev + w[i]);
            assert!((bf[i] - full).abs() < 1e-15);
            assert!((l[i] - (ff - kv[i] * ev)).abs() < 1e-15);
            assert!((p[i] - (ff - kp[i] * ep - kv[i] * ev)).abs() < 1e-15);
        }
    }

    /// Remark 1 derivation: u_d = v̇_r − δ̂_v − Kv (v − v_r) with v_r = v_d − Kp e_p, and
    /// v̇_r = a_d − Kp e_v.
    #[test]
    fn backstepping_equals_remark_1_construction() {
        let (kp, kv) = (Vec3::new(1.0, 1.5, 2.0), Vec3::new(2.0, 3.0, 4.0));
        let e = Vec6::new(0.3, -0.1, 0.2, 0.05, 0.4, -0.3);
        let (a, d) = (Vec3::new(0.1, 0.2, 0.3), Vec3::new(-0.5, 0.0, 0.5));
        let ep = top(&e);
        let ev = bottom(&e);
        let vr_dot = a - kp.component_mul(&ev);
        let v_minus_vr = ev + kp.component_mul(&ep);
        let want = vr_dot - d - kv.component_mul(&v_minus_vr);
        let dh = crate::control::stack(&Vec3::zeros(), &d);
        let got = dr_law(DrReading::Backstepping, &kp, &kv, &e, &a, &dh);
        assert!((want - got).norm() < 1e-14);
        // the full reading: v_r = v_d − Kp e_p − ŵ, ė_p ≈ e_v + ŵ
        let w = Vec3::new(0.2, -0.1, 0.05);
        let vr_dot = a - kp.component_mul(&(ev + w));
        let v_minus_vr = ev + kp.component_mul(&ep) + w;
        let want = vr_dot - d - kv.component_mul(&v_minus_vr);
        let dh = crate::control::stack(&w, &d);
        let got = dr_law(DrReading::BacksteppingFull, &kp, &kv, &e, &a, &dh);
        assert!((want - got).norm() < 1e-14);
    }

    #[test]
    fn closed_loop_coefficients_match_law() {
        // ė_v = u_d − a_d + δ̂_v (exact compensation, u_e = 0) must equal a21 e_p + a22 e_v.
        let (kp, kv) = (Vec3::new(1.2, 1.2, 1.2), Vec3::new(2.5, 2.5, 2.5));
        let e = Vec6::new(0.7, 0.0, 0.0, -0.3, 0.0, 0.0);
        for r in [
            DrReading::Backstepping,
            DrReading::BacksteppingFull,
            DrReading::Literal,
            DrReading::Pd,
        ] {
            let u = dr_law(r, &kp, &kv, &e, &Vec3::zeros(), &Vec6::zeros());
            let (_, _, a21, a22) = r.closed_loop(1.2, 2.5);
            assert!((u.x - (a21 * 0.7 + a22 * -0.3)).abs() < 1e-14, "{r:?}");
        }
    }
}
