//! End to end on loopback UDP: the bridge flies adp-sim (first-order attitude, Table 1
//! disturbance, from the ground at the origin) through the whole sequence.

use crate::util::fake as bridge_common;

use adp_bridge::app::demo::{demo_sim, fly_sim};
use adp_bridge::app::{EndAction, Outcome, RawConfig};
use adp_bridge::link::messages::Landed;
use bridge_common::temp_dir;
use std::time::Duration;

const SPEED: f64 = 4.0;

fn rt() -> tokio::runtime::Runtime {
    tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .unwrap()
}

#[test]
fn paper_trajectory_on_adp_sim_tracks_lands_and_disarms() {
    let _slot = crate::util::rig::flight_slot_blocking(); // a wall-clock flight
    let dir = temp_dir("e2e");
    let cfg = RawConfig::default(); // paper trajectory, z = 9 m, ADP1, land at the end
    let bound = cfg.controller.critic.weight_bound;
    let sim = demo_sim("first-order", "table1").unwrap();
    let run = rt()
        .block_on(async {
            tokio::time::timeout(
                Duration::from_secs(90),
                fly_sim(cfg, sim, SPEED, &dir, std::future::pending()),
            )
            .await
        })
        .expect("e2e flight timed out")
        .expect("e2e flight failed");
    let s = &run.summary;
    let m = &s.metrics;
    println!(
        "e2e: RMS {:.4} m, max {:.4} m over {} tracked steps; ∫cost {:.3}; max ‖W‖ {:.4}",
        m.rms(),
        m.max_err,
        m.track_steps,
        m.value_integral,
        m.max_weight_norm
    );
    assert_eq!(s.outcome, Outcome::Completed);
    assert!(m.track_steps > 1500, "tracked {} steps", m.track_steps);
    assert!(m.rms() < 0.15, "RMS position error {} m", m.rms());
    assert!(
        m.max_weight_norm <= bound * (1.0 + 1e-9),
        "critic weights bounded"
    );
    assert!(!s.armed_at_end, "disarmed at the end");
    assert_eq!(s.landed_at_end, Landed::OnGround);
    assert!(
        run.sim.final_landed && !run.sim.final_armed,
        "sim: landed and disarmed"
    );
    assert_eq!(run.sim.failsafes, 0);
    // The log has the required columns and every phase.
    let d = adp_bridge::offline::flightlog::read(&run.flight_log).unwrap();
    assert_eq!(d.len() as u64, s.log_rows);
    // Exactly the writer's columns (one list, `flightlog::header`), every critic weight in.
    let weights = d.weight_names().len();
    assert!(weights > 0);
    let want: Vec<String> = adp_bridge::offline::flightlog::header(weights)
        .split(',')
        .map(str::to_string)
        .collect();
    assert_eq!(d.names, want);
    for p in ["climb", "track", "hold", "land"] {
        assert!(d.phase.iter().any(|x| x == p), "phase {p} logged");
    }
    let z: Vec<f64> = d
        .col("z")
        .unwrap()
        .iter()
        .zip(&d.phase)
        .filter(|(_, p)| *p == "track")
        .map(|(z, _)| *z)
        .collect();
    assert!(z.iter().all(|z| (z - 9.0).abs() < 0.5), "tracked at 9 m");
    // The report draws from it.
    let files = adp_bridge::offline::report::run(&run.flight_log, &dir.join("plots")).unwrap();
    assert!(files.len() >= 7 && files.iter().all(|f| f.exists()));
    std::fs::remove_dir_all(dir).ok();
}

#[test]
fn ctrl_c_mid_flight_on_adp_sim_lands_and_exits_ok() {
    let _slot = crate::util::rig::flight_slot_blocking(); // a wall-clock flight
    let dir = temp_dir("e2e-ctrlc");
    let mut cfg = RawConfig::default();
    cfg.mission.on_shutdown = EndAction::Land;
    let sim = demo_sim("first-order", "table1").unwrap();
    // "Ctrl-C" 12 s (vehicle) into the run: climbing or tracking by then.
    let run = rt()
        .block_on(async {
            let shutdown = tokio::time::sleep(Duration::from_secs_f64(12.0 / SPEED));
            tokio::time::timeout(
                Duration::from_secs(60),
                fly_sim(cfg, sim, SPEED, &dir, shutdown),
            )
            .await
        })
        .expect("timed out")
        .expect("an interrupted flight is not an error");
    assert_eq!(run.summary.outcome, Outcome::Interrupted(EndAction::Land));
    assert!(run.summary.timeline.end_commanded.is_some());
    assert!(
        run.sim.final_mode.contains("LAND"),
        "sim landing, mode {}",
        run.sim.final_mode
    );
    let d = adp_bridge::offline::flightlog::read(&run.flight_log).unwrap();
    assert_eq!(d.len() as u64, run.summary.log_rows, "log complete");
    std::fs::remove_dir_all(dir).ok();
}
