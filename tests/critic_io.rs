//! `--critic-in` / `--critic-out` (issue 19, item 3): a flight saves the IRL critic it flew, a
//! second flight starts from it (and a resume within a flight starts from it again); a write
//! that fails loses neither the flight log nor the summary; a critic that never flew is not
//! saved. Against the fake vehicle on tokio's paused clock (no share of the flight budget);
//! `serve`'s two missions on adp-sim (wall clock: a flight's share). The refusals before
//! anything is sent: `bridge_cli::critic_io_refusals_exit_before_anything_reaches_the_vehicle`.

use crate::util::fake as bridge_common;

use std::path::Path;

use adp_bridge::app::critic_file::{AtEnd, Save};
use adp_bridge::app::{Outcome, RawConfig};
use adp_bridge::control::{BasisKind, CriticLaw, IrlSnapshot};
use bridge_common::*;

/// A hover with the IRL critic, long enough for it to learn (and converge on some axis).
fn irl_config(dir: &Path, name: &str) -> RawConfig {
    let mut c = quick_config(5.0);
    c.controller.critic.law = CriticLaw::Irl;
    c.controller.critic.basis = BasisKind::QuadraticPerAxis;
    c.mission.duration_s = Some(12.0);
    c.log = Some(dir.join(format!("{name}.csv")));
    c
}

/// The critic weights of the first flown row of the flight log at `path` (`w0..w8`: the
/// per-axis P in `QuadraticPerAxis`'s layout `[p11, 2 p12, p22]`).
fn first_flown_weights(path: &Path) -> [f64; 9] {
    let log = adp_bridge::offline::flightlog::read(path).unwrap();
    let w0 = log.col("w0").unwrap();
    let row = w0
        .iter()
        .position(|w| w.is_finite())
        .unwrap_or_else(|| panic!("{}: no flown row", path.display()));
    std::array::from_fn(|i| log.col(&format!("w{i}")).unwrap()[row])
}

/// `P` per axis in the weights' layout.
fn weights_of(s: &IrlSnapshot) -> [f64; 9] {
    std::array::from_fn(|i| {
        let p = s.p[i / 3];
        [p[0], 2.0 * p[1], p[2]][i % 3]
    })
}

fn read_snapshot(path: &Path) -> IrlSnapshot {
    let text = std::fs::read_to_string(path).unwrap();
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("{}: {e}\n{text}", path.display()))
}

fn flew(at_end: &AtEnd) -> &IrlSnapshot {
    match at_end {
        AtEnd::Flew { snapshot, .. } => snapshot,
        other => panic!("the critic did not fly: {other:?}"),
    }
}

#[test]
fn critic_io_a_second_flight_starts_where_the_first_ended() {
    let dir = temp_dir("critic-io-chain");
    let (c1, c2) = (dir.join("c1.json"), dir.join("c2.json"));
    // First flight: cold, saved.
    let mut cfg = irl_config(&dir, "f1");
    cfg.critic_out = Some(c1.clone());
    let (r, _) = rt().block_on(fly_fake(cfg, FakeOpts::default(), None));
    let s1 = r.expect("first flight");
    assert_eq!(s1.outcome, Outcome::Completed);
    assert_eq!(s1.critic.save, Save::Written);
    assert!(s1.critic.loaded.is_none());
    let line = s1.critic.line().unwrap();
    println!("first flight: {line}");
    assert!(
        line.contains("started cold") && line.ends_with(&format!("saved to {}", c1.display())),
        "{line}"
    );
    let end1 = flew(&s1.critic.at_end).clone();
    let saved = read_snapshot(&c1);
    assert_eq!(saved.format, "adp-bridge-irl/2");
    assert_eq!(saved.converged, end1.converged);
    for k in 0..3 {
        for j in 0..3 {
            let (a, b) = (saved.p[k][j], end1.p[k][j]);
            assert!(
                (a - b).abs() <= 1e-12 * b.abs(),
                "P[{k}][{j}]: file {a}, flight {b}"
            );
        }
    }
    let learnt: Vec<usize> = (0..3).filter(|&k| saved.p[k][0] > 0.0).collect();
    assert!(
        !learnt.is_empty(),
        "the first flight learnt nothing: {line}"
    );
    assert!(
        saved.converged.iter().any(|c| *c),
        "no axis converged in the first flight: {line}"
    );
    // It started cold: its first step flew P = 0.
    assert_eq!(first_flown_weights(&dir.join("f1.csv")), [0.0; 9]);

    // Second flight: from the first one's snapshot.
    let mut cfg = irl_config(&dir, "f2");
    cfg.critic_in = Some(c1.clone());
    cfg.critic_out = Some(c2.clone());
    let (r, _) = rt().block_on(fly_fake(cfg, FakeOpts::default(), None));
    let s2 = r.expect("second flight");
    assert_eq!(s2.outcome, Outcome::Completed);
    let loaded = s2.critic.loaded.as_ref().expect("loaded");
    assert_eq!(loaded.path, c1);
    assert_eq!(
        loaded.snapshot, saved,
        "the snapshot loaded is the one saved"
    );
    let line = s2.critic.line().unwrap();
    println!("second flight: {line}");
    println!(
        "J over the track: first {:.4}, second {:.4}",
        s1.metrics.value_integral, s2.metrics.value_integral
    );
    assert!(
        line.contains(&format!("loaded from {} (P per axis x [", c1.display())),
        "{line}"
    );
    // Its first step flew the saved P (the flight log's 6 decimals).
    let first = first_flown_weights(&dir.join("f2.csv"));
    let want = weights_of(&saved);
    for i in 0..9 {
        assert!(
            (first[i] - want[i]).abs() <= 1e-6,
            "w{i}: first step {} vs saved {}",
            first[i],
            want[i]
        );
    }
    // A converged axis holds its policy: the second flight ends with the same P there.
    let end2 = flew(&s2.critic.at_end);
    let saved2 = read_snapshot(&c2);
    assert_eq!(s2.critic.save, Save::Written);
    for k in (0..3).filter(|&k| saved.converged[k]) {
        assert_eq!(end2.p[k], saved.p[k], "axis {k} was loaded converged");
        assert!(saved2.converged[k], "axis {k}: {line}");
        // Its residual reference is the one it was loaded with (not raised flight to flight).
        assert_eq!(saved2.residual.unwrap()[k], saved.residual.unwrap()[k]);
    }
    std::fs::remove_dir_all(dir).ok();
}

/// A resume after a telemetry gap resets the law again: it starts from the file again, not
/// from K = 0 (the weights of every flown row, before and after the gap, are the file's).
#[test]
fn critic_io_a_resume_starts_the_critic_again_from_the_file() {
    let dir = temp_dir("critic-io-resume");
    let file = dir.join("c.json");
    let mut cfg = irl_config(&dir, "f");
    let c = &cfg.controller.critic;
    let mut snap = adp_bridge::control::IrlCritic::new(&c.irl, &c.q, &c.r)
        .unwrap()
        .snapshot();
    snap.p = [[1.2, 0.23, 0.23], [1.2, 0.23, 0.23], [1.0, 0.2, 0.25]];
    snap.converged = [true; 3];
    adp_bridge::app::critic_file::write_atomic(&file, &snap).unwrap();
    cfg.critic_in = Some(file);
    // A 10 s circle; a 2 s blackout 2 s into it (as `bridge_safety`'s resume tests).
    cfg.mission.trajectory = "circle".into();
    cfg.mission.circle_radius = 2.0;
    cfg.mission.circle_period = 10.0;
    cfg.mission.duration_s = Some(10.0);
    let opts = FakeOpts {
        blackout: Some((5.0, 2.0)),
        ..Default::default()
    };
    let (r, _) = rt().block_on(fly_fake(cfg, opts, None));
    let s = r.expect("flight");
    assert_eq!(s.outcome, Outcome::Completed);
    assert_eq!(s.timeline.resumes, 1, "{:?}", s.timeline.gaps);
    let log = adp_bridge::offline::flightlog::read(&dir.join("f.csv")).unwrap();
    let t = log.col("time_s").unwrap();
    let w: Vec<&[f64]> = (0..9).map(|i| log.col(&format!("w{i}")).unwrap()).collect();
    let flown: Vec<usize> = (0..log.len()).filter(|&k| w[0][k].is_finite()).collect();
    let want = weights_of(&snap);
    for &k in &flown {
        for i in 0..9 {
            assert!(
                (w[i][k] - want[i]).abs() <= 1e-6,
                "row {k} (t = {} s) w{i}: {} vs the file's {}",
                t[k],
                w[i][k],
                want[i]
            );
        }
    }
    // The gap: flown rows on both sides of it.
    let gap = flown
        .windows(2)
        .position(|p| t[p[1]] - t[p[0]] > 1.5)
        .expect("no gap between flown rows");
    assert!(
        gap > 100 && flown.len() - gap > 100,
        "{gap} of {}",
        flown.len()
    );
    std::fs::remove_dir_all(dir).ok();
}

#[test]
fn critic_io_a_failed_write_keeps_the_flight_log_and_the_summary() {
    let dir = temp_dir("critic-io-fail");
    let out_dir = dir.join("out");
    std::fs::create_dir_all(&out_dir).unwrap();
    let out = out_dir.join("c.json");
    let mut cfg = irl_config(&dir, "f");
    cfg.mission.duration_s = Some(2.0);
    cfg.critic_out = Some(out.clone());
    let log = dir.join("f.csv");
    let (r, _) = rt().block_on(async {
        // Once the config is checked (it created the flight log), the output's directory goes.
        let (log, out_dir) = (log.clone(), out_dir.clone());
        tokio::spawn(async move {
            while !log.exists() {
                tokio::time::sleep(std::time::Duration::from_millis(1)).await;
            }
            std::fs::remove_dir_all(&out_dir).unwrap();
        });
        fly_fake(cfg, FakeOpts::default(), None).await
    });
    let e = r.expect_err("a failed --critic-out write is an error");
    let text = format!("{e:#}");
    assert!(
        text.contains("--critic-out: writing the critic snapshot"),
        "{text}"
    );
    assert!(text.contains(&*out.to_string_lossy()), "{text}");
    let s = adp_bridge::app::FlightFailed::summary_of(&e).expect("the summary is kept");
    assert_eq!(s.outcome, Outcome::Completed, "the flight itself completed");
    assert!(
        matches!(&s.critic.save, Save::Failed(_)),
        "{:?}",
        s.critic.save
    );
    let line = s.critic.line().unwrap();
    assert!(
        line.contains(&format!("NOT saved to {}: writing", out.display())),
        "{line}"
    );
    // The flight log is whole: every row the summary counts is in the file.
    assert!(s.log_rows > 100, "{}", s.log_rows);
    let rows = adp_bridge::offline::flightlog::read(&log).unwrap().len() as u64;
    assert_eq!(rows, s.log_rows);
    assert!(!out.exists() && !out_dir.exists());
    std::fs::remove_dir_all(dir).ok();
}

#[test]
fn critic_io_a_critic_that_never_flew_leaves_the_file_as_it_was() {
    let dir = temp_dir("critic-io-never");
    let out = dir.join("c.json");
    std::fs::write(&out, "the last good critic").unwrap();
    let mut cfg = irl_config(&dir, "f");
    cfg.critic_out = Some(out.clone());
    // OFFBOARD refused every time: the flight fails before the controller engages.
    let opts = FakeOpts {
        refuse_offboard: 1000,
        ..Default::default()
    };
    let (r, log) = rt().block_on(fly_fake(cfg, opts, None));
    let e = r.expect_err("offboard refused");
    assert!(log.armed_at.is_none());
    let s = adp_bridge::app::FlightFailed::summary_of(&e).expect("summary");
    assert_eq!(s.critic.at_end, AtEnd::NeverFlew);
    assert_eq!(
        s.critic.save,
        Save::Skipped("the controller never flew".into())
    );
    let line = s.critic.line().unwrap();
    assert!(
        line.contains("NOT saved to") && line.contains("the file is as it was"),
        "{line}"
    );
    assert_eq!(
        std::fs::read_to_string(&out).unwrap(),
        "the last good critic"
    );
    // The refusal is the flight's own error, not the critic's.
    assert!(!format!("{e:#}").contains("critic"), "{e:#}");
    std::fs::remove_dir_all(dir).ok();
}

/// `adp-bridge serve` with `critic_in` and `critic_out` naming one file: the second mission
/// starts from what the first one saved (on adp-sim, wall clock: a flight's share).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn critic_io_serve_starts_each_mission_from_the_last_saved_critic() {
    use crate::util::rig::{Rig, bridge_config, demo_sim, flight_slot, init_tracing};
    use adp_bridge::app::service::Service;
    use adp_bridge::app::{Config, EndAction};
    use std::os::unix::fs::MetadataExt;
    use std::time::{Duration, Instant};
    const SPEED: f64 = 4.0;
    init_tracing();
    let _slot = flight_slot().await;
    let dir = temp_dir("critic-io-serve");
    let file = dir.join("critic.json");
    let mut raw = bridge_config("hover", 3.0, EndAction::Land, SPEED);
    raw.mission.start = adp_bridge::app::config::StartMode::AtBoot;
    raw.mission.altitude = 2.0;
    raw.mission.climb_s = 4.0;
    raw.mission.hold_s = 1.0;
    raw.controller.critic.law = CriticLaw::Irl;
    raw.controller.critic.basis = BasisKind::QuadraticPerAxis;
    raw.log = Some(dir.join("flight.csv"));
    // A cold snapshot to start from (nothing learnt: K = 0).
    let c = &raw.controller.critic;
    let cold = adp_bridge::control::IrlCritic::new(&c.irl, &c.q, &c.r)
        .unwrap()
        .snapshot();
    adp_bridge::app::critic_file::write_atomic(&file, &cold).unwrap();
    raw.critic_in = Some(file.clone());
    raw.critic_out = Some(file.clone());
    let cfg = Config::try_from(raw).unwrap();
    let mut rig = Rig::start(SPEED, 24, demo_sim());
    let conn = rig.connect().await;
    let stop = tokio_util::sync::CancellationToken::new();
    let (usr1, signals) = tokio::sync::mpsc::channel(4);
    let serving = tokio::spawn(
        Service::new(cfg, signals, stop.clone())
            .unwrap()
            .run_on(conn),
    );
    // A new file renamed over the path: a new inode.
    let replaced = |ino: u64, what: &str| {
        let deadline = Instant::now() + Duration::from_secs(40);
        let file = file.clone();
        let what = what.to_string();
        async move {
            loop {
                let now = std::fs::metadata(&file).unwrap().ino();
                if now != ino {
                    return now;
                }
                assert!(
                    Instant::now() < deadline,
                    "{what}: the critic was never saved"
                );
                tokio::time::sleep(Duration::from_millis(20)).await;
            }
        }
    };
    let ino0 = std::fs::metadata(&file).unwrap().ino();
    let ino1 = replaced(ino0, "the first (at_boot) mission").await;
    let first = read_snapshot(&file);
    assert!(
        (0..3).any(|k| first.p[k][0] > 0.0),
        "the first mission learnt nothing: {first:?}"
    );
    assert_eq!(first_flown_weights(&dir.join("flight.csv")), [0.0; 9]);
    // Idle again: the second mission on SIGUSR1.
    tokio::time::sleep(Duration::from_secs_f64(8.0 / SPEED)).await;
    usr1.send(()).await.unwrap();
    replaced(ino1, "the second mission").await;
    tokio::time::sleep(Duration::from_secs_f64(2.0 / SPEED)).await;
    stop.cancel();
    let report = tokio::time::timeout(Duration::from_secs(10), serving)
        .await
        .expect("serve did not stop")
        .unwrap()
        .expect("serve failed");
    rig.stop_sim();
    assert_eq!(report.missions.len(), 2, "{report:?}");
    for m in &report.missions {
        assert_eq!(m.outcome, Outcome::Completed, "{m:?}");
    }
    // The second mission's first step flew what the first one saved.
    let flown = first_flown_weights(&dir.join("flight.csv"));
    let want = weights_of(&first);
    for i in 0..9 {
        assert!(
            (flown[i] - want[i]).abs() <= 1e-6,
            "w{i}: the second mission's first step {} vs the first one's critic {}",
            flown[i],
            want[i]
        );
    }
    std::fs::remove_dir_all(dir).ok();
}
