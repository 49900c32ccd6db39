//! Restarts mid-flight: the sim rebooted under the bridge (a new sim behind the same proxy:
//! its clock starts again, it is disarmed on the ground), and the bridge killed (its runtime
//! torn down, no shutdown action: `kill -9`) and started again.

use crate::util::rig as support;

use std::time::{Duration, Instant};

use crate::util::fault_proxy::{Dir, Fate};
use adp_bridge::app::EndAction;
use support::{Rig, bridge_config, demo_sim, fly_with, ids, init_tracing, spawn_sim, wall};

const SPEED: f64 = 4.0;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn sim_reboot_mid_flight_is_detected_and_not_flown() {
    init_tracing();
    let _slot = support::flight_slot().await;
    let mut rig = Rig::start(SPEED, 3, demo_sim());
    let cfg = bridge_config("paper", 10.0, EndAction::Land, SPEED);
    let climb_s = cfg.mission.climb_s;
    let conn = rig.connect().await;
    let switch = std::sync::Mutex::new(None);
    let new_sim = std::sync::Mutex::new(None);
    let r = fly_with(cfg, conn, Duration::from_secs(60), async {
        let t = rig
            .wait_truth(Duration::from_secs(30), |t| {
                t.armed && t.mode.name() == "OFFBOARD" && t.p.z > 5.0
            })
            .await
            .expect("never reached offboard flight");
        let t0 = t.time_boot_ms;
        rig.wait_truth(Duration::from_secs(30), |t| {
            f64::from(t.time_boot_ms - t0) > (climb_s + 2.0) * 1000.0
        })
        .await
        .expect("sim clock stalled");
        // The "rebooted" autopilot: a fresh sim behind the same proxy address.
        let sim2 = spawn_sim(rig.proxy.sim_side_addr(), SPEED, demo_sim());
        let deadline = Instant::now() + Duration::from_secs(5);
        while sim2.truth().is_none_or(|t| t.time_boot_ms < 300) && Instant::now() < deadline {
            tokio::time::sleep(Duration::from_millis(5)).await;
        }
        rig.proxy.set_sim(sim2.local_addr());
        *switch.lock().unwrap() = Some(Instant::now());
        *new_sim.lock().unwrap() = Some(sim2);
    })
    .await;
    let t_switch = switch.lock().unwrap().expect("switched");
    let sim2 = new_sim.lock().unwrap().take().expect("new sim");
    // Let the bridge's last commands land, then stop both sims.
    let truth2 = sim2.truth().expect("truth");
    let stats2 = sim2.stop().expect("sim2");
    let stats1 = rig.stop_sim();
    let ev = rig.proxy.events();
    let err = match r {
        Ok(s) => panic!("flight should end with a reboot error, got {s:?}"),
        Err(e) => format!("{e:#}"),
    };
    let first_new_pos = ev
        .iter()
        .filter(|e| {
            e.dir == Dir::ToBridge
                && e.fate == Fate::Forwarded
                && e.at > t_switch
                && e.msg_ids.contains(&ids::LOCAL_POSITION_NED)
        })
        .map(|e| e.at)
        .min()
        .expect("no position from the new sim");
    let to_new = |id: u32, after: Instant| {
        ev.iter()
            .filter(|e| e.dir == Dir::ToSim && e.at > after && e.msg_ids.contains(&id))
            .map(|e| e.at)
            .collect::<Vec<_>>()
    };
    let sp_after_switch = to_new(ids::SET_ATTITUDE_TARGET, t_switch).len();
    let sp_after_new_pos = to_new(
        ids::SET_ATTITUDE_TARGET,
        first_new_pos + Duration::from_millis(5),
    )
    .len();
    let hold_cmd = to_new(ids::COMMAND_LONG, t_switch).into_iter().min();
    let detect_ms = hold_cmd.map(|t| (t - first_new_pos).as_secs_f64() * 1000.0 * SPEED);
    println!(
        "sim reboot: bridge: {err}; setpoints to the new sim: {sp_after_switch} after the switch, \
         {sp_after_new_pos} after its first position reached the bridge; first command \
         {detect_ms:?} ms (vehicle) after that position; new sim: armed {}, mode {}, setpoints \
         accepted {}; old sim: failsafes {}; {}",
        truth2.armed,
        truth2.mode.name(),
        stats2.rx_setpoints,
        stats1.failsafes,
        rig.proxy.report()
    );
    assert!(err.contains("went backwards"), "unexpected error: {err}");
    assert_eq!(
        sp_after_new_pos, 0,
        "setpoints sent after the reboot was visible"
    );
    assert!(
        !truth2.armed && !stats2.final_armed,
        "the new sim was armed"
    );
    assert!(
        detect_ms.is_some_and(|d| d < 250.0),
        "reboot handling took {detect_ms:?} ms"
    );
}

/// Poll `f` every 5 ms for at most `timeout` (wall).
fn poll<T>(timeout: Duration, mut f: impl FnMut() -> Option<T>) -> Option<T> {
    let deadline = Instant::now() + timeout;
    while Instant::now() < deadline {
        if let Some(v) = f() {
            return Some(v);
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    None
}

/// A bridge on the (re-bound) port `addr`, flying `cfg` to the end, within `limit`.
async fn new_bridge(
    addr: std::net::SocketAddr,
    cfg: adp_bridge::app::RawConfig,
    limit: Duration,
) -> anyhow::Result<adp_bridge::app::Summary> {
    let sock = poll(Duration::from_secs(2), || {
        std::net::UdpSocket::bind(addr).ok()
    })
    .ok_or_else(|| anyhow::anyhow!("rebinding the bridge port {addr}"))?;
    let conn = adp_bridge::transport::connect_udp_socket(sock).await?;
    tokio::time::timeout(
        limit,
        adp_bridge::app::run_on(cfg.try_into()?, conn, std::future::pending::<()>()),
    )
    .await
    .map_err(|_| anyhow::anyhow!("the new bridge did not finish within {limit:?}"))?
}

fn runtime() -> tokio::runtime::Runtime {
    tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .expect("runtime")
}

#[test]
fn bridge_killed_mid_flight_sim_failsafe_holds_then_a_new_bridge_refuses_or_takes_over() {
    init_tracing();
    let _slot = support::flight_slot_blocking();
    let mut rig = Rig::start(SPEED, 4, demo_sim());
    let cfg = bridge_config("paper", 10.0, EndAction::Land, SPEED);
    let climb_s = cfg.mission.climb_s;
    let com_of_loss_t = demo_sim().px4.com_of_loss_t;
    let rt = runtime();
    let sock = rig.socket.take().expect("socket");
    let cfg1 = cfg.clone();
    let bridge1 = rt.spawn(async move {
        let conn = adp_bridge::transport::connect_udp_socket(sock).await?;
        adp_bridge::app::run_on(cfg1.try_into()?, conn, std::future::pending::<()>()).await
    });
    let t = poll(Duration::from_secs(30), || {
        rig.truth()
            .filter(|t| t.armed && t.mode.name() == "OFFBOARD" && t.p.z > 5.0)
    })
    .expect("never reached offboard flight");
    let t0 = t.time_boot_ms;
    poll(Duration::from_secs(30), || {
        rig.truth()
            .filter(|t| f64::from(t.time_boot_ms - t0) > (climb_s + 2.0) * 1000.0)
    })
    .expect("sim clock stalled");
    // kill -9: every task dropped where it stands, nothing sent on the way out.
    rt.shutdown_timeout(Duration::from_secs(2));
    drop(bridge1);
    let killed = Instant::now();
    let at_kill = rig.truth().expect("truth");
    let fs = poll(wall(5.0, SPEED), || {
        rig.truth()
            .filter(|t| t.mode.name() == "POSCTL")
            .map(|t| (t, Instant::now()))
    });
    let (fs, fs_seen) = fs.expect("the sim's offboard-loss failsafe never engaged");
    let last_sp = rig
        .proxy
        .events()
        .iter()
        .filter(|e| e.dir == Dir::ToSim && e.msg_ids.contains(&ids::SET_ATTITUDE_TARGET))
        .map(|e| e.at)
        .max()
        .expect("setpoints before the kill");
    // From the last setpoint the sim got to the failsafe (wall × speed; 5 ms polling).
    let failsafe_s = (fs_seen - last_sp).as_secs_f64() * SPEED;
    // 3 s of vehicle time with nobody in charge: the sim's POSCTL holds the point where the
    // failsafe engaged (it was tracking a moving reference, and the Table 1 disturbance acts).
    let mut max_dev = 0.0f64;
    let mut max_dz = 0.0f64;
    let held = poll(wall(10.0, SPEED), || {
        let t = rig.truth()?;
        max_dev = max_dev.max((t.p - fs.p).norm());
        max_dz = max_dz.max((t.p.z - fs.p.z).abs());
        (f64::from(t.time_boot_ms - fs.time_boot_ms) > 3000.0).then_some(t)
    })
    .expect("sim clock stalled");
    let sp_after_kill = |after: Instant| {
        rig.proxy
            .events()
            .iter()
            .filter(|e| {
                e.dir == Dir::ToSim && e.at > after && e.msg_ids.contains(&ids::SET_ATTITUDE_TARGET)
            })
            .count()
    };
    let zombie_sp = sp_after_kill(killed);

    // A new bridge on the same port.
    let restarted = Instant::now();
    let rt2 = runtime();
    let r2 = rt2.block_on(new_bridge(rig.bridge_addr, cfg, Duration::from_secs(30)));
    drop(rt2);
    let after = rig.truth().expect("truth");
    let new_sp = sp_after_kill(restarted);
    let err = match r2 {
        Ok(s) => format!("completed: {:?}", s.outcome),
        Err(e) => format!("{e:#}"),
    };

    // A third bridge, configured to take over (`mission.takeover_armed`): it streams its own
    // setpoints from where the vehicle holds, switches to OFFBOARD without re-arming, flies a
    // short hover and lands.
    let mut cfg3 = bridge_config("hover", 4.0, EndAction::Land, SPEED);
    cfg3.mission.takeover_armed = true;
    let z_hold = after.p.z;
    let took_over_at = Instant::now();
    let rt3 = runtime();
    let bridge3 = rt3.spawn(new_bridge(rig.bridge_addr, cfg3, Duration::from_secs(60)));
    // Watch the vehicle through the switch: an idle (zero-thrust) stream would drop it.
    let mut min_z_switch = f64::INFINITY;
    let mut offboard_at = None;
    while !bridge3.is_finished() {
        if let Some(t) = rig.truth() {
            if offboard_at.is_none() && t.mode.name() == "OFFBOARD" {
                offboard_at = Some(t.time_boot_ms);
            }
            let in_switch = offboard_at.is_none_or(|t0| t.time_boot_ms < t0 + 2000);
            if in_switch {
                min_z_switch = min_z_switch.min(t.p.z);
            }
        }
        std::thread::sleep(Duration::from_millis(2));
    }
    let r3 = rt3.block_on(bridge3).expect("bridge task");
    drop(rt3);
    // The truth lags the sim's own HEARTBEAT by up to one loop (see faults_link's blackout
    // test): give it a moment to show the disarm the bridge saw.
    let t_end = Instant::now() + Duration::from_secs(2);
    while rig.truth().is_some_and(|t| t.armed) && Instant::now() < t_end {
        std::thread::sleep(Duration::from_millis(2));
    }
    let end = rig.truth().expect("truth");
    let takeover_sp = sp_after_kill(took_over_at);
    let sim = rig.stop_sim();
    let (r3_text, r3_rms) = match &r3 {
        Ok(s) => (
            format!(
                "completed: {:?}, armed at end {}, landed {:?}",
                s.outcome, s.armed_at_end, s.landed_at_end
            ),
            s.metrics.rms(),
        ),
        Err(e) => (format!("{e:#}"), f64::NAN),
    };
    println!(
        "bridge killed at z {:.2} m: sim failsafe {} after {failsafe_s:.2} s (COM_OF_LOSS_T \
         {com_of_loss_t} s), max distance from the hold point over 3 s {max_dev:.2} m (altitude {max_dz:.2} m), speed \
         after {:.2} m/s, setpoints after the kill {zombie_sp}; \
         new bridge (default config): {err}; its setpoints {new_sp}; vehicle after: mode {}, armed {}, z {:.2} m; \
         taking-over bridge: {r3_text}, RMS {r3_rms:.3} m, {takeover_sp} setpoints, lowest \
         altitude through the switch {min_z_switch:.2} m (held at {z_hold:.2} m), vehicle at \
         the end: mode {}, armed {}, z {:.2} m; sim failsafes {}; {}",
        at_kill.p.z,
        fs.mode.name(),
        held.v.norm(),
        after.mode.name(),
        after.armed,
        after.p.z,
        end.mode.name(),
        end.armed,
        end.p.z,
        sim.failsafes,
        rig.proxy.report()
    );
    assert_eq!(zombie_sp, 0, "setpoints after the bridge was killed");
    assert!(
        failsafe_s >= com_of_loss_t - 0.02 && failsafe_s <= com_of_loss_t + 0.3,
        "failsafe after {failsafe_s:.2} s"
    );
    assert!(
        max_dev < 2.0 && max_dz < 0.5,
        "vehicle wandered {max_dev:.2} m (altitude {max_dz:.2} m) in POSCTL"
    );
    // By default a new bridge must not fly a vehicle it did not arm: it refuses, sends no
    // setpoint, and leaves it holding (POSCTL, or AUTO_LOITER if it commanded hold).
    assert!(
        err.contains("already armed"),
        "new bridge did not refuse: {err}"
    );
    assert_eq!(new_sp, 0, "the new bridge streamed setpoints");
    // (The new bridge listens 1.5 s for autopilots before it locks on, `link::discovery`, then
    // commands HOLD: the vehicle is still armed at its altitude, within a braking distance of
    // the failsafe point; it may still be settling from the speed it had when the bridge died.)
    assert!(
        after.armed && (after.p - fs.p).norm() < 3.0 && (after.p.z - fs.p.z).abs() < 0.5,
        "vehicle not holding: {:.2} m from the failsafe point ({:.2} m in altitude), {:.2} m/s",
        (after.p - fs.p).norm(),
        after.p.z - fs.p.z,
        after.v.norm()
    );
    assert!(matches!(after.mode.name(), "POSCTL" | "AUTO_LOITER"));
    // Configured to take over, it does so cleanly: OFFBOARD without a dip, the flight flown,
    // landed and disarmed, and no further failsafe.
    let s3 = r3.unwrap_or_else(|e| panic!("takeover failed: {e:#}"));
    assert!(offboard_at.is_some(), "never switched to OFFBOARD");
    assert!(takeover_sp > 50, "{takeover_sp} setpoints");
    assert!(
        min_z_switch > z_hold - 0.3,
        "the vehicle dropped to {min_z_switch:.2} m (from {z_hold:.2} m) at the takeover"
    );
    assert!(s3.metrics.rms() < 0.3, "RMS {:.3} m", s3.metrics.rms());
    assert!(!end.armed && end.p.z < 0.1, "not landed and disarmed");
    assert_eq!(sim.failsafes, 1, "a failsafe during the takeover");
}
