//! Link delay between the bridge and adp-sim with its PX4-like attitude model (`px4`: PX4
//! SITL's identified inner loop), through the UDP fault proxy, sim at `SPEED`× real time: the
//! bridge measures the delay (TIMESYNC round trips) and compensates it (the law acts on the
//! state predicted over the round trip, `control::delay`). Delays are vehicle time (injected as
//! wall = vehicle / SPEED).
//!
//! Must show (issue 11): one-way 50 ms → RMS ≤ 1.5× the clean flight; 100 ± 50 ms (FIFO, a radio
//! link) → ≤ 3×; the estimated one-way delay within 20 ms of the one the proxy applied. The
//! same two flights without compensation are flown too: compensation must beat them.

use std::time::Duration;

use crate::util::fault_proxy::{Dir, Faults};
use crate::util::rig::{Rig, bridge_config, flight_slot, fly_with, init_tracing, wall};
use adp_bridge::app::EndAction;

const SPEED: f64 = 4.0;
const PAPER_S: f64 = 10.0;
const LIMIT: Duration = Duration::from_secs(60);

struct Flown {
    rms: f64,
    max_err: f64,
    /// The bridge's estimate: half the median TIMESYNC round trip (vehicle ms).
    est_one_way_ms: f64,
    /// What the proxy applied: the mean of the two directions' median delays (vehicle ms).
    applied_one_way_ms: f64,
    resumes: u32,
    report: String,
}

async fn fly(seed: u64, faults: Faults, compensate: bool) -> Flown {
    init_tracing();
    let _slot = flight_slot().await;
    let sim = adp_bridge::app::demo::demo_sim("px4", "table1").expect("px4 sim");
    let mut rig = Rig::start(SPEED, seed, sim);
    rig.proxy.set_faults_both(faults);
    let mut cfg = bridge_config("paper", PAPER_S, EndAction::Hold, SPEED);
    cfg.control.compensate_delay = compensate;
    // The law's own figures: the stability guard (tests/guard.rs) would stop the
    // uncompensated flights it is compared with.
    cfg.guard.enabled = false;
    let conn = rig.connect().await;
    let r = fly_with(cfg, conn, LIMIT, async {}).await;
    rig.stop_sim();
    let report = rig.proxy.report();
    let s = r.unwrap_or_else(|e| panic!("flight failed: {e:#}\n{report}"));
    s.print();
    let d = s.link_delay.expect("the sim answered TIMESYNC");
    let ms = |dir| {
        rig.proxy
            .median_delay(dir)
            .unwrap_or_default()
            .as_secs_f64()
            * 1e3
            * SPEED
    };
    Flown {
        rms: s.metrics.rms(),
        max_err: s.metrics.max_err,
        est_one_way_ms: d.one_way_s() * 1e3,
        applied_one_way_ms: (ms(Dir::ToSim) + ms(Dir::ToBridge)) / 2.0,
        resumes: s.timeline.resumes,
        report,
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn delay_50ms_and_100ms_jitter_50ms_are_measured_and_compensated() {
    let clean = fly(1, Faults::default(), true).await;
    let d50 = Faults {
        delay: wall(0.050, SPEED),
        ..Faults::default()
    };
    let d100 = Faults {
        delay: wall(0.100, SPEED),
        jitter: wall(0.050, SPEED),
        in_order: true,
        ..Faults::default()
    };
    let c50 = fly(50, d50, true).await;
    let c100 = fly(100, d100, true).await;
    let u50 = fly(50, d50, false).await;
    let u100 = fly(100, d100, false).await;
    let line = |name: &str, f: &Flown| {
        println!(
            "{name}: RMS {:.3} m ({:.2}× clean), max {:.3} m; one-way delay estimated {:.1} ms, \
             applied {:.1} ms; resumes {}; {}",
            f.rms,
            f.rms / clean.rms,
            f.max_err,
            f.est_one_way_ms,
            f.applied_one_way_ms,
            f.resumes,
            f.report
        )
    };
    line("clean", &clean);
    line("50 ms, compensated", &c50);
    line("50 ms, not compensated", &u50);
    line("100 ± 50 ms, compensated", &c100);
    line("100 ± 50 ms, not compensated", &u100);
    assert!(clean.rms < 0.3, "clean RMS {:.3} m", clean.rms);
    for (name, f) in [("50 ms", &c50), ("100 ± 50 ms", &c100)] {
        assert!(
            (f.est_one_way_ms - f.applied_one_way_ms).abs() <= 20.0,
            "{name}: estimated {:.1} ms, applied {:.1} ms",
            f.est_one_way_ms,
            f.applied_one_way_ms
        );
    }
    assert!(
        (c50.applied_one_way_ms - 50.0).abs() < 5.0,
        "the proxy applied {:.1} ms",
        c50.applied_one_way_ms
    );
    assert!(
        c50.rms <= 1.5 * clean.rms,
        "50 ms: RMS {:.3} m > 1.5 × clean {:.3} m",
        c50.rms,
        clean.rms
    );
    assert!(
        c100.rms <= 3.0 * clean.rms,
        "100 ± 50 ms: RMS {:.3} m > 3 × clean {:.3} m",
        c100.rms,
        clean.rms
    );
    assert!(
        c100.rms < u100.rms,
        "compensation did not help at 100 ± 50 ms: {:.3} vs {:.3} m",
        c100.rms,
        u100.rms
    );
}
