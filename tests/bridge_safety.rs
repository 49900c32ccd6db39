//! Safety rules and mission edge cases against a scripted fake vehicle (loopback UDP).

use crate::util::fake as bridge_common;

use std::time::Duration;

use adp_bridge::app::{EndAction, Outcome};
use bridge_common::*;

fn err_text(r: &anyhow::Result<adp_bridge::app::Summary>) -> String {
    match r {
        Ok(s) => panic!("expected a failed flight, got {:?}", s.outcome),
        Err(e) => format!("{e:#}"),
    }
}

#[test]
fn fake_vehicle_full_sequence_lands_and_disarms() {
    let (r, log) = rt().block_on(fly_fake(quick_config(5.0), FakeOpts::default(), None));
    let s = r.expect("flight");
    assert_eq!(s.outcome, Outcome::Completed);
    assert!(!s.armed_at_end && !log.armed, "disarmed at the end");
    assert_eq!(log.commands_of(21).len(), 1, "one NAV_LAND");
    assert_eq!(log.commands_of(400).len(), 1, "armed once");
    assert!(s.metrics.rms() < 0.2, "hover RMS {}", s.metrics.rms());
    // Unused parameters are 0; NaN only in NAV_LAND's yaw and position (the current ones).
    for (_, c) in &log.commands {
        let p = [
            c.param1, c.param2, c.param3, c.param4, c.param5, c.param6, c.param7,
        ];
        let nan_ok = |i: usize| c.command as u32 == 21 && i >= 3;
        assert!(
            p.iter()
                .enumerate()
                .all(|(i, x)| x.is_finite() || nan_ok(i)),
            "{c:?}"
        );
    }
    // rates were requested at 100 Hz for LOCAL_POSITION_NED and ATTITUDE_QUATERNION
    let rates = log.commands_of(511);
    for id in [32.0, 31.0] {
        assert!(rates.iter().any(|c| c.param1 == id && c.param2 == 10_000.0));
    }
    // our heartbeat: compid 191, ONBOARD_CONTROLLER (18), autopilot INVALID (8)
    assert!(!log.bridge_heartbeats.is_empty());
    assert!(
        log.bridge_heartbeats
            .iter()
            .all(|h| h.1 == 191 && h.2 == 18 && h.3 == 8)
    );
    // no setpoint before the stream was needed; setpoints stream before OFFBOARD was set
    let first_offboard = log
        .commands
        .iter()
        .find(|(_, c)| c.command as u32 == 176 && c.param2 == 6.0)
        .map(|(t, _)| *t)
        .unwrap();
    let before: Vec<f64> = log
        .setpoints
        .iter()
        .map(|s| s.0)
        .filter(|t| *t < first_offboard)
        .collect();
    let span = before.last().unwrap() - before.first().unwrap();
    assert!(
        span * 5.0 >= 1.0,
        "≥ 1 s (vehicle) of setpoints before OFFBOARD, got {span}"
    );
}

#[test]
fn mavlink1_vehicle_is_understood() {
    let opts = FakeOpts {
        mavlink1: true,
        ..Default::default()
    };
    let (r, _) = rt().block_on(fly_fake(quick_config(5.0), opts, None));
    assert_eq!(r.expect("flight").outcome, Outcome::Completed);
}

#[test]
fn offboard_refused_then_accepted_on_retry() {
    let opts = FakeOpts {
        refuse_offboard: 2,
        ..Default::default()
    };
    let (r, log) = rt().block_on(fly_fake(quick_config(5.0), opts, None));
    let s = r.expect("flight");
    assert_eq!(s.outcome, Outcome::Completed);
    assert_eq!(s.timeline.offboard_attempts, 3);
    assert_eq!(log.set_modes(6.0, 0.0), 3);
}

#[test]
fn offboard_refused_every_time_fails_cleanly_without_arming() {
    let opts = FakeOpts {
        refuse_offboard: 1000,
        ..Default::default()
    };
    let mut cfg = quick_config(5.0);
    cfg.link.command_retries = 3;
    let (r, log) = rt().block_on(fly_fake(cfg, opts, None));
    let e = err_text(&r);
    assert!(e.contains("OFFBOARD"), "{e}");
    assert_eq!(log.set_modes(6.0, 0.0), 3);
    assert!(log.commands_of(400).is_empty(), "never armed");
}

#[test]
fn stale_telemetry_stops_controller_holds_then_lands() {
    // Positions stop for good (heartbeats go on): HOLD at once, then — not back within
    // resume_within_s — the end action, LAND, since the link carries commands.
    let opts = FakeOpts {
        stop_position_after: Some(1.5),
        ..Default::default()
    };
    let (r, log) = rt().block_on(fly_fake(quick_config(5.0), opts, None));
    let e = err_text(&r);
    assert!(
        e.contains("stale telemetry") && e.contains("not back within"),
        "{e}"
    );
    assert!(log.set_modes(4.0, 3.0) >= 1, "HOLD (AUTO_LOITER) commanded");
    // nothing streamed after the last position: never a stale attitude
    let late = log
        .setpoints
        .iter()
        .filter(|s| s.0 > log.last_position_sent + 0.05)
        .count();
    assert_eq!(late, 0);
    let hold = log
        .commands
        .iter()
        .find(|(_, c)| c.command as u32 == 176 && c.param2 == 4.0)
        .map(|(t, _)| *t)
        .unwrap();
    let land = log
        .commands
        .iter()
        .find(|(_, c)| c.command as u32 == 21)
        .map(|(t, _)| *t)
        .expect("LAND commanded");
    let waited = (land - hold) * 5.0;
    assert!(
        (9.5..11.0).contains(&waited),
        "LAND {waited:.2} s after HOLD"
    );
    assert!(!log.armed && log.mode == LAND, "landed and disarmed");
}

/// A 10 s circle after the 3 s climb (speed 5).
fn track_config() -> adp_bridge::app::RawConfig {
    let mut c = quick_config(5.0);
    c.mission.trajectory = "circle".into();
    c.mission.circle_radius = 2.0;
    c.mission.circle_period = 10.0;
    c.mission.duration_s = Some(10.0);
    c
}

/// The flight `s` (printed) completed with one telemetry gap, 2 s into the track, ridden
/// through and resumed: armed once, OFFBOARD entered twice, one NAV_LAND at the end, landed and
/// disarmed. Its gap.
fn assert_one_gap_resumed<'a>(
    s: &'a adp_bridge::app::Summary,
    log: &FakeLog,
) -> &'a adp_bridge::app::summary::Gap {
    s.print();
    assert_eq!(s.outcome, Outcome::Completed);
    assert!(!s.armed_at_end && !log.armed, "landed and disarmed");
    let gaps = &s.timeline.gaps;
    assert_eq!(gaps.len(), 1, "{gaps:?}");
    let g = &gaps[0];
    assert_eq!(
        g.outcome,
        adp_bridge::app::summary::GapOutcome::Resumed,
        "{g}"
    );
    assert!(
        g.plan_t > 4.5 && g.plan_t < 5.5,
        "stopped 2 s into the track: {g}"
    );
    assert_eq!(s.timeline.resumes, 1);
    assert_eq!(log.commands_of(400).len(), 1, "armed once");
    assert_eq!(log.set_modes(6.0, 0.0), 2, "OFFBOARD entered twice");
    assert_eq!(log.commands_of(21).len(), 1, "one NAV_LAND, at the end");
    g
}

/// A blackout of `len` s (both ways) 5 s after arming (2 s into the circle): ridden through
/// (HOLD), resumed (OFFBOARD again, the plan rejoined), completed, landed, disarmed.
fn blackout_resumes(len: f64) {
    let opts = FakeOpts {
        blackout: Some((5.0, len)),
        ..Default::default()
    };
    let (r, log) = rt().block_on(fly_fake(track_config(), opts, None));
    let s = r.unwrap_or_else(|e| panic!("{len} s blackout: the flight failed: {e:#}"));
    let g = assert_one_gap_resumed(&s, &log);
    let (hold, back, resumed) = (
        g.hold_at.unwrap(),
        g.back_at.unwrap(),
        g.resumed_at.unwrap(),
    );
    assert!(g.at < back && back <= hold && hold < resumed, "{g}");
    let vgap = g.vehicle_gap_s.unwrap();
    assert!(
        (vgap - len).abs() < 0.05,
        "vehicle gap {vgap} s for a {len} s blackout"
    );
    assert!(log.set_modes(4.0, 3.0) >= 1, "HOLD commanded");
    // The whole circle but the rejoin's 3 s is tracked: ≥ (10 − 3) s at 100 Hz.
    assert!(
        s.metrics.track_steps >= 690,
        "{} track steps",
        s.metrics.track_steps
    );
    assert!(s.metrics.rms() < 0.2, "RMS {}", s.metrics.rms());
}

#[test]
fn a_2s_blackout_mid_track_is_ridden_through_and_resumed() {
    blackout_resumes(2.0);
}

#[test]
fn a_single_300ms_gap_is_ridden_through_and_resumed() {
    blackout_resumes(0.3);
}

/// The bridge's link (a TCP "serial port") pulled out 5 s after arming (2 s into the circle)
/// for `out` vehicle s and plugged back in: with `link.reconnect` the port is reopened, the gap
/// ridden through and the plan resumed, as for a blackout; the vehicle is never abandoned.
async fn fly_unplugged(
    out: f64,
) -> (
    anyhow::Result<adp_bridge::app::Summary>,
    FakeLog,
    crate::util::cable::CableLog,
) {
    let opts = FakeOpts::default();
    let speed = opts.speed;
    let cable = crate::util::cable::Cable::start().await;
    let fake = Fake::start(cable.vehicle_port, opts).await;
    let mut cfg = track_config();
    cfg.time_scale = speed;
    cfg.connect = format!("tcpout:127.0.0.1:{}", cable.port);
    cfg.link.reconnect = true;
    let conn = connect_tcp(cable.port).await;
    let cfg = adp_bridge::app::Config::try_from(cfg).unwrap();
    let flog = fake.log.clone();
    let pull = async {
        while flog.lock().unwrap().armed_at.is_none() {
            tokio::time::sleep(Duration::from_millis(5)).await;
        }
        tokio::time::sleep(Duration::from_secs_f64(5.0 / speed)).await;
        cable.unplug(Duration::from_secs_f64(out / speed));
        std::future::pending::<()>().await
    };
    let run = adp_bridge::app::run_on(cfg, conn, std::future::pending::<()>());
    let r = tokio::time::timeout(Duration::from_secs(60), async {
        tokio::select! {
            r = run => r,
            () = pull => unreachable!(),
        }
    })
    .await
    .expect("bridge run timed out");
    let clog = cable.log.lock().unwrap().clone();
    (r, fake.stop().await, clog)
}

#[test]
fn an_unplugged_link_is_reopened_ridden_through_and_resumed() {
    let (r, log, cable) = rt().block_on(fly_unplugged(0.3));
    let s = r.unwrap_or_else(|e| panic!("the flight failed: {e:#}"));
    assert_eq!((cable.unplugs, cable.connections), (1, 2), "{cable:?}");
    assert!(cable.lost_frames > 0, "{cable:?}");
    assert_one_gap_resumed(&s, &log);
    assert!(s.metrics.rms() < 0.2, "RMS {}", s.metrics.rms());
}

#[test]
fn an_unplugged_link_that_stays_out_lands_when_it_returns() {
    // Out for 20 s: longer than mission.resume_within_s (10 s), shorter than the reopening's
    // budget (link.connect_timeout_s, 30 s). The vehicle is landed once the port opens again.
    let (r, log, cable) = rt().block_on(fly_unplugged(20.0));
    let e = err_text(&r);
    println!("{e}");
    assert_eq!((cable.unplugs, cable.connections), (1, 2), "{cable:?}");
    assert!(e.contains("not back within"), "{e}");
    assert!(e.contains("LAND; landed and disarmed"), "{e}");
    assert!(!log.armed, "disarmed");
    assert_eq!(log.set_modes(6.0, 0.0), 1, "OFFBOARD never re-entered");
}

#[test]
fn a_30s_blackout_lands_the_vehicle_when_the_link_returns() {
    let opts = FakeOpts {
        blackout: Some((5.0, 30.0)),
        ..Default::default()
    };
    let (r, log) = rt().block_on(fly_fake(track_config(), opts, None));
    let e = err_text(&r);
    println!("{e}");
    assert!(
        e.contains("stale telemetry") && e.contains("not back within"),
        "{e}"
    );
    assert!(e.contains("LAND; landed and disarmed"), "{e}");
    assert!(!log.armed, "disarmed");
    let back = log.armed_at.unwrap() + 35.0 / 5.0;
    let lands = log.commands_of(21);
    assert!(!lands.is_empty(), "NAV_LAND commanded");
    let first_land = log
        .commands
        .iter()
        .find(|(_, c)| c.command as u32 == 21)
        .map(|(t, _)| *t)
        .unwrap();
    assert!(
        first_land >= back && first_land < back + 2.0 / 5.0,
        "LAND {:.2} s (vehicle) after the link returned",
        (first_land - back) * 5.0
    );
    assert_eq!(log.set_modes(6.0, 0.0), 1, "OFFBOARD never re-entered");
    assert_eq!(log.commands_of(400).len(), 1, "never re-armed");
}

#[test]
fn a_10hz_position_link_flies() {
    // Positions and attitude at 10 Hz: the stale limit follows the measured period (5 × 100 ms,
    // the default 200 ms would trip on every lost sample) and the loop steps at 0.1 s (the
    // default dt clamp, 100 ms; with the old 50 ms one this flew with RMS 0.95 m).
    let opts = FakeOpts {
        position_every: 10,
        ..Default::default()
    };
    let (r, log) = rt().block_on(fly_fake(track_config(), opts, None));
    let s = r.unwrap_or_else(|e| panic!("10 Hz link: {e:#}"));
    s.print();
    assert_eq!(s.outcome, Outcome::Completed);
    assert!(s.timeline.gaps.is_empty(), "{:?}", s.timeline.gaps);
    assert!(!log.armed);
    assert!(s.metrics.rms() < 0.1, "RMS {}", s.metrics.rms());
}

#[test]
fn heartbeat_loss_stops_and_reacquires_without_rearming() {
    let opts = FakeOpts {
        heartbeat_gap: Some((1.0, 5.0)),
        ..Default::default()
    };
    let (r, log) = rt().block_on(fly_fake(quick_config(5.0), opts, None));
    let e = err_text(&r);
    assert!(e.contains("heartbeat lost"), "{e}");
    assert_eq!(
        log.commands_of(400).len(),
        1,
        "armed exactly once, never re-armed"
    );
    assert_eq!(log.set_modes(6.0, 0.0), 1, "OFFBOARD not re-entered");
    assert_eq!(
        log.commands_of(21).len(),
        1,
        "land commanded after re-acquiring"
    );
    let armed_at = log.armed_at.unwrap();
    // streaming stopped during the gap (1 s after arming + 3 s timeout, vehicle time)
    let gap_mid = armed_at + (1.0 + 4.5) / 5.0;
    assert!(
        !log.setpoints.iter().any(|s| (s.0 - gap_mid).abs() < 0.1),
        "no setpoints while the heartbeat is lost"
    );
}

#[test]
fn non_finite_state_commands_hold() {
    let opts = FakeOpts {
        nan_after: Some(1.5),
        ..Default::default()
    };
    let (r, log) = rt().block_on(fly_fake(quick_config(5.0), opts, None));
    let e = err_text(&r);
    assert!(e.contains("non-finite"), "{e}");
    assert!(log.set_modes(4.0, 3.0) >= 1);
    assert!(
        log.setpoints
            .iter()
            .all(|s| s.2.q.iter().all(|c| c.is_finite()) && s.2.thrust.is_finite())
    );
}

#[test]
fn geofence_breach_commands_hold_then_lands() {
    // The plan (a hover 3 m above the origin) lies inside the fence, so it is accepted; then
    // the vehicle is pushed 8 m north, past the fence's 5 m: HOLD at once, then the end action.
    let mut cfg = quick_config(5.0);
    cfg.geofence.max = [5.0, 5.0, 30.0];
    let opts = FakeOpts {
        position_jump_after: Some((2.0, [8.0, 0.0, 0.0])),
        ..Default::default()
    };
    let (r, log) = rt().block_on(fly_fake(cfg, opts, None));
    let e = err_text(&r);
    assert!(e.contains("geofence breach"), "{e}");
    assert!(e.contains("LAND; landed and disarmed"), "{e}");
    assert!(log.set_modes(4.0, 3.0) >= 1, "HOLD first");
    assert_eq!(log.commands_of(21).len(), 1, "then LAND");
    assert!(!log.armed && log.mode == LAND);
    let breach = log.armed_at.unwrap() + 2.0 / 5.0;
    let after = log.setpoints.iter().filter(|s| s.0 > breach + 0.05).count();
    assert_eq!(after, 0, "no setpoint once the vehicle is outside");
}

#[test]
fn a_plan_that_leaves_the_geofence_is_refused_before_arming() {
    // Hover at 3 m but the fence ends at 2 m: refused at validation, nothing sent.
    let mut cfg = quick_config(5.0);
    cfg.geofence.max = [40.0, 40.0, 2.0];
    let (r, log) = rt().block_on(fly_fake(cfg, FakeOpts::default(), None));
    let e = err_text(&r);
    assert!(e.contains("geofence"), "{e}");
    assert!(log.commands.is_empty() && log.setpoints.is_empty());
}

#[test]
fn vehicle_reboot_stops_the_controller() {
    let opts = FakeOpts {
        reboot_after: Some(1.5),
        ..Default::default()
    };
    let (r, log) = rt().block_on(fly_fake(quick_config(5.0), opts, None));
    let e = err_text(&r);
    assert!(e.contains("rebooted"), "{e}");
    assert!(log.set_modes(4.0, 3.0) >= 1);
}

#[test]
fn tilt_and_thrust_limits_hold_in_every_setpoint() {
    let mut cfg = quick_config(5.0);
    cfg.mission.trajectory = "circle".into();
    cfg.mission.circle_radius = 3.0;
    cfg.mission.circle_period = 5.0; // 3.8 m/s, 4.7 m/s² centripetal: beyond a 10° tilt
    cfg.mission.duration_s = Some(3.0);
    cfg.vehicle.max_tilt_deg = 10.0;
    cfg.vehicle.max_thrust_n = Some(24.0); // hover is 19.6 N, full scale 39.2 N
    cfg.geofence.enabled = false;
    // The plan is beyond the vehicle by design, the whole track at the tilt limit: the
    // stability guard would hold it after `guard.max_run_s` (its own tests: tests/guard.rs).
    // Here the allocation's limits are under test, in every setpoint.
    cfg.guard.enabled = false;
    let (r, log) = rt().block_on(fly_fake(cfg, FakeOpts::default(), None));
    let s = r.expect("flight");
    assert!(s.metrics.tilt_limited > 0, "the limit was exercised");
    let max_thrust = 24.0 / 39.2 + 1e-5;
    for (_, _, sp) in &log.setpoints {
        assert!(
            tilt_of(sp.q) <= 10f64.to_radians() + 1e-4,
            "tilt {}",
            tilt_of(sp.q).to_degrees()
        );
        assert!(
            sp.thrust >= 0.0 && (sp.thrust as f64) <= max_thrust,
            "thrust {}",
            sp.thrust
        );
    }
}

#[test]
fn second_autopilot_on_the_link_is_ignored() {
    let opts = FakeOpts {
        second_autopilot: true,
        ..Default::default()
    };
    let (r, log) = rt().block_on(fly_fake(quick_config(5.0), opts, None));
    let s = r.expect("flight");
    assert_eq!(s.outcome, Outcome::Completed);
    assert!(s.metrics.rms() < 0.2);
    assert!(log.commands.iter().all(|(_, c)| c.target_system == 1));
    assert!(log.setpoints.iter().all(|(_, _, sp)| sp.target_system == 1));
}

#[test]
fn a_foreign_armed_autopilot_heard_first_is_never_locked_onto() {
    // sysid 42 says it is PX4, armed, in OFFBOARD, at 10 Hz, from before the bridge starts.
    // Without target_sysid: refused, naming both, nothing sent to anyone.
    let (r, log, foreign) = rt().block_on(fly_fake_full(
        quick_config(5.0),
        FakeOpts::default(),
        None,
        Some(42),
        None,
    ));
    let e = err_text(&r);
    println!("refused: {e}");
    assert!(e.contains("several autopilots"), "{e}");
    assert!(
        e.contains("sysid 1 (PX4") && e.contains("sysid 42 (PX4"),
        "{e}"
    );
    assert!(e.contains("target_sysid"), "{e}");
    assert!(foreign.heartbeats_sent >= 10, "{foreign:?}");
    assert_eq!(foreign.received, 0, "the bridge sent something to sysid 42");
    assert!(log.commands.is_empty() && log.setpoints.is_empty());

    // With target_sysid = 1: the real vehicle is flown, sysid 42 gets nothing.
    let mut cfg = quick_config(5.0);
    cfg.target_sysid = Some(1);
    let (r, log, foreign) = rt().block_on(fly_fake_full(
        cfg,
        FakeOpts::default(),
        None,
        Some(42),
        None,
    ));
    let s = r.expect("flight with target_sysid");
    assert_eq!(s.outcome, Outcome::Completed);
    assert!(!s.armed_at_end && !log.armed, "landed and disarmed");
    assert!(foreign.heartbeats_sent > 100, "{foreign:?}");
    assert_eq!(foreign.received, 0, "the bridge sent something to sysid 42");
    assert!(log.commands.iter().all(|(_, c)| c.target_system == 1));
    assert!(log.setpoints.iter().all(|(_, _, sp)| sp.target_system == 1));
    assert!(
        s.link.rx_foreign_addr > 0,
        "the foreign's datagrams were refused"
    );
}

#[test]
fn a_panic_in_the_control_task_triggers_the_failsafe_path() {
    // The control task panics 1.5 s into the flight: nothing streams any more; the supervisor
    // sees the task end, commands HOLD, then the end action; the failed flight has a summary.
    let (r, log, _) = rt().block_on(fly_fake_full(
        quick_config(5.0),
        FakeOpts::default(),
        None,
        None,
        Some(1.5),
    ));
    let e = r.expect_err("a failed flight");
    let text = format!("{e:#}");
    assert!(
        text.contains("the control task panicked: injected fault in the control task"),
        "{text}"
    );
    assert!(text.contains("LAND; landed and disarmed"), "{text}");
    assert!(log.set_modes(4.0, 3.0) >= 1, "HOLD");
    assert_eq!(log.commands_of(21).len(), 1, "LAND");
    assert!(!log.armed);
    let s = adp_bridge::app::FlightFailed::summary_of(&e).expect("the failed flight's summary");
    assert_eq!(s.outcome, Outcome::Failed);
    assert!(!s.armed_at_end);
    let armed = log.armed_at.unwrap();
    let panic_at = armed + 1.5 / 5.0;
    let late = log
        .setpoints
        .iter()
        .filter(|s| s.0 > panic_at + 0.02)
        .count();
    assert_eq!(late, 0, "setpoints after the control task died");
}

#[test]
fn ctrl_c_mid_flight_lands_completes_the_log_and_exits_ok() {
    let dir = temp_dir("ctrlc-fake");
    let mut cfg = quick_config(5.0);
    cfg.mission.duration_s = Some(30.0);
    cfg.log = Some(dir.join("flight.csv"));
    let (r, log) = rt().block_on(fly_fake(cfg, FakeOpts::default(), Some(4.0)));
    let s = r.expect("interrupted flight is not an error");
    assert_eq!(s.outcome, Outcome::Interrupted(EndAction::Land));
    assert_eq!(log.commands_of(21).len(), 1, "NAV_LAND sent");
    let d = adp_bridge::offline::flightlog::read(&dir.join("flight.csv")).unwrap();
    assert_eq!(d.len() as u64, s.log_rows, "every row written");
    assert!(d.len() > 100);
    std::fs::remove_dir_all(dir).ok();
}

#[test]
fn ctrl_c_with_hold_configured_commands_hold() {
    let mut cfg = quick_config(5.0);
    cfg.mission.duration_s = Some(30.0);
    cfg.mission.on_shutdown = EndAction::Hold;
    let (r, log) = rt().block_on(fly_fake(cfg, FakeOpts::default(), Some(4.0)));
    assert_eq!(r.unwrap().outcome, Outcome::Interrupted(EndAction::Hold));
    assert!(log.set_modes(4.0, 3.0) >= 1);
    assert!(log.commands_of(21).is_empty());
}

#[test]
fn ardupilot_profile_flies_guided_nogps_with_thrust_as_thrust() {
    let mut cfg = quick_config(5.0);
    cfg.profile = adp_bridge::link::Profile::Ardupilot;
    let opts = FakeOpts {
        ardupilot_guid_options: Some(8.0),
        ..Default::default()
    };
    let (r, log) = rt().block_on(fly_fake(cfg, opts, None));
    let s = r.expect("flight");
    assert_eq!(s.outcome, Outcome::Completed);
    assert!(!s.armed_at_end);
    assert_eq!(log.set_modes(20.0, 0.0), 1, "GUIDED_NOGPS requested");
    assert_eq!(log.set_modes(9.0, 0.0), 1, "LAND by mode");
    assert!(log.commands_of(21).is_empty(), "no NAV_LAND on ArduPilot");
    // ArduPilot SITL traps the floating-point exception of a NaN parameter: none is sent.
    assert!(log.commands.len() >= 6);
    for (_, c) in &log.commands {
        let p = [
            c.param1, c.param2, c.param3, c.param4, c.param5, c.param6, c.param7,
        ];
        assert!(p.iter().all(|x| x.is_finite()), "{c:?}");
    }
}

#[test]
fn ardupilot_profile_refuses_without_thrust_as_thrust() {
    // The fake answers every parameter with 0.5 → GUID_OPTIONS has no bit 3.
    let mut cfg = quick_config(5.0);
    cfg.profile = adp_bridge::link::Profile::Ardupilot;
    let (r, log) = rt().block_on(fly_fake(cfg, FakeOpts::default(), None));
    let e = err_text(&r);
    assert!(e.contains("GUID_OPTIONS") && e.contains("bit 3"), "{e}");
    assert!(log.commands_of(400).is_empty(), "never armed");
}

#[test]
fn fixed_rate_trigger_flies_too() {
    let mut cfg = quick_config(5.0);
    cfg.control.trigger = adp_bridge::app::config::StepTrigger::FixedRate;
    cfg.control.rate_hz = 50.0;
    let (r, log) = rt().block_on(fly_fake(cfg, FakeOpts::default(), None));
    let s = r.expect("flight");
    assert_eq!(s.outcome, Outcome::Completed);
    assert!(s.metrics.rms() < 0.3, "RMS {}", s.metrics.rms());
    assert!(!log.setpoints.is_empty());
}

#[test]
fn pilot_mode_switch_stops_the_stream() {
    let opts = FakeOpts {
        pilot_takeover_after: Some(1.5),
        ..Default::default()
    };
    let mut cfg = quick_config(5.0);
    cfg.mission.handover_watch_s = 3.0; // the fake holds in POSCTL, armed
    let (r, log) = rt().block_on(fly_fake(cfg, opts, None));
    let s = r.expect("a hand-over is not a failure of the bridge");
    let Outcome::HandedOver(h) = &s.outcome else {
        panic!("outcome {:?}", s.outcome);
    };
    assert_eq!((h.mode.as_str(), h.from.as_str()), ("POSCTL", "OFFBOARD"));
    assert!(h.armed && h.disarmed_at.is_none(), "{h}");
    assert_eq!(h.reason, None, "the fake said nothing: {h}");
    assert_eq!(s.outcome.exit_code(), adp_bridge::app::EXIT_HANDED_OVER);
    // Streaming stops within ~a heartbeat period of the switch; no OFFBOARD re-request.
    assert_eq!(log.set_modes(6.0, 0.0), 1);
    let armed = log.armed_at.unwrap();
    let switch = armed + 1.5 / 5.0;
    let late = log.setpoints.iter().filter(|s| s.0 > switch + 0.3).count();
    assert_eq!(late, 0, "setpoints after the pilot took over");
}

/// Issue 18.4: a failsafe's hand-over names the mode and the autopilot's reason, and the bridge
/// watches until the vehicle disarms: the summary's last state is the real one.
#[test]
fn a_failsafe_hand_over_names_the_reason_and_is_watched_until_disarmed() {
    let opts = FakeOpts {
        pilot_takeover_after: Some(1.5),
        takeover_text: Some("Battery Failsafe"),
        pilot_disarms_after: Some(4.0),
        ..Default::default()
    };
    let (r, log) = rt().block_on(fly_fake(quick_config(5.0), opts, None));
    let s = r.expect("flight");
    let Outcome::HandedOver(h) = &s.outcome else {
        panic!("outcome {:?}", s.outcome);
    };
    assert_eq!(h.reason.as_deref(), Some("Battery Failsafe"), "{h}");
    assert!(h.armed, "armed at the hand-over: {h}");
    let disarmed = h.disarmed_at.expect("watched until disarmed");
    assert!(disarmed > h.at, "{h}");
    assert!(!s.armed_at_end, "the summary's final state is disarmed");
    assert_eq!(
        (log.commands_of(176).len(), log.set_modes(6.0, 0.0)),
        (1, 1),
        "OFFBOARD once, no mode commanded after the hand-over"
    );
}

#[test]
fn critic_weights_stay_within_their_bound() {
    let mut cfg = quick_config(5.0);
    cfg.mission.trajectory = "circle".into();
    cfg.mission.circle_period = 8.0;
    cfg.mission.duration_s = Some(4.0);
    cfg.controller.critic.weight_bound = 1e-4; // tiny: the projection must act
    let (r, _) = rt().block_on(fly_fake(cfg, FakeOpts::default(), None));
    let s = r.expect("flight");
    assert!(s.metrics.weight_clamps > 0, "the bound was exercised");
    assert!(s.metrics.max_weight_norm <= 1e-4 * (1.0 + 1e-9));
    let guard: Vec<String> = s.timeline.guard.iter().map(|g| g.to_string()).collect();
    assert_eq!(s.outcome, Outcome::Completed, "{guard:?}");
}

#[test]
fn heartbeat_loss_before_arming_restarts_the_preflight() {
    let opts = FakeOpts {
        heartbeat_gap_since_boot: Some((2.2, 5.0)), // after discovery locked (≈ 2 s)
        ..Default::default()
    };
    let (r, log) = rt().block_on(fly_fake(quick_config(5.0), opts, None));
    let s = r.expect("flight after re-acquiring");
    assert_eq!(s.outcome, Outcome::Completed);
    assert_eq!(
        log.commands_of(400).len(),
        1,
        "armed once, after the link came back"
    );
    let rates = log
        .commands_of(511)
        .iter()
        .filter(|c| c.param1 == 32.0)
        .count();
    assert!(rates >= 2, "pre-flight restarted (rate requests: {rates})");
}

const KEY_HEX: &str = "00112233445566778899aabbccddeeff0123456789abcdef0123456789abcdef";

fn key_bytes() -> [u8; 32] {
    let mut k = [0u8; 32];
    for (i, b) in k.iter_mut().enumerate() {
        *b = u8::from_str_radix(&KEY_HEX[2 * i..2 * i + 2], 16).unwrap();
    }
    k
}

#[test]
fn signed_link_flies_with_a_signing_vehicle() {
    let dir = temp_dir("signing-ok");
    let key = dir.join("key.hex");
    std::fs::write(&key, KEY_HEX).unwrap();
    let mut cfg = quick_config(5.0);
    cfg.link.signing_key_file = Some(key);
    cfg.link.require_signing = true;
    let opts = FakeOpts {
        signing_key: Some(key_bytes()),
        ..Default::default()
    };
    let (r, log) = rt().block_on(fly_fake(cfg, opts, None));
    assert_eq!(r.expect("signed flight").outcome, Outcome::Completed);
    assert!(
        !log.setpoints.is_empty(),
        "the signing vehicle accepted our signed setpoints"
    );
    std::fs::remove_dir_all(dir).ok();
}

#[test]
fn require_signing_ignores_an_unsigned_vehicle() {
    let dir = temp_dir("signing-unsigned");
    let key = dir.join("key.hex");
    std::fs::write(&key, KEY_HEX).unwrap();
    let mut cfg = quick_config(5.0);
    cfg.link.signing_key_file = Some(key);
    cfg.link.require_signing = true;
    cfg.link.connect_timeout_s = 2.0;
    let (r, log) = rt().block_on(fly_fake(cfg, FakeOpts::default(), None));
    let e = err_text(&r);
    assert!(e.contains("no autopilot HEARTBEAT"), "{e}");
    assert!(log.commands.is_empty());
    std::fs::remove_dir_all(dir).ok();
}

#[test]
fn bad_signing_key_file_fails_closed() {
    let dir = temp_dir("signing-bad");
    let key = dir.join("key.hex");
    std::fs::write(&key, "not a key").unwrap();
    let mut cfg = quick_config(5.0);
    cfg.link.signing_key_file = Some(key);
    let (r, _) = rt().block_on(fly_fake(cfg, FakeOpts::default(), None));
    let e = err_text(&r);
    assert!(e.contains("signing"), "{e}");
    std::fs::remove_dir_all(dir).ok();
}
