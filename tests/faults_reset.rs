//! Estimator resets (issue 18 item 1) on adp-sim: mid-track, the position the vehicle reports
//! jumps (adp-sim's `estimator_resets`: the true state does not move), with ODOMETRY's
//! `reset_counter` incremented (PX4) or with LOCAL_POSITION_NED alone. The bridge must see each
//! reset, re-anchor, and fly on: no tilt-limited step after it, the commanded acceleration never
//! jumps by more than 3 m/s² between steps around it, the flight completes, lands and disarms,
//! and the *true* path (the sim's truth log) stays within 2 m of the plan (the logged plan
//! less the resets' offset: the plan in the true frame). On the px4 attitude model (PX4 SITL's
//! identified inner loop) and the first-order one.

use std::time::Duration;

use crate::util::fake::temp_dir;
use adp_bridge::app::demo::{demo_sim, fly_sim};
use adp_bridge::app::{EndAction, Outcome, RawConfig};
use adp_bridge::control::ResetSource;
use adp_bridge::link::messages::Landed;
use adp_sim::config::EstimatorReset;

const SPEED: f64 = 4.0;
/// Arming → climb (8 s) → track: the resets come 6 s and 14 s into the 24 s track.
const RESETS: [(f64, [f64; 3]); 2] = [(14.0, [3.0, 12.0, 0.0]), (22.0, [-3.0, -12.0, -1.0])];
const MAX_DU: f64 = 3.0;
const MAX_TRUE_ERR: f64 = 2.0;

fn rt() -> tokio::runtime::Runtime {
    tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .unwrap()
}

/// A truth-log CSV read back: time_boot_ms and the true position (ENU), by row.
fn read_truth(path: &std::path::Path) -> Vec<(u32, [f64; 3])> {
    let text = std::fs::read_to_string(path).expect("truth log");
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let col = |n: &str| header.iter().position(|h| *h == n).unwrap();
    let (t, x, y, z) = (col("time_boot_ms"), col("x"), col("y"), col("z"));
    lines
        .map(|l| {
            let c: Vec<&str> = l.split(',').collect();
            let f = |i: usize| c[i].parse::<f64>().unwrap();
            (c[t].parse().unwrap(), [f(x), f(y), f(z)])
        })
        .collect()
}

fn fly(attitude: &str, counter: bool) {
    let _slot = crate::util::rig::flight_slot_blocking(); // a wall-clock flight
    let dir = temp_dir(&format!("reset-{attitude}-{counter}"));
    let mut cfg = RawConfig::default(); // paper trajectory, ADP1, land at the end
    cfg.mission.duration_s = Some(24.0);
    cfg.mission.end = EndAction::Land;
    let mut sim = demo_sim(attitude, "table1").unwrap();
    sim.estimator_resets = RESETS
        .iter()
        .map(|&(after_arm_s, shift)| EstimatorReset {
            after_arm_s,
            shift,
            counter,
        })
        .collect();
    let run = rt()
        .block_on(async {
            tokio::time::timeout(
                Duration::from_secs(90),
                fly_sim(cfg, sim, SPEED, &dir, std::future::pending()),
            )
            .await
        })
        .expect("flight timed out")
        .unwrap_or_else(|e| panic!("{attitude} counter {counter}: flight failed: {e:#}"));
    let s = &run.summary;
    s.print();
    let what = format!("{attitude}, reset counter {counter}");
    assert_eq!(s.outcome, Outcome::Completed, "{what}");
    assert!(!s.armed_at_end, "{what}: disarmed at the end");
    assert_eq!(s.landed_at_end, Landed::OnGround, "{what}");
    assert!(
        run.sim.final_landed && !run.sim.final_armed,
        "{what}: sim landed and disarmed"
    );

    // Every reset seen once, with its delta and what said so.
    let seen = &s.metrics.resets;
    assert_eq!(seen.len(), RESETS.len(), "{what}: resets {seen:?}");
    for (e, (_, shift)) in seen.iter().zip(RESETS) {
        let d = e.reset.delta;
        let err = (d - adp_bridge::control::Vec3::from(shift)).norm();
        assert!(err < 0.15, "{what}: delta {d:?} vs {shift:?}");
        let want = if counter {
            ResetSource::Counter
        } else {
            ResetSource::Step
        };
        assert_eq!(e.reset.source, want, "{what}");
        assert!(e.plan_t.is_some(), "{what}: in flight");
    }

    // The log: the command around each reset, the tilt limit after it.
    let d = adp_bridge::offline::flightlog::read(&run.flight_log).unwrap();
    let t = d.col("time_s").unwrap();
    let vt = d.col("vehicle_time_ms").unwrap();
    let n = d.col("resets").unwrap();
    let uc = [
        d.col("uc_x").unwrap(),
        d.col("uc_y").unwrap(),
        d.col("uc_z").unwrap(),
    ];
    let tilt = d.col("tilt_limited").unwrap();
    let off = [
        d.col("reset_dx").unwrap(),
        d.col("reset_dy").unwrap(),
        d.col("reset_dz").unwrap(),
    ];
    let refp = [
        d.col("ref_x").unwrap(),
        d.col("ref_y").unwrap(),
        d.col("ref_z").unwrap(),
    ];
    let at: Vec<f64> = (1..d.len())
        .filter(|&i| n[i] > n[i - 1])
        .map(|i| t[i])
        .collect();
    assert_eq!(at.len(), RESETS.len(), "{what}: resets in the log");
    let sent = |i: usize| d.phase[i] == "track" && uc[0][i].is_finite();
    let mut worst_du: f64 = 0.0;
    let mut tilt_after = 0;
    for i in 1..d.len() {
        if !(sent(i) && sent(i - 1)) {
            continue;
        }
        let near = at.iter().any(|&r| t[i] >= r - 1.0 && t[i] <= r + 3.0);
        if near {
            let du = (0..3)
                .map(|k| (uc[k][i] - uc[k][i - 1]).powi(2))
                .sum::<f64>()
                .sqrt();
            worst_du = worst_du.max(du);
        }
        if at.iter().any(|&r| t[i] >= r && t[i] <= r + 5.0) && tilt[i] > 0.5 {
            tilt_after += 1;
        }
    }
    // The true path against the plan in the true frame (the logged plan less the offset).
    let truth = read_truth(&run.truth_log);
    let mut worst_true: f64 = 0.0;
    let mut compared = 0;
    let mut k = 0;
    for i in 0..d.len() {
        if d.phase[i] != "track" || !refp[0][i].is_finite() {
            continue;
        }
        let ms = vt[i] as u32;
        while k + 1 < truth.len() && truth[k + 1].0 <= ms {
            k += 1;
        }
        let (tm, p) = truth[k];
        if ms.abs_diff(tm) > 25 {
            continue;
        }
        let e = (0..3)
            .map(|j| (p[j] - (refp[j][i] - off[j][i])).powi(2))
            .sum::<f64>()
            .sqrt();
        worst_true = worst_true.max(e);
        compared += 1;
    }
    println!(
        "{what}: resets at {at:?} s; max |Δu_cmd| around them {worst_du:.2} m/s²; \
         tilt-limited steps within 5 s after them {tilt_after}; true path vs plan max \
         {worst_true:.2} m over {compared} rows; RMS (re-anchored) {:.3} m",
        s.metrics.rms()
    );
    assert!(
        compared > 500,
        "{what}: {compared} rows compared with the truth"
    );
    assert!(worst_du <= MAX_DU, "{what}: |Δu_cmd| {worst_du} m/s²");
    assert_eq!(tilt_after, 0, "{what}: tilt-limited steps after a reset");
    assert!(
        worst_true <= MAX_TRUE_ERR,
        "{what}: true path {worst_true} m off the plan"
    );
    std::fs::remove_dir_all(dir).ok();
}

#[test]
fn px4_model_with_reset_counter() {
    fly("px4", true);
}

#[test]
fn px4_model_without_reset_counter() {
    fly("px4", false);
}

#[test]
fn first_order_model_with_reset_counter() {
    fly("first-order", true);
}

#[test]
fn first_order_model_without_reset_counter() {
    fly("first-order", false);
}
