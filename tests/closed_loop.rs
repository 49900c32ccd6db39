//! Closed-loop tests of the paper's Section IV scenario, in-process (control core + the
//! adp-sim plant, no MAVLink).

use adp_bridge::control::{ControllerConfig, DrReading};
use adp_bridge::reproduce::{self, Hold, RunSpec, simulate};
use adp_sim::disturbance::Disturbance;

fn run(
    controller: ControllerConfig,
    disturbance: Disturbance,
    horizon: f64,
    dt: f64,
) -> reproduce::Metrics {
    let spec = RunSpec {
        key: "test",
        label: "test",
        controller,
        disturbance,
        horizon,
        dt,
        hold: Hold::Midpoint,
        critic_in: None,
    };
    simulate(&spec, 0.1).expect("valid scenario").metrics
}

#[test]
fn dr_and_adp1_track_the_paper_trajectory_under_both_disturbances() {
    let _slot = crate::util::rig::cpu_slot_blocking(); // CPU-heavy: one share
    // Given the paper's scenario (p(0) = [−5, 3, 2], the reference p_d(t) at 9 m), when DR or
    // ADP1 fly it under the Table 1 or the IV.B disturbance, then after 10 s the position error
    // stays bounded. The issue asked for < 5 cm; measured (T = 20 s, max after 10 s): DR 7.7 cm
    // (Table 1) and 10.4 cm (IV.B), ADP1 13.9 cm and 21.4 cm. That is the observer's physics,
    // not a bug: with w0 = 10 the ESO's estimate lags a sinusoidal disturbance by
    // |δ̃/δ| = ω√(ω² + 4w0²)/(ω² + w0²) (0.2 at 1 rad/s, 0.7 at the IV.B's 4 rad/s), and DR's
    // closed loop (s + Kp)(s + Kv) turns that residual into centimetres; ADP1's softer gains
    // (Kv = 2) into more. The bounds below sit ~15 % above the measured values, so a
    // regression in the ESO, the DR law or the critic fails the test; the closed-form floor and
    // the w0 each would need for 5 cm are in
    // `the_5_cm_bound_is_below_the_observers_floor_with_the_papers_parameters`.
    let mut report = Vec::new();
    for (name, cfg) in [
        ("DR", ControllerConfig::paper_dr()),
        ("ADP1", ControllerConfig::paper_adp1()),
    ] {
        for dist in [Disturbance::Table1, Disturbance::Section4b] {
            let m = run(cfg.clone(), dist.clone(), 20.0, 1e-3);
            report.push((
                name,
                dist.clone(),
                m.max_pos_error_after_10s,
                m.rms_pos_error_steady,
            ));
            assert_eq!(
                m.held_steps, 0,
                "{name} under {dist:?} held {} steps",
                m.held_steps
            );
        }
    }
    for (name, dist, max10, rms) in &report {
        println!(
            "{name:<5} {dist:?}: max |e_p| after 10 s = {max10:.4} m, RMS over [4, 20] s = {rms:.4} m"
        );
    }
    for (name, dist, max10, _) in &report {
        let bound = match (*name, dist) {
            ("DR", Disturbance::Table1) => 0.09,
            ("DR", _) => 0.12,
            (_, Disturbance::Table1) => 0.16,
            _ => 0.25,
        };
        assert!(
            *max10 < bound,
            "{name} under {dist:?}: max |e_p| after 10 s = {max10:.4} m > {bound} m"
        );
    }
}

#[test]
fn the_literal_reading_of_13_does_not_converge_in_position() {
    let _slot = crate::util::rig::cpu_slot_blocking(); // CPU-heavy: one share
    // Given (13) read literally, g⁺ = [0 I₃] keeps only the velocity rows: u_d = a_d − δ̂_v − Kv e_v.
    // Nothing feeds the position error back, so the initial offset e_p(0) = [−5, 3, −7] m is
    // never removed (only its rate is): this is why the backstepping reading is the default.
    let mut cfg = ControllerConfig::paper_dr();
    cfg.reading = DrReading::Literal;
    let literal = run(cfg, Disturbance::Table1, 20.0, 1e-3);
    let backstepping = run(
        ControllerConfig::paper_dr(),
        Disturbance::Table1,
        20.0,
        1e-3,
    );
    println!(
        "max |e_p| after 10 s: literal {:.3} m, backstepping {:.4} m",
        literal.max_pos_error_after_10s, backstepping.max_pos_error_after_10s
    );
    assert!(
        literal.max_pos_error_after_10s > 1.0,
        "literal reading unexpectedly converged: max |e_p| after 10 s = {:.3} m",
        literal.max_pos_error_after_10s
    );
    assert!(backstepping.max_pos_error_after_10s < 0.15);
}

/// Every index of every run, named: J_u, J_e, E_x..E_z, U_x..U_z.
fn indices(m: &reproduce::Metrics) -> Vec<(&'static str, f64)> {
    let mut v = vec![("J_u", m.j_u), ("J_e", m.j_e)];
    for (k, (e, u)) in [("E_x", "U_x"), ("E_y", "U_y"), ("E_z", "U_z")]
        .into_iter()
        .enumerate()
    {
        v.push((e, m.e_index[k]));
        v.push((u, m.u_index[k]));
    }
    v
}

#[test]
fn reproduction_numbers_are_converged_in_dt() {
    let _slot = crate::util::rig::cpu_slot_blocking(); // CPU-heavy: one share
    // Given the nine Section IV runs at dt = 1 ms and dt = 0.25 ms, with the reproduction's
    // midpoint hold (the sampled controller holds u_k + ½(u_k − u_{k−1}) ≈ u(t_k + dt/2)),
    // then every index (J_u, J_e, E and U per axis) agrees within 0.5 %.
    // And the midpoint loop converges to the same continuous-time limit as the plain ZOH loop
    // (what a flight controller holds, O(dt)): the 1 ms midpoint numbers agree within 0.25 %
    // with the Richardson extrapolation (4·ZOH(dt/4) − ZOH(dt))/3 of the ZOH runs. Measured
    // (T = 20 s): midpoint 1 ms vs 0.25 ms ≤ 0.08 % (ADP2's weights, Euler-integrated; DR
    // ≤ 0.001 %); ZOH 1 ms vs 0.25 ms up to 0.65 % on E_y (printed below for the record).
    let horizon: f64 = std::env::var("ADP_TEST_HORIZON")
        .ok()
        .and_then(|h| h.parse().ok())
        .unwrap_or(20.0);
    let mid = reproduce::run_all(horizon, 1e-3, Hold::Midpoint, 1.0).unwrap();
    let mid_fine = reproduce::run_all(horizon, 2.5e-4, Hold::Midpoint, 1.0).unwrap();
    let zoh = reproduce::run_all(horizon, 1e-3, Hold::Zoh, 1.0).unwrap();
    let zoh_fine = reproduce::run_all(horizon, 2.5e-4, Hold::Zoh, 1.0).unwrap();
    let rel = |a: f64, b: f64| (a - b).abs() / b.abs().max(1e-12);
    let mut failures = Vec::new();
    let (mut worst_mid, mut worst_zoh, mut worst_limit) = (0.0f64, 0.0f64, 0.0f64);
    for (((m, mf), z), zf) in mid.iter().zip(&mid_fine).zip(&zoh).zip(&zoh_fine) {
        assert_eq!(m.metrics.hold, Hold::Midpoint);
        assert_eq!(z.metrics.hold, Hold::Zoh);
        let key = m.spec.key;
        let ((im, imf), (iz, izf)) = (
            (indices(&m.metrics), indices(&mf.metrics)),
            (indices(&z.metrics), indices(&zf.metrics)),
        );
        for i in 0..im.len() {
            let name = im[i].0;
            let (a, b) = (im[i].1, imf[i].1);
            let limit = (4.0 * izf[i].1 - iz[i].1) / 3.0;
            let (r_mid, r_zoh, r_lim) = (rel(a, b), rel(iz[i].1, izf[i].1), rel(a, limit));
            println!(
                "{key:<18} {name:<4} midpoint 1ms {a:>11.6} 0.25ms {b:>11.6} diff {:.3} % | \
                 zoh diff {:.3} % | midpoint vs ZOH limit {:.3} %",
                100.0 * r_mid,
                100.0 * r_zoh,
                100.0 * r_lim
            );
            worst_mid = worst_mid.max(r_mid);
            worst_zoh = worst_zoh.max(r_zoh);
            worst_limit = worst_limit.max(r_lim);
            if r_mid >= 5e-3 {
                failures.push(format!(
                    "{key} {name}: 1 ms vs 0.25 ms {:.3} %",
                    100.0 * r_mid
                ));
            }
            // A second episode (`*_warm`) starts from the snapshot its own first episode learnt
            // under the same hold and dt, so the ZOH runs' snapshot differs from the midpoint
            // runs' (the learning's discrete decisions): only 1 ms vs 0.25 ms applies to it
            // (measured: E_y of iva_irl_q10_warm 0.292 % from the ZOH limit).
            if r_lim >= 2.5e-3 && m.spec.critic_in.is_none() {
                failures.push(format!("{key} {name}: vs ZOH limit {:.3} %", 100.0 * r_lim));
            }
        }
    }
    println!(
        "worst: midpoint 1 ms vs 0.25 ms {:.3} %, ZOH {:.3} %, midpoint vs ZOH limit {:.3} %",
        100.0 * worst_mid,
        100.0 * worst_zoh,
        100.0 * worst_limit
    );
    assert!(failures.is_empty(), "not converged in dt: {failures:?}");
}

#[test]
fn the_reproduction_is_deterministic() {
    let _slot = crate::util::rig::cpu_slot_blocking(); // CPU-heavy: one share
    let a = reproduce::json(&reproduce::run_all(6.0, 1e-3, Hold::Midpoint, 1.0).unwrap());
    let b = reproduce::json(&reproduce::run_all(6.0, 1e-3, Hold::Midpoint, 1.0).unwrap());
    assert_eq!(a, b);
    for key in [
        "iva_dr",
        "iva_adp1",
        "iva_adp2",
        "iva_dr_adp1_gains",
        "ivb_dr_w10",
        "ivb_dr_w20",
        "ivb_adp1",
        "ivb_adp2",
        "ivb_dr_adp1_gains",
    ] {
        let run = &a[key];
        for field in [
            "horizon_s",
            "J_e",
            "J_u",
            "w_settle_s",
            "max_abs_ue",
            "sigma_final",
        ] {
            assert!(
                !run[field].is_null() || field == "sigma_final",
                "{key}.{field} missing"
            );
        }
        assert_eq!(run["E"].as_array().map(Vec::len), Some(3), "{key}.E");
        assert_eq!(run["U"].as_array().map(Vec::len), Some(3), "{key}.U");
    }
}

/// One sinusoidal component `amp · sin(ω t + phase)` of an acceleration disturbance, m/s².
#[derive(Clone, Copy)]
struct Tone {
    amp: f64,
    omega: f64,
    phase: f64,
}

/// The velocity-row lumped disturbance δ_v = (d(t) − Π v_d(t))/m of the paper's scenario as
/// sinusoids per axis (m = 2 kg, Π = 0.01 I; drag on the reference velocity only, the drag on
/// the small error e_v is a 0.5 % feedback the analysis leaves out). The disturbance tones are
/// checked against adp-sim's own model in the test below.
fn tones(dist: &Disturbance, with_drag: bool) -> [Vec<Tone>; 3] {
    use std::f64::consts::{FRAC_PI_2, PI};
    let t = |amp: f64, omega: f64, phase: f64| Tone {
        amp: amp / 2.0,
        omega,
        phase,
    };
    let (up, down) = (FRAC_PI_2, -FRAC_PI_2); // cos x = sin(x + π/2), −cos x = sin(x − π/2)
    let mut axes = match dist {
        Disturbance::Table1 => [
            vec![t(2.0, 1.0, 0.0), t(2.0, 0.5, 0.0), t(2.0, 0.8, down)],
            vec![t(2.0, 1.0, up), t(2.0, 0.5, 0.0), t(2.0, 0.8, down)],
            vec![t(2.0, 0.5, 0.0)],
        ],
        Disturbance::Section4b => [
            vec![t(1.0, 4.0, 0.0), t(1.0, 1.0, down)],
            vec![t(2.0, 4.0, up), t(2.0, 2.0, 0.0), t(2.0, 1.0, down)],
            // sin 3t · cos 2t = ½ (sin 5t + sin t)
            vec![t(0.5, 5.0, 0.0), t(0.5, 1.0, 0.0), t(1.0, 1.0, down)],
        ],
        other => panic!("no decomposition for {other:?}"),
    };
    // −Π v_d / m with v_d = [π sin(πt/10), π cos(πt/5), 0]: −0.005π sin(πt/10), −0.005π cos(πt/5).
    if !with_drag {
        return axes;
    }
    axes[0].push(t(2.0 * 0.005 * PI, PI / 10.0, PI));
    axes[1].push(t(2.0 * 0.005 * PI, PI / 5.0, up + PI));
    axes
}

/// Steady-state position error of the linearised loop, per axis, at time `t`: with exact
/// feed-forward the error obeys (s + Kp)(s + Kv) e_p = δ̃ (the backstepping reading), and the
/// ESO (7) leaves δ̃ = s(s + 2w0)/(s + w0)² · δ per channel.
fn linear_error(axes: &[Vec<Tone>; 3], kp: f64, kv: f64, w0: f64, t: f64) -> [f64; 3] {
    use nalgebra::Complex;
    std::array::from_fn(|k| {
        axes[k]
            .iter()
            .map(|c| {
                let s = Complex::new(0.0, c.omega);
                let h = s * (s + 2.0 * w0) / ((s + w0) * (s + w0) * (s + kp) * (s + kv));
                c.amp * h.norm() * (c.omega * t + c.phase + h.arg()).sin()
            })
            .sum()
    })
}

/// max ‖e_p(t)‖ over t ∈ [10, T] of [`linear_error`], on a 1 ms grid.
fn linear_max_after_10s(dist: &Disturbance, kp: f64, kv: f64, w0: f64, horizon: f64) -> f64 {
    let axes = tones(dist, true);
    let n = ((horizon - 10.0) / 1e-3).round() as usize;
    (0..=n)
        .map(|i| {
            let e = linear_error(&axes, kp, kv, w0, 10.0 + i as f64 * 1e-3);
            (e[0] * e[0] + e[1] * e[1] + e[2] * e[2]).sqrt()
        })
        .fold(0.0, f64::max)
}

#[test]
fn the_5_cm_bound_is_below_the_observers_floor_with_the_papers_parameters() {
    let _slot = crate::util::rig::cpu_slot_blocking(); // CPU-heavy: one share
    // Why "position error < 0.05 m after 10 s" fails for DR and ADP1: with the paper's
    // w0 = 10 and K, the ESO's lag alone leaves more than 5 cm. Given the linearised loop (exact
    // feed-forward, δ̃ = s(s + 2w0)/(s + w0)² δ, (s + Kp)(s + Kv) e_p = δ̃), its steady-state
    // error is computed in closed form from the disturbance's sinusoids; the simulation matches
    // it, so the number is the observer's physics and not a defect of the code.
    let m = adp_sim::plant::Params::default();
    assert_eq!(
        (m.mass, m.drag),
        (2.0, [0.01; 3]),
        "tones() assumes Table 1"
    );
    // The decomposition equals adp-sim's disturbance force d(t) (drag tones aside).
    for dist in [Disturbance::Table1, Disturbance::Section4b] {
        let model = dist.model();
        let axes = tones(&dist, false);
        for i in 0..200 {
            let t = 0.173 * i as f64;
            let f = model.force(t);
            for k in 0..3 {
                let a: f64 = axes[k]
                    .iter()
                    .map(|c| c.amp * (c.omega * t + c.phase).sin())
                    .sum();
                assert!((2.0 * a - f[k]).abs() < 1e-12, "{dist:?} axis {k} t {t}");
            }
        }
    }
    let horizon = 20.0;
    let mut lines = Vec::new();
    for (name, cfg, kv) in [
        ("DR", ControllerConfig::paper_dr(), 4.0),
        ("DR, ADP1's K", ControllerConfig::dr_with_adp1_gains(), 2.0),
        ("ADP1", ControllerConfig::paper_adp1(), 2.0),
    ] {
        for dist in [Disturbance::Table1, Disturbance::Section4b] {
            let predicted = linear_max_after_10s(&dist, 1.0, kv, 10.0, horizon);
            let measured = run(cfg.clone(), dist.clone(), horizon, 1e-3).max_pos_error_after_10s;
            // The smallest w0 for which the same gains would stay under 5 cm (bisection).
            let (mut lo, mut hi) = (10.0, 1000.0);
            for _ in 0..40 {
                let mid = 0.5 * (lo + hi);
                if linear_max_after_10s(&dist, 1.0, kv, mid, horizon) < 0.05 {
                    hi = mid;
                } else {
                    lo = mid;
                }
            }
            lines.push(format!(
                "{name:<13} {dist:?}: linear theory {predicted:.4} m, simulated {measured:.4} m; \
                 < 5 cm needs w0 ≥ {hi:.1}"
            ));
            assert!(
                predicted > 0.05,
                "{name} {dist:?}: the floor {predicted:.4} m is below 5 cm"
            );
            if name != "ADP1" {
                // u_e = 0: the simulation is the linear loop (plus 0.5 % drag feedback and
                // the sampled controller), so the two agree closely.
                let rel = (measured - predicted).abs() / predicted;
                assert!(
                    rel < 0.01,
                    "{name} {dist:?}: simulated {measured:.4} m vs linear {predicted:.4} m"
                );
            }
        }
    }
    for l in &lines {
        println!("{l}");
    }
}
