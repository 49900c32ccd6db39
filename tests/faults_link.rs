//! Link faults between the bridge and an in-process adp-sim, through the UDP fault proxy:
//! loss, delay + jitter, duplication, reordering, a blackout. Each test prints and asserts a
//! figure. Sim at `SPEED`× real time; the proxy's delays are wall time, so a vehicle-time
//! delay of D is injected as D / SPEED.

use crate::util::rig as support;

use std::time::{Duration, Instant};

use crate::util::fault_proxy::{Dir, Fate, Faults};
use adp_bridge::app::EndAction;
use support::{Rig, bridge_config, demo_sim, flight_slot, fly_with, ids, init_tracing, wall};

const SPEED: f64 = 4.0;
/// Paper trajectory, shortened: the tests are about the link, not the full 20 s flight.
const PAPER_S: f64 = 10.0;
const LIMIT: Duration = Duration::from_secs(60);
/// Stale-telemetry limit for the flights that test something else (loss, delay, duplicates):
/// at speed 4 the default 200 ms is 50 ms of wall time, which a loaded 2-core CI machine can
/// starve the rig (sim, proxy, bridge threads) of. 500 ms is still below the sim's
/// COM_OF_LOSS_T (1 s), so "no failsafe" keeps its meaning; 30 % loss would need 50 positions
/// lost in a row to reach it. The blackout test uses the default.
const RIG_STALE_MS: f64 = 500.0;

struct Flown {
    rms: f64,
    max_err: f64,
    failsafes: u64,
    rx_setpoints: u64,
    /// Positions the bridge dropped as late (reordered).
    late: u64,
    report: String,
}

/// Fly the shortened paper trajectory (end: hold) with `faults` both ways from the start.
async fn fly_paper(seed: u64, faults: Faults, retries: u32) -> Flown {
    fly_paper_hb(seed, faults, retries, None).await
}

/// As [`fly_paper`], with an explicit heartbeat timeout (vehicle ms) for very lossy links.
async fn fly_paper_hb(
    seed: u64,
    faults: Faults,
    retries: u32,
    heartbeat_timeout_ms: Option<f64>,
) -> Flown {
    init_tracing();
    let _slot = flight_slot().await;
    let mut rig = Rig::start(SPEED, seed, demo_sim());
    rig.proxy.set_faults_both(faults);
    let mut cfg = bridge_config("paper", PAPER_S, EndAction::Hold, SPEED);
    cfg.link.command_retries = retries;
    cfg.link.stale_telemetry_ms = RIG_STALE_MS;
    if let Some(ms) = heartbeat_timeout_ms {
        cfg.link.heartbeat_timeout_ms = ms;
    }
    let conn = rig.connect().await;
    let r = fly_with(cfg, conn, LIMIT, async {}).await;
    let sim = rig.stop_sim();
    let report = rig.proxy.report();
    let s = r.unwrap_or_else(|e| panic!("flight failed: {e:#}\n{report}\nsim: {sim:?}"));
    Flown {
        rms: s.metrics.rms(),
        max_err: s.metrics.max_err,
        failsafes: sim.failsafes,
        rx_setpoints: sim.rx_setpoints,
        late: s.link.rx_late,
        report,
    }
}

/// 10 % and 30 % loss both ways against a clean run of the same flight.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn loss_10_and_30_percent_still_tracks() {
    let clean = fly_paper(1, Faults::default(), 5).await;
    println!(
        "clean: RMS {:.3} m, max {:.3} m, sim setpoints {}",
        clean.rms, clean.max_err, clean.rx_setpoints
    );
    let l10 = fly_paper(
        10,
        Faults {
            loss: 0.10,
            ..Faults::default()
        },
        5,
    )
    .await;
    println!(
        "10 % loss: RMS {:.3} m ({:.2}× clean), max {:.3} m, failsafes {}; {}",
        l10.rms,
        l10.rms / clean.rms,
        l10.max_err,
        l10.failsafes,
        l10.report
    );
    // 30 % each way: a command round trip succeeds with p = 0.49, so allow more retries. And
    // PX4 sends HEARTBEAT at 1 Hz: with the default 3 s timeout, three in a row are lost with
    // p = 0.3³ = 2.7 % per second, i.e. in about 40 % of these flights; a link this lossy needs
    // `link.heartbeat_timeout_ms` = 8000 (0.3⁸ = 7·10⁻⁵ per second).
    let l30 = fly_paper_hb(
        30,
        Faults {
            loss: 0.30,
            ..Faults::default()
        },
        12,
        Some(8000.0),
    )
    .await;
    println!(
        "30 % loss: RMS {:.3} m ({:.2}× clean), max {:.3} m, failsafes {}; {}",
        l30.rms,
        l30.rms / clean.rms,
        l30.max_err,
        l30.failsafes,
        l30.report
    );
    assert!(clean.rms < 0.3, "clean run RMS {:.3} m", clean.rms);
    assert!(
        l10.rms <= 1.5 * clean.rms,
        "10 % loss RMS {:.3} m > 1.5 × clean {:.3} m",
        l10.rms,
        clean.rms
    );
    assert_eq!(
        l10.failsafes, 0,
        "10 % loss triggered the offboard failsafe"
    );
    assert_eq!(
        l30.failsafes, 0,
        "30 % loss triggered the offboard failsafe"
    );
    assert!(
        l30.rms <= 3.0 * clean.rms && l30.max_err < 1.0,
        "30 % loss not stable: RMS {:.3} m, max {:.3} m",
        l30.rms,
        l30.max_err
    );
}

/// 100 ms ± 50 ms one-way delay (vehicle time), FIFO (a radio link), both ways.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn delay_100ms_jitter_50ms_stays_stable() {
    let f = fly_paper(
        100,
        Faults {
            delay: wall(0.100, SPEED),
            jitter: wall(0.050, SPEED),
            in_order: true,
            ..Faults::default()
        },
        5,
    )
    .await;
    println!(
        "100 ± 50 ms delay: RMS {:.3} m, max {:.3} m, failsafes {}; {}",
        f.rms, f.max_err, f.failsafes, f.report
    );
    // Stable = flown to the end, no failsafe, bounded error. Measured: RMS ≈ 1.4 m, max ≈ 2.1 m
    // (≈ 20× the clean run). The delay compensation does not help here, by construction: this
    // sim's attitude model is `first-order` with τ = 0.05 s while the bridge's config describes
    // PX4's inner loop (`vehicle.attitude_lag_s` = 0.20), and a prediction through the wrong
    // inner loop is no better than none. With the matching model: `faults_delay` (px4 model,
    // RMS ≈ 2× clean at this delay).
    assert_eq!(f.failsafes, 0);
    assert!(
        f.rms < 2.5 && f.max_err < 3.5,
        "delay: RMS {:.3} m, max {:.3} m",
        f.rms,
        f.max_err
    );
}

/// 20 % duplicated datagrams both ways: duplicates are dropped by the vehicle clock check.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn duplicates_are_harmless() {
    let f = fly_paper(
        20,
        Faults {
            duplicate: 0.20,
            ..Faults::default()
        },
        5,
    )
    .await;
    println!(
        "20 % duplicates: RMS {:.3} m, max {:.3} m, failsafes {}; {}",
        f.rms, f.max_err, f.failsafes, f.report
    );
    assert_eq!(f.failsafes, 0);
    assert!(f.rms < 0.3, "duplicates: RMS {:.3} m", f.rms);
}

/// 5 % of the datagrams held back 30 ms (vehicle time), so ~3 newer ones overtake them. A LOCAL_POSITION_NED
/// that arrives after a newer one has an older `time_boot_ms`; the bridge must drop it, not
/// take it for a reboot (`link::clock`).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn reordering_is_not_a_reboot() {
    let f = fly_paper(
        5,
        Faults {
            reorder: 0.05,
            reorder_by: wall(0.030, SPEED),
            ..Faults::default()
        },
        5,
    )
    .await;
    println!(
        "5 % reordered: RMS {:.3} m, max {:.3} m, failsafes {}, late positions dropped {}; {}",
        f.rms, f.max_err, f.failsafes, f.late, f.report
    );
    assert_eq!(f.failsafes, 0);
    assert!(f.late > 0, "no reordered position reached the bridge");
    assert!(f.rms < 0.3);
}

/// A 2 s (vehicle time) blackout both ways in the middle of the trajectory: detected at the
/// stale limit, no setpoint from stale state, HOLD once the link returns, then the flight
/// resumes (OFFBOARD again, the plan rejoined), completes, lands and disarms.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn blackout_2s_detected_held_then_resumed() {
    init_tracing();
    let _slot = flight_slot().await;
    let mut rig = Rig::start(SPEED, 7, demo_sim());
    let cfg = bridge_config("paper", PAPER_S, EndAction::Land, SPEED);
    let stale_ms = cfg.link.stale_telemetry_ms;
    let conn = rig.connect().await;
    let climb_s = cfg.mission.climb_s;
    let times = std::sync::Mutex::new(None::<(Instant, Instant)>);
    let held = std::sync::Mutex::new(None::<f64>);
    let r = fly_with(cfg, conn, LIMIT, async {
        // Mid-trajectory: armed, climbed, 3 s into the track.
        let t = rig
            .wait_truth(Duration::from_secs(30), |t| {
                t.armed && t.mode.name() == "OFFBOARD" && t.p.z > 5.0
            })
            .await
            .expect("never reached offboard flight");
        let t_arm_ms = t.time_boot_ms;
        rig.wait_truth(Duration::from_secs(30), |t| {
            f64::from(t.time_boot_ms - t_arm_ms) > (climb_s + 3.0) * 1000.0
        })
        .await
        .expect("sim clock stalled");
        let start = Instant::now();
        rig.proxy.blackout_both(true);
        tokio::time::sleep(wall(2.0, SPEED)).await; // the injected fault's length
        rig.proxy.blackout_both(false);
        let end = Instant::now();
        *times.lock().unwrap() = Some((start, end));
        // The bridge's HOLD arrives, then OFFBOARD again.
        let h = rig
            .wait_truth(Duration::from_secs(10), |t| t.mode.name() == "AUTO_LOITER")
            .await;
        *held.lock().unwrap() = h.map(|t| t.p.z);
        rig.wait_truth(Duration::from_secs(10), |t| t.mode.name() == "OFFBOARD")
            .await
            .expect("OFFBOARD never re-entered");
    })
    .await;
    // The sim publishes its truth once per loop, after sending what that loop produced: the
    // HEARTBEAT that told the bridge "disarmed" can reach it before the truth says so (CI saw
    // it once). Wait briefly for the truth to catch up; the asserts below still fail if the
    // vehicle stays armed.
    let truth = rig
        .wait_truth(Duration::from_secs(2), |t| !t.armed)
        .await
        .or_else(|| rig.truth())
        .expect("truth");
    let sim = rig.stop_sim();
    let (b0, b1) = times.lock().unwrap().expect("blackout ran");
    let ev = rig.proxy.events();
    let report = rig.proxy.report();
    let s = r.unwrap_or_else(|e| panic!("the flight should resume and complete: {e:#}\n{report}"));
    s.print();
    let g = s
        .timeline
        .gaps
        .first()
        .expect("the gap was recorded")
        .clone();
    // Last position the bridge got before the blackout.
    let last_pos = ev
        .iter()
        .filter(|e| {
            e.dir == Dir::ToBridge
                && e.fate == Fate::Forwarded
                && e.at < b0
                && e.msg_ids.contains(&ids::LOCAL_POSITION_NED)
        })
        .map(|e| e.at)
        .max()
        .expect("positions before the blackout");
    let from_bridge = |pred: &dyn Fn(&crate::util::fault_proxy::Event) -> bool| {
        ev.iter()
            .filter(|e| e.dir == Dir::ToSim && pred(e))
            .map(|e| e.at)
            .collect::<Vec<_>>()
    };
    // Setpoints the bridge sent after its last fresh position (5 ms for one in flight) and
    // before the link returned.
    let stale_sp = from_bridge(&|e| {
        e.msg_ids.contains(&ids::SET_ATTITUDE_TARGET)
            && e.at > last_pos + Duration::from_millis(5)
            && e.at < b1
    });
    // First command after the blackout started = the hold, queued by the supervisor.
    let first_cmd = from_bridge(&|e| e.msg_ids.contains(&ids::COMMAND_LONG) && e.at > b0)
        .into_iter()
        .min()
        .expect("the bridge sent no command after the blackout started");
    let detect_ms = (first_cmd - last_pos).as_secs_f64() * 1000.0 * SPEED;
    let reported_ms = g.stale_ms;
    let cmd_after_return = from_bridge(&|e| {
        e.msg_ids.contains(&ids::COMMAND_LONG) && e.at >= b1 && e.fate == Fate::Forwarded
    })
    .into_iter()
    .min()
    .map(|t| (t - b1).as_secs_f64() * SPEED);
    println!(
        "blackout {:.2} s vehicle; detection (last position → hold command): {detect_ms:.0} ms \
         (bridge reported {reported_ms:.0} ms, limit {stale_ms:.0} ms); setpoints after the last \
         fresh position: {}; first command through after the link returned: {:?} s; held at z \
         {:?} m; resumed {:.2} s after the link returned; RMS {:.3} m over {} track steps; \
         sim at the end: armed {}, z {:.2} m, failsafes {}; {report}",
        (b1 - b0).as_secs_f64() * SPEED,
        stale_sp.len(),
        cmd_after_return,
        *held.lock().unwrap(),
        g.resumed_at.unwrap_or(f64::NAN) - g.at - (b1 - b0).as_secs_f64(),
        s.metrics.rms(),
        s.metrics.track_steps,
        truth.armed,
        truth.p.z,
        sim.failsafes,
    );
    // The watchdog wakes when the newest position turns stale (1 ms timer resolution = 4 ms
    // vehicle at speed 4); allow scheduling slack for a loaded CI machine (150 ms vehicle =
    // 37 ms wall).
    assert!(
        reported_ms >= stale_ms && reported_ms <= stale_ms + 150.0,
        "detection {reported_ms} ms vs limit {stale_ms} ms"
    );
    assert!(
        detect_ms <= stale_ms + 250.0,
        "hold sent {detect_ms:.0} ms after the last position"
    );
    assert_eq!(stale_sp.len(), 0, "setpoints sent on stale state");
    assert!(
        held.lock().unwrap().is_some_and(|z| z > 3.0),
        "the vehicle did not hold in the air"
    );
    assert_eq!(
        g.outcome,
        adp_bridge::app::summary::GapOutcome::Resumed,
        "{g}"
    );
    assert!(g.hold_at.is_some() && g.back_at.is_some(), "{g}");
    assert_eq!(s.outcome, adp_bridge::app::Outcome::Completed);
    assert!(!s.armed_at_end && !truth.armed, "disarmed at the end");
    assert!(truth.p.z < 0.3, "landed: z {:.2} m", truth.p.z);
    assert!(
        s.metrics.rms() < 0.3,
        "RMS after the resume {:.3} m",
        s.metrics.rms()
    );
}
