//! The in-flight stability guard (`control::guard`, issue 18 item 2) on adp-sim in-process,
//! through the fault proxy, sim at `SPEED`× real time (delays are vehicle time, injected as
//! wall = vehicle / SPEED).
//!
//! Must show: a law pushed unstable is caught within 2 s (vehicle time) of its first
//! tilt-limited step, degraded or held, and the summary says so; never more than 3 s of
//! tilt-limited flight in a row. A nominal flight on unlike attitude models never triggers it.
//! Every figure is read back from the flight log the bridge wrote (`tilt_limited`, `guard`).

use std::path::{Path, PathBuf};
use std::time::Duration;

use crate::util::fault_proxy::Faults;
use crate::util::rig::{Rig, bridge_config, flight_slot, fly_with, init_tracing, wall};
use adp_bridge::app::{EndAction, FlightFailed, Outcome, RawConfig, Summary};
use adp_bridge::control::guard::GuardAction;

const SPEED: f64 = 4.0;
const LIMIT: Duration = Duration::from_secs(90);

/// What a flight's log says about the tilt limit and the guard.
#[derive(Debug)]
struct Seen {
    /// Log time (s) of the first tilt-limited step flown.
    first_tilt: Option<f64>,
    /// The longest run of tilt-limited steps in a row (s, from its first step to the step after).
    longest_run_s: f64,
    /// Tilt-limited steps / flying steps.
    tilt_share: f64,
    /// The highest value of the log's `guard` column.
    guard_max: f64,
}

fn read_log(path: &Path) -> Seen {
    let d = adp_bridge::offline::flightlog::read(path).expect("flight log");
    let t = d.col("time_s").unwrap();
    let lim = d.col("tilt_limited").unwrap();
    let sent = d.col("sent").unwrap();
    let guard = d.col("guard").unwrap();
    let (mut first, mut run_start, mut longest) = (None, None::<f64>, 0.0f64);
    let (mut flying, mut limited) = (0usize, 0usize);
    for i in 0..d.len() {
        if sent[i] < 0.5 {
            continue;
        }
        flying += 1;
        if lim[i] > 0.5 {
            limited += 1;
            first.get_or_insert(t[i]);
            let s = *run_start.get_or_insert(t[i]);
            let end = if i + 1 < d.len() { t[i + 1] } else { t[i] };
            longest = longest.max(end - s);
        } else {
            run_start = None;
        }
    }
    Seen {
        first_tilt: first,
        longest_run_s: longest,
        tilt_share: limited as f64 / flying.max(1) as f64,
        guard_max: guard.iter().cloned().fold(0.0, f64::max),
    }
}

struct Flight {
    summary: Summary,
    error: Option<String>,
    seen: Seen,
    /// `report`'s diagnosis of the track phase.
    diagnosis: adp_bridge::offline::report::Diagnosis,
}

async fn fly(name: &str, model: &str, faults: Faults, cfg: RawConfig) -> Flight {
    init_tracing();
    let _slot = flight_slot().await;
    // Kept after the test (`report` it): target/tmp/guard/NAME.csv.
    let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("guard");
    let log = dir.join(format!("{name}.csv"));
    let mut cfg = cfg;
    cfg.log = Some(log.clone());
    let sim = adp_bridge::app::demo::demo_sim(model, "table1").expect("sim");
    let mut rig = Rig::start(SPEED, 7, sim);
    rig.proxy.set_faults_both(faults);
    let conn = rig.connect().await;
    let r = fly_with(cfg, conn, LIMIT, async {}).await;
    rig.stop_sim();
    let (summary, error) = match r {
        Ok(s) => (s, None),
        Err(e) => match e.downcast::<FlightFailed>() {
            Ok(f) => (*f.summary, Some(format!("{:#}", f.error))),
            Err(e) => panic!("{name}: no summary: {e:#}"),
        },
    };
    println!("---- {name} ({model}) ----");
    summary.print();
    if let Some(e) = &error {
        println!("error: {e}");
    }
    let seen = read_log(&log);
    println!("{name}: {seen:?}");
    let data = adp_bridge::offline::flightlog::read(&log).expect("flight log");
    let diagnosis = adp_bridge::offline::report::diagnosis(&data).expect("diagnosis");
    println!("{diagnosis}");
    Flight {
        summary,
        error,
        seen,
        diagnosis,
    }
}

/// The must-show bounds of an unstable flight.
fn assert_caught(name: &str, f: &Flight) {
    let s = &f.summary;
    let first = f.seen.first_tilt.unwrap_or_else(|| {
        panic!(
            "{name}: never at the tilt limit: not pushed unstable ({:?})",
            f.seen
        )
    });
    let g = s
        .timeline
        .guard
        .first()
        .unwrap_or_else(|| panic!("{name}: the guard never acted; {:?}", f.seen));
    println!(
        "{name}: first tilt-limited step at {first:.2} s, guard {:?} at {:.2} s (+{:.2} s); \
         longest tilt-limited run {:.2} s; outcome {}",
        g.action,
        g.log_t,
        g.log_t - first,
        f.seen.longest_run_s,
        s.outcome
    );
    assert!(
        g.log_t - first <= 2.0,
        "{name}: caught {:.2} s after the first tilt-limited step",
        g.log_t - first
    );
    assert!(
        f.seen.longest_run_s <= 3.0,
        "{name}: {:.2} s tilt-limited in a row",
        f.seen.longest_run_s
    );
    assert!(f.seen.guard_max >= 1.0, "{name}: the log's guard column");
    match &s.outcome {
        Outcome::CompletedDegraded(w) => {
            assert!(f.error.is_none());
            assert!(
                s.timeline
                    .guard
                    .iter()
                    .all(|g| g.action == GuardAction::Degrade),
                "{name}"
            );
            assert!(w.contains("plan"), "{name}: {w}");
        }
        Outcome::Unstable(w) => {
            assert!(
                s.timeline
                    .guard
                    .iter()
                    .any(|g| g.action == GuardAction::Hold),
                "{name}"
            );
            assert!(w.contains("tilt") || w.contains("error"), "{name}: {w}");
            let e = f.error.as_deref().unwrap_or_default();
            assert!(e.contains("stability guard"), "{name}: {e}");
            // HOLD, then the end action (land): down and disarmed.
            assert!(!s.armed_at_end, "{name}: still armed at the end");
        }
        o => panic!("{name}: outcome {o}: the summary does not say the guard acted"),
    }
}

fn cfg(duration_s: f64) -> RawConfig {
    bridge_config("paper", duration_s, EndAction::Land, SPEED)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_law_pushed_unstable_is_caught_within_2s_and_degraded_or_held() {
    // 1. Delay compensation tuned to a wrong delay: a 400 ms round trip predicted on a clean
    //    link (the law acts 0.4 s ahead of where the vehicle is).
    let mut c = cfg(20.0);
    c.control.delay_ms = Some(400.0);
    let wrong = fly("wrong-delay", "px4", Faults::default(), c).await;
    assert_caught("wrong delay compensation", &wrong);

    // 2. Gains far past the margin: K_p = 4, K_v = 8 through PX4's 0.2 s attitude lag.
    let mut c = cfg(20.0);
    c.controller.kp = adp_bridge::control::Vec3::repeat(4.0);
    c.controller.kv = adp_bridge::control::Vec3::repeat(8.0);
    let gains = fly("gains", "px4", Faults::default(), c).await;
    assert_caught("gains past the margin", &gains);

    // 3. A large uncompensated delay: 150 ms each way through the proxy, compensation off.
    let mut c = cfg(20.0);
    c.control.compensate_delay = false;
    // The guard's case, not a telemetry gap's: the proxy's delay at speed 4 leaves a few
    // positions later than the 200 ms stale limit.
    c.link.stale_telemetry_ms = 1000.0;
    let d150 = Faults {
        delay: wall(0.150, SPEED),
        ..Faults::default()
    };
    let late = fly("uncompensated", "px4", d150, c).await;
    assert_caught("300 ms round trip uncompensated", &late);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn nominal_flights_on_unlike_models_never_trigger_the_guard() {
    for model in ["px4", "rigid-body", "first-order"] {
        let f = fly(
            &format!("nominal-{model}"),
            model,
            Faults::default(),
            cfg(20.0),
        )
        .await;
        let s = &f.summary;
        assert!(f.error.is_none(), "{model}: {:?}", f.error);
        assert!(
            s.timeline.guard.is_empty(),
            "{model}: false alarm: {:?}",
            s.timeline.guard
        );
        assert_eq!(s.outcome, Outcome::Completed, "{model}");
        assert_eq!(f.seen.guard_max, 0.0, "{model}");
        // Not quiet by luck: the flight's own figures sit well inside the thresholds.
        let d = &f.diagnosis.osc;
        let g = adp_bridge::control::guard::GuardConfig::default();
        println!(
            "{model}: RMS {:.3} m, tilt-limited {:.1} % of the steps, longest run {:.2} s; \
             command fluctuation {:.3} m/s² RMS (guard: {:.1})",
            s.metrics.rms(),
            100.0 * f.seen.tilt_share,
            f.seen.longest_run_s,
            d.fluctuation,
            g.fluctuation
        );
        assert!(
            d.fluctuation < 0.5 * g.fluctuation,
            "{model}: {}",
            f.diagnosis
        );
        assert!(
            f.seen.longest_run_s < 0.5 * g.tilt_limited_s,
            "{model}: {:?}",
            f.seen
        );
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_rough_but_stable_flight_is_not_stopped() {
    // Issue 18's radio link: 100 ± 50 ms one way, FIFO, compensated (tests/faults_delay.rs
    // holds it within 3× its clean RMS): rough, not unstable.
    let d100 = Faults {
        delay: wall(0.100, SPEED),
        jitter: wall(0.050, SPEED),
        in_order: true,
        ..Faults::default()
    };
    let f = fly("radio-link", "px4", d100, cfg(10.0)).await;
    let s = &f.summary;
    println!(
        "radio link: RMS {:.3} m, tilt-limited {:.1} % of the steps, longest run {:.2} s; {}",
        s.metrics.rms(),
        100.0 * f.seen.tilt_share,
        f.seen.longest_run_s,
        s.outcome
    );
    assert!(
        !matches!(s.outcome, Outcome::Unstable(_)),
        "stopped: {}",
        s.outcome
    );
}
