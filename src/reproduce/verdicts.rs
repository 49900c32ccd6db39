//! The paper's claims about Section IV, checked against what we measure, with a plain verdict.
//!
//! Each rule is fixed here, before any number is seen, and no parameter is tuned to move a
//! verdict. A claim is "reproduced" when the measured numbers satisfy the rule stated beside
//! it, "partly" when the direction holds but the stated magnitude does not, "not reproduced"
//! otherwise.

use super::closed_loop::{Metrics, RunResult};
use super::find;
use crate::control::Vec6;
use crate::control::lqr;
use std::fmt;

/// The paper's Table 2, (E_x, E_y, E_z) and (U_x, U_y, U_z), keyed by our run keys.
pub fn paper_table2(key: &str) -> Option<([f64; 3], [f64; 3])> {
    match key {
        "ivb_dr_w10" => Some(([0.0261, 0.0151, 0.0077], [192.45, 97.98, 29.12])),
        "ivb_dr_w20" => Some(([0.0144, 0.0088, 0.0044], [193.77, 98.99, 29.42])),
        "ivb_adp1" => Some(([0.0113, 0.0075, 0.0038], [119.99, 59.61, 15.80])),
        _ => None,
    }
}

/// A verdict.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Verdict {
    /// The measured numbers satisfy the claim's rule.
    Reproduced,
    /// The direction holds, the stated magnitude does not.
    Partly,
    /// The claim does not hold in our runs.
    NotReproduced,
}

impl fmt::Display for Verdict {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Verdict::Reproduced => "reproduced",
            Verdict::Partly => "partly reproduced",
            Verdict::NotReproduced => "NOT reproduced",
        })
    }
}

/// One checked claim.
#[derive(Clone, Debug, serde::Serialize)]
pub struct Claim {
    /// Short id.
    pub id: &'static str,
    /// The paper's claim, in its words where possible, and the rule we check.
    pub claim: String,
    /// What we measured.
    pub measured: String,
    /// The verdict.
    pub verdict: Verdict,
    /// Why, when it does not hold (or what explains it).
    pub why: String,
}

/// LQR optimal costs from a run's initial error (see [`crate::control::lqr`]).
#[derive(Clone, Copy, Debug)]
pub struct LqrBounds {
    /// Optimal ∫eᵀe + u_eᵀu_e for the critic's error model ė = −K e + g u_e (14).
    pub error_model: f64,
    /// Optimal ∫eᵀe + u_eᵀu_e for the true closed-loop error dynamics of the DR reading.
    pub closed_loop_model: f64,
    /// Optimal ∫eᵀe + ũᵀũ for the double integrator (ũ = u − a_d + δ_v: the feedback part of
    /// the total input under perfect compensation). The total J_u also pays the feed-forward
    /// and disturbance-cancellation effort, which no controller can avoid.
    pub plant: f64,
}

/// The LQR bounds for the run's gains, cost weights (`critic.q`, `critic.r`) and initial error.
pub fn lqr_bounds(r: &RunResult) -> LqrBounds {
    let c = &r.spec.controller;
    let (q, rr) = (&c.critic.q, &c.critic.r);
    let e0 = Vec6::from(r.metrics.e0);
    LqrBounds {
        error_model: lqr::optimal_cost(&lqr::critic_model_riccati_qr(&c.kp, &c.kv, q, rr), &e0),
        closed_loop_model: lqr::optimal_cost(
            &lqr::closed_loop_model_riccati_qr(c.reading, &c.kp, &c.kv, q, rr),
            &e0,
        ),
        plant: lqr::optimal_cost(&lqr::double_integrator_riccati_qr(q, rr), &e0),
    }
}

fn pct(x: f64) -> String {
    format!("{:.1} %", 100.0 * x)
}

fn all3(f: impl Fn(usize) -> bool) -> bool {
    (0..3).all(f)
}

/// J_u of the run `key` (the paper's value (46) along the run).
fn ju(runs: &[RunResult], key: &str) -> f64 {
    find(runs, key).metrics.j_u
}

/// The metrics of the run `key`.
fn metrics<'a>(runs: &'a [RunResult], key: &str) -> &'a Metrics {
    &find(runs, key).metrics
}

/// Every claim, checked, in report order (one function per claim, each with its rule).
pub fn claims(runs: &[RunResult]) -> Vec<Claim> {
    vec![
        value_25(runs),
        adp1_vs_adp2_value(runs),
        weights_2s(runs),
        adp1_faster_than_adp2(runs),
        pe_sigma(runs),
        table2_e(runs),
        table2_u(runs),
        bandwidth(runs),
        fig12_value(runs),
        critic_q10(runs),
    ]
}

/// Issue 19's must-show, beside the paper's critic: at Q = 10·I, R = I on IV.A (Table 1
/// disturbance), the IRL critic's learned P is within 5 % (relative Frobenius) of the Riccati P*
/// of the true closed-loop error dynamics on every axis, J_e is within 5 % of the LQR bound
/// z0ᵀP*z0, and σ = λ_min(N) > 0 at the last accepted update on every axis. All three:
/// reproduced; some: partly; none: not.
fn critic_q10(runs: &[RunResult]) -> Claim {
    let irl = find(runs, "iva_irl_q10");
    let (m, bound) = (&irl.metrics, lqr_bounds(irl).closed_loop_model);
    let i = m.irl.clone().unwrap_or_default();
    let p_ok = all3(|k| i.p_rel_err[k] <= 0.05);
    let j_ok = m.j_e <= 1.05 * bound;
    let s_ok = all3(|k| i.sigma_accepted[k] > 0.0);
    let (dr, adp1) = (metrics(runs, "iva_dr_q10"), find(runs, "iva_adp1_q10"));
    let warm = metrics(runs, "iva_irl_q10_warm");
    let verdict = match (p_ok, j_ok, s_ok) {
        (true, true, true) => Verdict::Reproduced,
        (false, false, false) => Verdict::NotReproduced,
        _ => Verdict::Partly,
    };
    let e = &i.p_rel_err;
    let t = &i.axis_converged_s;
    Claim {
        id: "critic_q10",
        claim: "issue 19: the IRL critic (critic.law = \"irl\") learns the optimum of the user's cost Q = 10·I, R = I on IV.A (rule: ‖P − P*‖_F/‖P*‖_F ≤ 5 % on every axis, P* the Riccati solution of the true closed-loop error dynamics; J_e ≤ 1.05 × the LQR bound; σ > 0 on every axis), beside the paper's ADP1 at the same cost".into(),
        measured: format!(
            "IRL: P error x {}, y {}, z {} (converged at {:.2}, {:.2}, {:.2} s); J_e {:.2} vs LQR bound {bound:.2} ({}), DR with the same gains {:.2} ({}); σ x {:.2e}, y {:.2e}, z {:.2e}; paper's ADP1 at Q = 10·I: J_e {:.2} ({}), σ(T) {}; a 2nd episode from the IRL run's snapshot: J_e {:.2} ({})",
            pct(e[0]),
            pct(e[1]),
            pct(e[2]),
            t[0],
            t[1],
            t[2],
            m.j_e,
            signed_pct(m.j_e / bound - 1.0),
            dr.j_e,
            signed_pct(dr.j_e / bound - 1.0),
            i.sigma_accepted[0],
            i.sigma_accepted[1],
            i.sigma_accepted[2],
            adp1.metrics.j_e,
            signed_pct(adp1.metrics.j_e / bound - 1.0),
            near_zero(adp1.metrics.sigma_final),
            warm.j_e,
            signed_pct(warm.j_e / bound - 1.0)
        ),
        verdict,
        why: "y starts at z0 = [3, −π], 1.3° off the slow eigenvector [1, −1] of s² + 3s + 2: its transient is nearly rank 1, so the PE guard (σ/(tr N/3) ≥ 1e-3) keeps the DR law on y until the 0.2 m/s² probe and the steady error lift σ; that error is driven by the observer's residual δ̃, which the identity θᵀw = −ρ does not see, and it biases P_y. x's error is the same bias on its transient; z, off A's eigenvectors, has neither problem".into(),
    }
}

/// `≈ 0` below 1e-12 in magnitude (round-off, which differs between the FMA and portable
/// builds), else the value.
fn near_zero(x: f64) -> String {
    if x.abs() < 1e-12 {
        "≈ 0 (|σ| < 1e-12)".into()
    } else {
        format!("= {x:.2e}")
    }
}

fn signed_pct(x: f64) -> String {
    format!("{:+.1} %", 100.0 * x)
}

/// Claim 1, IV.A: ADP1 lowers the value function by 25 % against DR (Figure 9), at least half
/// of it from the learning.
fn value_25(runs: &[RunResult]) -> Claim {
    let red = 1.0 - ju(runs, "iva_adp1") / ju(runs, "iva_dr");
    let abl = 1.0 - ju(runs, "iva_dr_adp1_gains") / ju(runs, "iva_dr");
    // The claim credits the learning ("online optimization ability"), so the number alone
    // is not enough: the learned part must account for at least half of the reduction
    // (measured against the same gains without u_e).
    let learning = red - abl;
    let verdict = if red <= 0.0 {
        Verdict::NotReproduced
    } else if (red - 0.25).abs() <= 0.10 && learning >= 0.5 * red {
        Verdict::Reproduced
    } else {
        Verdict::Partly
    };
    Claim {
        id: "value_25",
        claim: "IV.A, Fig. 9: ADP1 decreases the value function ∫eᵀQe+uᵀRu by 25 % against DR (rule: reduction within 25 ± 10 %, at least half of it from the learning, i.e. beyond DR with ADP1's gains and u_e = 0)".into(),
        measured: format!(
            "J_u DR {:.2}, ADP1 {:.2}: reduction {}; DR with ADP1's gains and no learning {:.2}: reduction {}",
            ju(runs, "iva_dr"),
            ju(runs, "iva_adp1"),
            pct(red),
            ju(runs, "iva_dr_adp1_gains"),
            pct(abl)
        ),
        verdict,
        why: format!(
            "the ablation shows how much comes from the softer gains alone (K = diag(1,1,1,2,2,2) vs DR's diag(1,1,1,4,4,4)): {} of DR's value is saved without any learning; the learning adds {}",
            pct(abl),
            pct(red - abl)
        ),
    }
}

/// Claim 2, IV.A: ADP1 slightly better than ADP2 in value (Figure 9).
fn adp1_vs_adp2_value(runs: &[RunResult]) -> Claim {
    let (a1, a2) = (ju(runs, "iva_adp1"), ju(runs, "iva_adp2"));
    Claim {
        id: "adp1_vs_adp2_value",
        claim: "IV.A, Fig. 9: ADP1's value is slightly better than ADP2's (rule: J_u(ADP1) < J_u(ADP2))".into(),
        measured: format!("J_u ADP1 {a1:.2}, ADP2 {a2:.2} ({} difference)", pct(a1 / a2 - 1.0)),
        verdict: if a1 < a2 { Verdict::Reproduced } else { Verdict::NotReproduced },
        why: String::new(),
    }
}

/// Claim 3, IV.A: ADP1's critic weights converge in 2 s (Figure 6), before ADP2's.
fn weights_2s(runs: &[RunResult]) -> Claim {
    let s = metrics(runs, "iva_adp1").w_settle_s;
    let s2 = metrics(runs, "iva_adp2").w_settle_s;
    Claim {
        id: "weights_2s",
        claim: "IV.A, Fig. 6: the proposed update drives ADP1's critic weights to convergence in 2 s; ADP2's lag (rule: ADP1 settles within 5 % by 2 s, and before ADP2)".into(),
        measured: format!("weight settling time (5 % band) ADP1 {s:.2} s, ADP2 {s2:.2} s"),
        verdict: if s <= 2.0 && s < s2 {
            Verdict::Reproduced
        } else if s < s2 {
            Verdict::Partly
        } else {
            Verdict::NotReproduced
        },
        why: "the finite-time argument (35) needs σ = λ_min(N) > 0 (PE); see the PE claim".into(),
    }
}

/// Claim 4, IV.A: ADP1's transient is faster than ADP2's (Figure 3).
fn adp1_faster_than_adp2(runs: &[RunResult]) -> Claim {
    let m = |k: &str| metrics(runs, k);
    let (a1, a2) = (m("iva_adp1").t10_s, m("iva_adp2").t10_s);
    Claim {
        id: "adp1_faster_than_adp2",
        claim: "IV.A, Fig. 3: ADP1's transient tracking is faster than ADP2's (rule: ‖e_p‖ first falls to 10 % of ‖e_p(0)‖ earlier for ADP1)".into(),
        measured: format!(
            "time to 10 % of the initial position error: ADP1 {a1:.3} s, ADP2 {a2:.3} s, DR {:.3} s",
            m("iva_dr").t10_s
        ),
        verdict: if a1 < a2 { Verdict::Reproduced } else { Verdict::NotReproduced },
        why: String::new(),
    }
}

/// Claim 5: PE can be checked online, σ > 0 (Remark 4, Theorem 1's assumption).
fn pe_sigma(runs: &[RunResult]) -> Claim {
    let s = metrics(runs, "iva_adp1").sigma_final;
    let smax = metrics(runs, "iva_adp1").sigma_max;
    Claim {
        id: "pe_sigma",
        claim: "Remark 4 / Theorem 1: PE holds, i.e. σ = λ_min(N) > 0, so the weights converge in finite time (rule: σ > 1e-6 at T)".into(),
        measured: format!("σ(T) = {s:.3e}, max_t σ = {smax:.3e} (ADP1, IV.A)"),
        verdict: if s > 1e-6 { Verdict::Reproduced } else { Verdict::NotReproduced },
        why: "ΦΦᵀ has rank 1 at each instant, and with centres on one line, c_i = s_i·(1,…,1), Φ_i = φ_i(e)·(α − β s_i) with φ_i ∝ exp(κ s_i − 6 s_i²/b²) for scalars α, β, κ of (e, ė): Φ stays in a family of numerical rank a few out of 15, so the filtered N never becomes positive definite; PE does not hold and Theorem 1's finite-time bound does not apply".into(),
    }
}

/// The metrics of IV.B's DR (w0 = 10), DR (w0 = 20) and ADP1 runs (Table 2's rows).
fn table2_runs(runs: &[RunResult]) -> (&Metrics, &Metrics, &Metrics) {
    (
        metrics(runs, "ivb_dr_w10"),
        metrics(runs, "ivb_dr_w20"),
        metrics(runs, "ivb_adp1"),
    )
}

/// Claim 6, IV.B, Table 2: ADP has the smallest steady tracking index E on every axis.
fn table2_e(runs: &[RunResult]) -> Claim {
    let (w10, w20, adp) = table2_runs(runs);
    let ok = all3(|k| adp.e_index[k] < w10.e_index[k].min(w20.e_index[k]));
    Claim {
        id: "table2_e",
        claim: "IV.B, Table 2: ADP has the smallest steady tracking index E on every axis (rule: E_k(ADP1) < E_k(DR w0=10), E_k(DR w0=20), k = x, y, z)".into(),
        measured: format!(
            "E ADP1 [{:.4}, {:.4}, {:.4}], DR10 [{:.4}, {:.4}, {:.4}], DR20 [{:.4}, {:.4}, {:.4}]",
            adp.e_index[0], adp.e_index[1], adp.e_index[2],
            w10.e_index[0], w10.e_index[1], w10.e_index[2],
            w20.e_index[0], w20.e_index[1], w20.e_index[2]
        ),
        verdict: if ok { Verdict::Reproduced } else { Verdict::NotReproduced },
        why: String::new(),
    }
}

/// Claim 7, IV.B, Table 2: ADP spends less control than DR on every axis, and less than the
/// same gains without u_e (else the saving is the gains', partly).
fn table2_u(runs: &[RunResult]) -> Claim {
    let (w10, w20, adp) = table2_runs(runs);
    let abl = metrics(runs, "ivb_dr_adp1_gains");
    let ok = all3(|k| adp.u_index[k] < w10.u_index[k].min(w20.u_index[k]));
    let red: Vec<String> = (0..3)
        .map(|k| pct(1.0 - adp.u_index[k] / w10.u_index[k]))
        .collect();
    // Credit to the learning: ADP1 must also spend less than the same gains without u_e on
    // every axis, else the saving is the gains' (partly).
    let learned = all3(|k| adp.u_index[k] < abl.u_index[k]);
    Claim {
        id: "table2_u",
        claim: "IV.B, Table 2: ADP spends less control, U ≈ 38–46 % below DR's on every axis (rule: lower on every axis than DR, and lower than the same gains without u_e, else partly)".into(),
        measured: format!(
            "U ADP1 [{:.2}, {:.2}, {:.2}], DR10 [{:.2}, {:.2}, {:.2}]: reduction x {}, y {}, z {} (paper 37.7 %, 39.2 %, 45.7 %)",
            adp.u_index[0], adp.u_index[1], adp.u_index[2],
            w10.u_index[0], w10.u_index[1], w10.u_index[2],
            red[0], red[1], red[2]
        ),
        verdict: match (ok, learned) {
            (true, true) => Verdict::Reproduced,
            (true, false) => Verdict::Partly,
            _ => Verdict::NotReproduced,
        },
        why: format!(
            "the ablation (DR with ADP1's gains, no learning) has U [{:.2}, {:.2}, {:.2}]: compare it with ADP1 to see what the learning itself changes",
            abl.u_index[0],
            abl.u_index[1],
            abl.u_index[2]
        ),
    }
}

/// Claim 8, IV.B, Figures 10–11, Table 2: a higher observer bandwidth lowers the tracking error
/// at about the same control effort.
fn bandwidth(runs: &[RunResult]) -> Claim {
    let (w10, w20, _) = table2_runs(runs);
    let e_ok = all3(|k| w20.e_index[k] < w10.e_index[k]);
    let u_close = all3(|k| (w20.u_index[k] / w10.u_index[k] - 1.0).abs() < 0.05);
    Claim {
        id: "bandwidth",
        claim: "IV.B, Figs. 10–11, Table 2: a higher observer bandwidth lowers the tracking error at about the same control effort (rule: E(w0=20) < E(w0=10) on every axis, U within 5 %)".into(),
        measured: format!(
            "E ratio w20/w10 [{:.2}, {:.2}, {:.2}], U ratio [{:.3}, {:.3}, {:.3}]",
            w20.e_index[0] / w10.e_index[0],
            w20.e_index[1] / w10.e_index[1],
            w20.e_index[2] / w10.e_index[2],
            w20.u_index[0] / w10.u_index[0],
            w20.u_index[1] / w10.u_index[1],
            w20.u_index[2] / w10.u_index[2]
        ),
        verdict: match (e_ok, u_close) {
            (true, true) => Verdict::Reproduced,
            (true, false) => Verdict::Partly,
            _ => Verdict::NotReproduced,
        },
        why: String::new(),
    }
}

/// Claim 9, IV.B, Figure 12: ADP1 has a lower value function than DR with either bandwidth, at
/// least half of the gap from the learning.
fn fig12_value(runs: &[RunResult]) -> Claim {
    let (a, d10, d20, abl) = (
        ju(runs, "ivb_adp1"),
        ju(runs, "ivb_dr_w10"),
        ju(runs, "ivb_dr_w20"),
        ju(runs, "ivb_dr_adp1_gains"),
    );
    Claim {
        id: "fig12_value",
        claim: "IV.B, Fig. 12: ADP1 has a lower value function than DR with either bandwidth (rule: J_u(ADP1) < J_u(DR w0=10), J_u(DR w0=20), at least half of the gap from the learning)".into(),
        measured: format!(
            "J_u ADP1 {a:.2}, DR10 {d10:.2}, DR20 {d20:.2}, DR with ADP1's gains {abl:.2}"
        ),
        verdict: if a >= d10.min(d20) {
            Verdict::NotReproduced
        } else if (d10.min(d20) - a) * 0.5 <= abl - a {
            Verdict::Reproduced
        } else {
            // Lower, but not because of the learning: the same gains without u_e do as well.
            Verdict::Partly
        },
        why: format!(
            "learning's own share: ADP1 vs the same gains without u_e: {}",
            pct(1.0 - a / abl)
        ),
    }
}

#[cfg(test)]
mod tests {
    use super::super::{Hold, scenarios, simulate};
    use super::*;

    /// Issue 19's must-show on IV.A at Q = 10·I, R = I (`iva_irl_q10`, the reproduction's own
    /// spec): what holds is asserted at the must-show's bounds — J_e within 5 % of the LQR bound
    /// (and below DR with the same gains), P within 5 % of the Riccati P* on x and z, σ > 0 on
    /// every axis, the probe off and |u_e| below its bound. **y does not meet 5 %** (measured
    /// 6.9 %: see `critic_q10`'s why); it is held to 10 % here so a regression still fails.
    #[test]
    fn irl_critic_learns_riccati_q10() {
        let specs = scenarios(20.0, 1e-3, Hold::Midpoint);
        let run = |key: &str| {
            let spec = specs.iter().find(|s| s.key == key).unwrap();
            simulate(spec, 0.01).unwrap()
        };
        let (irl, dr) = (run("iva_irl_q10"), run("iva_dr_q10"));
        // The second episode, from the first one's snapshot (as `run_all` builds it).
        let warm_spec = super::super::RunSpec {
            key: "iva_irl_q10_warm",
            critic_in: irl.metrics.irl.as_ref().map(|i| i.snapshot.clone()),
            ..irl.spec.clone()
        };
        let warm = simulate(&warm_spec, 0.01).unwrap();
        let bound = lqr_bounds(&irl).closed_loop_model;
        let m = &irl.metrics;
        let i = m.irl.as_ref().expect("an IRL run reports its learning");
        eprintln!("J_e {} (DR {}) bound {bound}; {i:?}", m.j_e, dr.metrics.j_e);
        assert!(
            (bound - 958.92).abs() < 0.01,
            "z0ᵀP*z0 at Q = 10·I: {bound}"
        );
        assert!(m.j_e <= 1.05 * bound, "J_e {} vs {bound}", m.j_e);
        assert!(m.j_e < dr.metrics.j_e);
        assert!(
            i.p_rel_err[0] <= 0.05 && i.p_rel_err[2] <= 0.05,
            "{:?}",
            i.p_rel_err
        );
        assert!(i.p_rel_err[1] <= 0.10, "{:?}", i.p_rel_err);
        assert!(
            i.sigma_accepted.iter().all(|&s| s > 0.0),
            "{:?}",
            i.sigma_accepted
        );
        assert!(i.axis_converged_s.iter().all(|t| t.is_finite()));
        assert!(i.stats.probe_off_s < 20.0 && i.stats.ue_clips == 0);
        // The residual guard stays quiet on an unchanged loop (x's residual 0.003 → 0.013,
        // under its 0.25 floor).
        assert_eq!(i.stats.fallbacks, 0, "{:?}", i.bellman_residual);
        // A second episode flies the learned policy from t = 0: nearer the bound than the
        // first, with nothing left to learn (every axis was loaded converged).
        eprintln!("2nd episode J_e {}", warm.metrics.j_e);
        assert!(warm.metrics.j_e < m.j_e && warm.metrics.j_e >= 0.99 * bound);
        assert_eq!(warm.metrics.irl.as_ref().unwrap().stats.updates, 0);
        assert!(m.max_abs_ue < 50.0 && m.held_steps == 0);
    }
}
