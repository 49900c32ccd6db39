//! Issue 14 against the scripted fake vehicle: readiness before arming (ArduPilot's EKF, the
//! pre-arm checks, a position), a refused arm quoting the autopilot, refused rate requests
//! falling back to ArduPilot's stream groups (and a too-slow stream refused), the landed
//! state from ArduPilot's HEARTBEAT, the GUID_OPTIONS opt-in, and a dead TCP link named at
//! once (and reopened with `link.reconnect`).
//!
//! Flights run on tokio's paused clock (see `bridge_safety`); the link-death timing tests run
//! on the real clock, since what they measure is how soon a closed socket is noticed.

use std::time::Duration;

use crate::util::fake::*;
use adp_bridge::app::{Outcome, RawConfig};
use adp_bridge::link::Profile;
use adp_bridge::link::health::LandedSource;
use adp_bridge::link::messages::DataStream;
use mavlink::dialects::common::MavResult;

fn real_rt() -> tokio::runtime::Runtime {
    tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .unwrap()
}

fn err_text(r: &anyhow::Result<adp_bridge::app::Summary>) -> String {
    match r {
        Ok(s) => panic!("expected a failed flight, got {:?}", s.outcome),
        Err(e) => format!("{e:#}"),
    }
}

/// An ArduPilot-like fake (GUID_OPTIONS 8) and a quick ArduPilot mission.
fn ardupilot() -> (RawConfig, FakeOpts) {
    let mut cfg = quick_config(5.0);
    cfg.profile = Profile::Ardupilot;
    let opts = FakeOpts {
        ardupilot_guid_options: Some(8.0),
        ..Default::default()
    };
    (cfg, opts)
}

#[test]
fn ardupilot_is_armed_only_once_its_ekf_has_a_position() {
    let (cfg, mut opts) = ardupilot();
    opts.ready_after = 20.0; // vehicle s: "EKF3 IMU0 is using GPS"
    let speed = opts.speed;
    let (r, log) = rt().block_on(fly_fake(cfg, opts, None));
    let s = r.expect("flight");
    assert_eq!(s.outcome, Outcome::Completed);
    let armed_at = log.armed_at.expect("armed") * speed;
    assert!(
        armed_at >= 20.0,
        "armed at {armed_at:.1} s, before the EKF was ready"
    );
    // Nothing the bridge sent was refused.
    assert_eq!(
        s.answers.denied + s.answers.unsupported + s.answers.failed,
        0
    );
    assert!(s.answers.accepted >= 8, "{:?}", s.answers);
    // EKF_STATUS_REPORT and SYS_STATUS were asked for (ArduPilot streams nothing unasked).
    let rates = log.commands_of(511);
    for id in [32.0, 31.0, 245.0, 1.0, 193.0] {
        assert!(
            rates.iter().any(|c| c.param1 == id),
            "no rate request for {id}"
        );
    }
    assert_eq!(s.landed_source, LandedSource::ExtendedSysState);
}

#[test]
fn a_vehicle_that_never_gets_ready_times_out_naming_what_never_came() {
    let (mut cfg, mut opts) = ardupilot();
    opts.ready_after = 1e6;
    cfg.link.ready_timeout_s = 30.0;
    let (r, log) = rt().block_on(fly_fake(cfg, opts, None));
    let e = err_text(&r);
    assert!(e.contains("not ready to arm within 30 s"), "{e}");
    assert!(e.contains("constant-position mode"), "{e}");
    assert!(e.contains("no LOCAL_POSITION_NED yet"), "{e}");
    assert!(e.contains("pre-arm checks"), "{e}");
    assert!(log.commands_of(400).is_empty(), "never armed");
    assert!(
        log.setpoints.is_empty(),
        "no setpoint stream before it was ready"
    );
}

#[test]
fn px4_waits_for_its_prearm_health_bit() {
    let opts = FakeOpts {
        ready_after: 10.0,
        ..Default::default()
    };
    let speed = opts.speed;
    let (r, log) = rt().block_on(fly_fake(quick_config(5.0), opts, None));
    assert_eq!(r.expect("flight").outcome, Outcome::Completed);
    let armed_at = log.armed_at.expect("armed") * speed;
    assert!(armed_at >= 10.0, "armed at {armed_at:.1} s");
}

/// Issue 18.5: an autopilot whose SYS_STATUS never carries the pre-arm bit is armed once the
/// pre-arm grace (15 s) is over, not refused after `link.ready_timeout_s`.
#[test]
fn an_autopilot_that_never_reports_the_prearm_bit_is_armed_after_the_grace() {
    let opts = FakeOpts {
        no_prearm_bit: true,
        ..Default::default()
    };
    let speed = opts.speed;
    let mut cfg = quick_config(5.0);
    cfg.link.ready_timeout_s = 60.0;
    let (r, log) = rt().block_on(fly_fake(cfg, opts, None));
    assert_eq!(r.expect("flight").outcome, Outcome::Completed);
    let armed_at = log.armed_at.expect("armed") * speed;
    assert!(
        (15.0..30.0).contains(&armed_at),
        "armed at {armed_at:.1} s (pre-arm grace 15 s)"
    );
}

// Deliberately spelled out like `bridge_safety`'s one-fault flights (a table of tests): one
// FakeOpts field, one quick flight, its outcome.
#[test]
fn a_vehicle_without_sys_status_is_not_waited_for_forever() {
    let opts = FakeOpts {
        no_sys_status: true,
        ..Default::default()
    };
    let (r, _) = rt().block_on(fly_fake(quick_config(5.0), opts, None));
    assert_eq!(r.expect("flight").outcome, Outcome::Completed);
}

#[test]
fn a_refused_arm_quotes_the_autopilots_reason() {
    let (mut cfg, mut opts) = ardupilot();
    opts.refuse_arm = Some("PreArm: Throttle below failsafe");
    cfg.link.command_retries = 2;
    let (r, log) = rt().block_on(fly_fake(cfg, opts, None));
    let e = err_text(&r);
    assert!(e.contains("arming"), "{e}");
    assert!(e.contains("MAV_RESULT_FAILED"), "{e}");
    assert!(
        e.contains("the autopilot said: \"PreArm: Throttle below failsafe\""),
        "{e}"
    );
    assert_eq!(log.commands_of(400).len(), 2);
    assert!(!log.armed);
}

#[test]
fn refused_rate_requests_fall_back_to_ardupilots_stream_groups() {
    let (cfg, mut opts) = ardupilot();
    opts.interval_answer = Some(MavResult::MAV_RESULT_DENIED);
    opts.data_stream_max_hz = 50.0;
    let (r, log) = rt().block_on(fly_fake(cfg, opts, None));
    let s = r.expect("flight");
    assert_eq!(s.outcome, Outcome::Completed);
    // Each refused request was asked once (a refusal is an answer), then its group.
    assert_eq!(log.commands_of(511).len(), 5);
    assert_eq!(s.answers.denied, 5);
    let groups: Vec<u8> = log.data_streams.iter().map(|d| d.0).collect();
    for g in [6, 10, 2, 12] {
        assert!(
            groups.contains(&g),
            "stream group {g} not asked: {groups:?}"
        );
    }
    assert_eq!(s.telemetry.position.fallback, Some(DataStream::Position));
    assert_eq!(s.telemetry.attitude.fallback, Some(DataStream::Extra1));
    let (pos_hz, q_hz, euler_hz) = s.telemetry.measured.expect("measured");
    assert!((40.0..=60.0).contains(&pos_hz), "position at {pos_hz} Hz");
    assert_eq!(q_hz, 0.0);
    assert!(euler_hz > 40.0, "ATTITUDE at {euler_hz} Hz");
    let line = s.telemetry.line();
    assert!(line.contains("ATTITUDE (Euler)"), "{line}");
    // The observer was told the measured attitude (from ATTITUDE), not the command.
    let m = &s.metrics;
    assert!(
        m.observer_fallback_steps * 20 < m.steps,
        "{} of {} steps on the command",
        m.observer_fallback_steps,
        m.steps
    );
    // No EXTENDED_SYS_STATE: landed from ArduPilot's HEARTBEAT.system_status.
    assert_eq!(s.landed_source, LandedSource::Heartbeat);
    assert!(!s.armed_at_end && !log.armed);
}

#[test]
fn a_position_stream_too_slow_for_the_stale_limit_is_refused_before_offboard() {
    let (cfg, mut opts) = ardupilot();
    opts.interval_answer = Some(MavResult::MAV_RESULT_UNSUPPORTED);
    opts.data_stream_max_hz = 5.0;
    let (r, log) = rt().block_on(fly_fake(cfg, opts, None));
    let e = err_text(&r);
    assert!(e.contains("LOCAL_POSITION_NED arrives at"), "{e}");
    assert!(
        e.contains("too slow (the bridge needs ≥ 10 Hz") && e.contains("link.dt_max_ms = 100 ms"),
        "{e}"
    );
    assert!(e.contains("REQUEST_DATA_STREAM Position"), "{e}");
    assert_eq!(log.set_modes(20.0, 0.0), 0, "no GUIDED_NOGPS");
    assert!(log.commands_of(400).is_empty(), "never armed");
}

#[test]
fn require_rate_ack_makes_a_refusal_fatal() {
    let (mut cfg, mut opts) = ardupilot();
    cfg.link.require_rate_ack = true;
    opts.interval_answer = Some(MavResult::MAV_RESULT_DENIED);
    let (r, log) = rt().block_on(fly_fake(cfg, opts, None));
    let e = err_text(&r);
    assert!(e.contains("require_rate_ack"), "{e}");
    assert!(log.data_streams.is_empty());
}

#[test]
fn guid_options_is_set_only_on_the_opt_in_and_checked_by_its_echo() {
    // Without the opt-in: refused, saying how (no reboot).
    let (cfg, mut opts) = ardupilot();
    opts.ardupilot_guid_options = Some(0.0);
    let (r, log) = rt().block_on(fly_fake(cfg.clone(), opts.clone(), None));
    let e = err_text(&r);
    assert!(e.contains("GUID_OPTIONS = 0") && e.contains("bit 3"), "{e}");
    assert!(
        e.contains("--set-guid-options") && e.contains("no reboot"),
        "{e}"
    );
    assert!(!e.contains("and reboot"), "{e}");
    assert!(log.param_sets.is_empty(), "nothing set without the opt-in");
    // With it: PARAM_SET GUID_OPTIONS = 8, echoed, then the flight.
    let mut cfg = cfg;
    cfg.ardupilot.set_guid_options = true;
    opts.ardupilot_guid_options = Some(2.0); // another bit kept
    let (r, log) = rt().block_on(fly_fake(cfg, opts, None));
    assert_eq!(r.expect("flight").outcome, Outcome::Completed);
    assert_eq!(log.param_sets, vec![("GUID_OPTIONS".to_string(), 10.0)]);
}

/// Run `f` on the real clock under a 30 s bound.
fn real<F: std::future::Future>(f: F) -> F::Output {
    real_rt()
        .block_on(async { tokio::time::timeout(Duration::from_secs(30), f).await })
        .expect("test timed out")
}

/// The flight failed naming the TCP link on `port` closed by the autopilot, within 1 s of the
/// fake closing it.
fn assert_closed_link_named_within_a_second(
    r: &anyhow::Result<adp_bridge::app::Summary>,
    log: &FakeLog,
    port: u16,
) {
    let e = err_text(r);
    assert!(
        e.contains(&format!(
            "tcpout:127.0.0.1:{port}: the autopilot closed the connection"
        )),
        "{e}"
    );
    let noticed = log.closed_to_stopped().expect("the fake closed the link");
    assert!(
        noticed < Duration::from_secs(1),
        "named {noticed:?} after the link closed"
    );
}

#[test]
fn a_killed_vehicle_is_named_within_a_second_while_waiting_for_it() {
    // The SITL dies while the bridge waits for its EKF (≈ what a killed SITL looks like).
    let (cfg, mut opts) = ardupilot();
    opts.ready_after = 1e6;
    opts.die_at = Some(10.0);
    let (r, log, port) = real(fly_fake_tcp(cfg, opts));
    assert_closed_link_named_within_a_second(&r, &log, port);
}

#[test]
fn a_killed_vehicle_in_flight_is_named_within_a_second() {
    let (cfg, mut opts) = ardupilot();
    opts.die_after_arm = Some(2.0);
    opts.speed = 1.0; // the real clock: a 200 ms stale limit even on a loaded machine
    let (r, log, port) = real(fly_fake_tcp(cfg, opts));
    assert_closed_link_named_within_a_second(&r, &log, port);
    assert!(log.armed_at.is_some());
}

#[test]
fn with_reconnect_a_restarted_vehicle_is_flown_after_the_preflight_starts_over() {
    // The first vehicle dies before it is ready; the same port serves a fresh one.
    rt().block_on(async {
        let (mut cfg, mut opts) = ardupilot();
        let first = {
            let mut o = opts.clone();
            o.ready_after = 1e6;
            o.die_at = Some(5.0);
            Fake::start_tcp(0, o).await
        };
        let port = first.port.expect("tcp");
        cfg.connect = format!("tcpout:127.0.0.1:{port}");
        cfg.link.reconnect = true;
        cfg.time_scale = opts.speed;
        let conn = connect_tcp(port).await;
        let cfg = adp_bridge::app::Config::try_from(cfg).unwrap();
        let bridge = tokio::spawn(adp_bridge::app::run_on(
            cfg,
            conn,
            std::future::pending::<()>(),
        ));
        // Wait for the first to die, then start the second on the same port.
        loop {
            if first.log.lock().unwrap().died_at.is_some() {
                break;
            }
            tokio::time::sleep(Duration::from_millis(10)).await;
        }
        let first = first.stop().await;
        assert!(
            first.commands_of(400).is_empty(),
            "the first was never armed"
        );
        opts.ready_after = 0.0;
        let second = Fake::start_tcp(port, opts).await;
        let r = tokio::time::timeout(Duration::from_secs(120), bridge)
            .await
            .expect("bridge timed out")
            .unwrap();
        let log = second.stop().await;
        let s = r.expect("flight on the second vehicle");
        assert_eq!(s.outcome, Outcome::Completed);
        assert!(
            log.armed_at.is_some() && !log.armed,
            "flown, landed, disarmed"
        );
    });
}

#[test]
fn stream_groups_only_asks_ardupilot_for_its_groups_and_flies_on_them() {
    let (mut cfg, opts) = ardupilot();
    cfg.link.rate_request = adp_bridge::app::config::RateRequest::StreamGroups;
    let (r, log) = rt().block_on(fly_fake(cfg, opts, None));
    let s = r.expect("flight");
    assert_eq!(s.outcome, Outcome::Completed);
    assert!(log.commands_of(511).is_empty(), "no SET_MESSAGE_INTERVAL");
    let groups: Vec<u8> = log.data_streams.iter().map(|d| d.0).collect();
    assert_eq!(groups, vec![6, 10, 2, 12]);
    assert_eq!(s.landed_source, LandedSource::Heartbeat);
    let (_, q_hz, euler_hz) = s.telemetry.measured.expect("measured");
    assert!(q_hz == 0.0 && euler_hz > 0.0);
    // PX4 ignores the groups: refused with the config.
    let mut px4 = quick_config(5.0);
    px4.link.rate_request = adp_bridge::app::config::RateRequest::StreamGroups;
    let e = adp_bridge::app::Config::try_from(px4).expect_err("PX4 has no stream groups");
    assert!(format!("{e:#}").contains("rate_request"));
}
