//! In-process protocol tests of the emulated PX4 state machine: no sockets, the test is the
//! ground station (sysid 245 / compid 190, like MAVSDK) and owns the clock.
#![allow(deprecated)] // PING is deprecated in common.xml but PX4 and MAVSDK use it.

use adp_sim::codec::{encode_v1, encode_v2};
use adp_sim::config::SimConfig;
use adp_sim::vehicle::{Mode, Outgoing, Route, Vehicle};
use mavlink::MavHeader;
use mavlink::dialects::common::*;
use nalgebra::UnitQuaternion;

#[path = "protocol/missions.rs"]
mod missions;
#[path = "protocol/navigation.rs"]
mod navigation;

const GCS: MavHeader = MavHeader {
    system_id: 245,
    component_id: 190,
    sequence: 0,
};
const OFFBOARD: u32 = 393_216;
const POSCTL: u32 = 196_608;
const LOITER: u32 = 50_593_792;

struct Gcs {
    v: Vehicle,
    t: f64,
    out: Vec<Outgoing>,
}

impl Gcs {
    fn new(cfg: SimConfig) -> Self {
        Gcs {
            v: Vehicle::new(cfg).unwrap(),
            t: 0.0,
            out: Vec::new(),
        }
    }

    fn ground() -> Self {
        Self::new(SimConfig::ideal())
    }

    /// Airborne at 10 m, armed, holding in POSCTL.
    fn airborne() -> Self {
        let mut cfg = SimConfig::ideal();
        cfg.initial.position = [0.0, 0.0, 10.0];
        cfg.armed = true;
        cfg.mode = adp_sim::config::InitialMode::Posctl;
        Self::new(cfg)
    }

    fn advance(&mut self, secs: f64) {
        self.t += secs;
        let o = self.v.tick(self.t);
        self.out.extend(o);
    }

    fn send(&mut self, msg: MavMessage) -> Vec<Outgoing> {
        self.send_as(GCS, msg)
    }

    fn send_as(&mut self, h: MavHeader, msg: MavMessage) -> Vec<Outgoing> {
        let o = self.v.handle_message(self.t, &h, &msg);
        self.out.extend(o.clone());
        o
    }

    fn command(&mut self, cmd: MavCmd, p: [f32; 7]) -> Option<COMMAND_ACK_DATA> {
        self.command_to(1, cmd, p)
    }

    // Deliberately not `adp_bridge::link::messages`' COMMAND_LONG builder: adp-sim and its
    // tests never depend on adp-bridge (a shared bug would cancel out end to end).
    fn command_to(&mut self, target: u8, cmd: MavCmd, p: [f32; 7]) -> Option<COMMAND_ACK_DATA> {
        let o = self.send(MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
            param1: p[0],
            param2: p[1],
            param3: p[2],
            param4: p[3],
            param5: p[4],
            param6: p[5],
            param7: p[6],
            command: cmd,
            target_system: target,
            target_component: 1,
            confirmation: 0,
        }));
        let acks: Vec<_> = o
            .iter()
            .filter_map(|x| match &x.msg {
                MavMessage::COMMAND_ACK(a) if a.command == cmd => Some((x.route, a.clone())),
                _ => None,
            })
            .collect();
        assert!(acks.len() <= 1, "one ACK per command");
        acks.into_iter()
            .map(|(route, a)| {
                assert_eq!(route, Route::Reply, "ACKs go to the requester");
                assert_eq!((a.target_system, a.target_component), (245, 190));
                a
            })
            .next()
    }

    fn arm(&mut self, arm: bool) -> MavResult {
        let p1 = if arm { 1.0 } else { 0.0 };
        self.command(
            MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
            [p1, f32::NAN, 0.0, 0.0, 0.0, 0.0, 0.0],
        )
        .unwrap()
        .result
    }

    fn set_mode(&mut self, main: u8, sub: u8) -> MavResult {
        self.command(
            MavCmd::MAV_CMD_DO_SET_MODE,
            [1.0, f32::from(main), f32::from(sub), 0.0, 0.0, 0.0, 0.0],
        )
        .unwrap()
        .result
    }

    fn position_setpoint(&mut self, north: f32, east: f32, down: f32) {
        self.send(MavMessage::SET_POSITION_TARGET_LOCAL_NED(
            SET_POSITION_TARGET_LOCAL_NED_DATA {
                time_boot_ms: 0,
                x: north,
                y: east,
                z: down,
                yaw: 0.0,
                type_mask: PositionTargetTypemask::from_bits_retain(2552),
                target_system: 1,
                target_component: 1,
                coordinate_frame: MavFrame::MAV_FRAME_LOCAL_NED,
                ..Default::default()
            },
        ));
    }

    fn attitude_setpoint(&mut self, q_ned_frd: UnitQuaternion<f64>, thrust: f32) {
        self.send(MavMessage::SET_ATTITUDE_TARGET(SET_ATTITUDE_TARGET_DATA {
            time_boot_ms: 0,
            q: [
                q_ned_frd.w as f32,
                q_ned_frd.i as f32,
                q_ned_frd.j as f32,
                q_ned_frd.k as f32,
            ],
            thrust,
            target_system: 1,
            target_component: 1,
            type_mask: AttitudeTargetTypemask::from_bits_retain(7),
            ..Default::default()
        }));
    }

    /// Streams a position-hold setpoint at `hz` for `secs`.
    fn stream(&mut self, secs: f64, hz: f64, ned: [f32; 3]) {
        let n = (secs * hz).round() as usize;
        for _ in 0..n {
            self.position_setpoint(ned[0], ned[1], ned[2]);
            self.advance(1.0 / hz);
        }
    }

    fn last_heartbeat(&self) -> HEARTBEAT_DATA {
        self.out
            .iter()
            .rev()
            .find_map(|o| match &o.msg {
                MavMessage::HEARTBEAT(h) => Some(h.clone()),
                _ => None,
            })
            .expect("a heartbeat")
    }

    fn last_local_position(&self) -> LOCAL_POSITION_NED_DATA {
        self.out
            .iter()
            .rev()
            .find_map(|o| match &o.msg {
                MavMessage::LOCAL_POSITION_NED(p) => Some(p.clone()),
                _ => None,
            })
            .expect("a LOCAL_POSITION_NED")
    }

    fn count(&self, id: u32, since: usize) -> usize {
        self.out[since..]
            .iter()
            .filter(|o| mavlink::Message::message_id(&o.msg) == id)
            .count()
    }
}

#[test]
fn heartbeat_is_px4s_at_1_hz() {
    let mut g = Gcs::ground();
    g.advance(10.0);
    assert!((10..=11).contains(&g.count(0, 0)));
    let h = g.last_heartbeat();
    assert_eq!(h.mavtype, MavType::MAV_TYPE_QUADROTOR);
    assert_eq!(h.autopilot, MavAutopilot::MAV_AUTOPILOT_PX4);
    assert_eq!(h.custom_mode, LOITER);
    assert_eq!(h.base_mode.bits(), 29);
    assert_eq!(h.system_status, MavState::MAV_STATE_STANDBY);
    assert_eq!(h.mavlink_version, 3);
    assert_eq!(g.v.header().system_id, 1);
    assert_eq!(g.v.header().component_id, 1);
}

#[test]
fn armed_offboard_is_refused_without_setpoints_and_accepted_after_a_1s_10hz_stream() {
    let mut g = Gcs::ground();
    g.advance(1.0);
    assert_eq!(g.arm(true), MavResult::MAV_RESULT_ACCEPTED);
    assert_eq!(g.set_mode(6, 0), MavResult::MAV_RESULT_TEMPORARILY_REJECTED);
    assert_eq!(g.v.mode(), Mode::AutoLoiter);
    g.stream(1.0, 10.0, [0.0, 0.0, -2.0]);
    assert_eq!(g.set_mode(6, 0), MavResult::MAV_RESULT_ACCEPTED);
    // The HEARTBEAT shows it at once (an extra one is sent on the change).
    let h = g.last_heartbeat();
    assert_eq!(h.custom_mode, OFFBOARD);
    assert_eq!(h.base_mode.bits(), 17 | 128);
    assert_eq!(h.system_status, MavState::MAV_STATE_ACTIVE);
    // And the setpoint is used: it climbs to 2 m.
    g.stream(6.0, 10.0, [0.0, 0.0, -2.0]);
    let p = g.last_local_position();
    assert!((p.z + 2.0).abs() < 0.2, "z {}", p.z);
}

#[test]
fn disarmed_offboard_mode_is_accepted_and_arming_refused_until_a_stream_exists() {
    let mut g = Gcs::ground();
    g.advance(1.0);
    assert_eq!(g.set_mode(6, 0), MavResult::MAV_RESULT_ACCEPTED);
    assert_eq!(g.last_heartbeat().custom_mode, OFFBOARD);
    assert_eq!(g.arm(true), MavResult::MAV_RESULT_TEMPORARILY_REJECTED);
    assert!(!g.v.armed());
    g.stream(1.0, 10.0, [0.0, 0.0, 0.0]);
    assert_eq!(g.arm(true), MavResult::MAV_RESULT_ACCEPTED);
    assert!(g.v.armed());
}

#[test]
fn offboard_loss_fails_safe_to_posctl_about_1s_after_the_stream_stops() {
    let mut g = Gcs::airborne();
    g.stream(1.0, 10.0, [0.0, 0.0, -10.0]);
    assert_eq!(g.set_mode(6, 0), MavResult::MAV_RESULT_ACCEPTED);
    g.stream(2.0, 10.0, [0.0, 0.0, -10.0]);
    // The stream stops now (the last setpoint was sent 0.1 s ago).
    g.advance(0.8);
    assert_eq!(
        g.v.mode(),
        Mode::Offboard,
        "still OFFBOARD 0.9 s after the last setpoint"
    );
    g.advance(0.3);
    assert_eq!(
        g.v.mode(),
        Mode::Posctl,
        "POSCTL 1.2 s after the last setpoint"
    );
    let h = g.last_heartbeat();
    assert_eq!(h.custom_mode, POSCTL);
    assert_eq!(h.base_mode.bits(), 81 | 128);
    assert_eq!(h.system_status, MavState::MAV_STATE_CRITICAL);
    // POSCTL holds position and does not return to OFFBOARD by itself.
    let before = g.last_local_position();
    g.advance(5.0);
    let after = g.last_local_position();
    let drift = ((after.x - before.x).powi(2)
        + (after.y - before.y).powi(2)
        + (after.z - before.z).powi(2))
    .sqrt();
    assert!(drift < 0.3, "drift {drift}");
    assert_eq!(g.v.mode(), Mode::Posctl);
    // A new stream does not bring it back either.
    g.stream(1.5, 10.0, [0.0, 0.0, -10.0]);
    assert_eq!(g.v.mode(), Mode::Posctl);
}

#[test]
fn arming_and_disarming_are_acknowledged() {
    let mut g = Gcs::ground();
    assert_eq!(g.arm(true), MavResult::MAV_RESULT_ACCEPTED);
    assert!(g.v.armed());
    assert!(g.last_heartbeat().base_mode.bits() & 128 != 0);
    assert_eq!(g.last_heartbeat().system_status, MavState::MAV_STATE_ACTIVE);
    assert_eq!(g.arm(false), MavResult::MAV_RESULT_ACCEPTED);
    assert!(!g.v.armed());
    let bad = g
        .command(
            MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
            [2.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        )
        .unwrap();
    assert_eq!(bad.result, MavResult::MAV_RESULT_UNSUPPORTED);
    // In the air: a plain disarm is refused, the forced one (21196) is accepted.
    let mut a = Gcs::airborne();
    a.advance(0.5);
    assert_eq!(a.arm(false), MavResult::MAV_RESULT_TEMPORARILY_REJECTED);
    let forced = a
        .command(
            MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
            [0.0, 21196.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        )
        .unwrap();
    assert_eq!(forced.result, MavResult::MAV_RESULT_ACCEPTED);
    assert!(!a.v.armed());
}

#[test]
fn unknown_command_is_unsupported_never_silence() {
    let mut g = Gcs::ground();
    let a = g.command(MavCmd::MAV_CMD_USER_1, [0.0; 7]).expect("an ACK");
    assert_eq!(a.result, MavResult::MAV_RESULT_UNSUPPORTED);
    let a = g
        .command(MavCmd::MAV_CMD_DO_SET_SERVO, [0.0; 7])
        .expect("an ACK");
    assert_eq!(a.result, MavResult::MAV_RESULT_UNSUPPORTED);
}

#[test]
fn foreign_sysid_traffic_is_counted_and_ignored() {
    let mut g = Gcs::ground();
    assert!(
        g.command_to(
            2,
            MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
            [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
        )
        .is_none()
    );
    assert!(!g.v.armed());
    // Setpoints to system 2 are not proof of life for us.
    assert_eq!(g.set_mode(6, 0), MavResult::MAV_RESULT_ACCEPTED);
    for _ in 0..10 {
        g.send(MavMessage::SET_POSITION_TARGET_LOCAL_NED(
            SET_POSITION_TARGET_LOCAL_NED_DATA {
                type_mask: PositionTargetTypemask::from_bits_retain(2552),
                target_system: 2,
                target_component: 1,
                coordinate_frame: MavFrame::MAV_FRAME_LOCAL_NED,
                ..Default::default()
            },
        ));
        g.advance(0.1);
    }
    assert_eq!(g.arm(true), MavResult::MAV_RESULT_TEMPORARILY_REJECTED);
    assert_eq!(g.v.stats().rx_foreign, 11);
    // Traffic claiming to be from ourselves is ignored too.
    g.send_as(
        MavHeader {
            system_id: 1,
            component_id: 1,
            sequence: 0,
        },
        MavMessage::HEARTBEAT(HEARTBEAT_DATA::default()),
    );
    assert_eq!(g.v.stats().rx_foreign, 12);
}

/// +roll (right wing down) accelerates the vehicle to the body's right, −pitch (nose down)
/// forward, as a MAVLink client sees it (NED/FRD on the wire).
#[test]
fn quaternion_roll_right_goes_right_and_pitch_down_goes_forward() {
    // (roll, pitch, yaw) NED, expected sign of (north, east) displacement.
    type Rpy = (f64, f64, f64);
    let cases: [(Rpy, (f32, f32)); 4] = [
        ((0.2, 0.0, 0.0), (0.0, 1.0)),  // facing north, roll right → east
        ((0.0, -0.2, 0.0), (1.0, 0.0)), // facing north, nose down → north
        ((0.2, 0.0, std::f64::consts::FRAC_PI_2), (-1.0, 0.0)), // facing east, roll right → south
        ((0.0, -0.2, std::f64::consts::FRAC_PI_2), (0.0, 1.0)), // facing east, nose down → east
    ];
    for ((r, p, y), (sn, se)) in cases {
        let mut g = Gcs::airborne();
        let q = UnitQuaternion::from_euler_angles(r, p, y);
        let hover = 0.5 / (r.cos() * p.cos()) as f32;
        for _ in 0..10 {
            g.attitude_setpoint(q, hover);
            g.advance(0.1);
        }
        assert_eq!(g.set_mode(6, 0), MavResult::MAV_RESULT_ACCEPTED);
        let start = g.last_local_position();
        for _ in 0..20 {
            g.attitude_setpoint(q, hover);
            g.advance(0.05);
        }
        let end = g.last_local_position();
        let (dn, de) = (end.x - start.x, end.y - start.y);
        let along = dn * sn + de * se;
        let across = (dn * se - de * sn).abs();
        assert!(
            along > 0.5 && across < 0.05 * along,
            "rpy {r} {p} {y}: moved n {dn} e {de}"
        );
        assert!(
            (end.z - start.z).abs() < 0.05,
            "height held: {}",
            end.z - start.z
        );
        // The attitude reported back is the one commanded.
        let att = g
            .out
            .iter()
            .rev()
            .find_map(|o| match &o.msg {
                MavMessage::ATTITUDE(a) => Some(a.clone()),
                _ => None,
            })
            .unwrap();
        assert!((f64::from(att.roll) - r).abs() < 1e-3 && (f64::from(att.pitch) - p).abs() < 1e-3);
        assert!((f64::from(att.yaw) - y).abs() < 1e-3);
    }
}

#[test]
fn takeoff_hold_land_and_auto_disarm() {
    let mut g = Gcs::ground();
    g.advance(1.0);
    assert_eq!(g.arm(true), MavResult::MAV_RESULT_ACCEPTED);
    let nan = f32::NAN;
    let a = g.command(MavCmd::MAV_CMD_NAV_TAKEOFF, [nan; 7]).unwrap();
    assert_eq!(a.result, MavResult::MAV_RESULT_ACCEPTED);
    assert_eq!(g.v.mode(), Mode::AutoTakeoff);
    g.advance(8.0);
    assert_eq!(g.v.mode(), Mode::AutoLoiter);
    let p = g.last_local_position();
    assert!((p.z + 2.5).abs() < 0.15, "at MIS_TAKEOFF_ALT: z {}", p.z);
    let a = g.command(MavCmd::MAV_CMD_NAV_LAND, [nan; 7]).unwrap();
    assert_eq!(a.result, MavResult::MAV_RESULT_ACCEPTED);
    // 2.5 m at 0.7 m/s ≈ 3.6 s, then COM_DISARM_LAND = 2 s.
    g.advance(4.5);
    assert!(g.v.quad().state().landed);
    assert!(g.v.armed());
    g.advance(3.0);
    assert!(!g.v.armed(), "auto-disarmed after landing");
}

#[test]
fn malformed_and_mavlink1_traffic() {
    let mut g = Gcs::ground();
    let _ =
        g.v.handle_datagram(0.0, b"\xfd\x09garbage that is not mavlink");
    let _ = g.v.handle_datagram(0.0, &[0xFE, 200, 1, 2]);
    let mut bad = encode_v2(GCS, &MavMessage::HEARTBEAT(HEARTBEAT_DATA::default()));
    let n = bad.len();
    bad[n - 2] ^= 0x55;
    let _ = g.v.handle_datagram(0.0, &bad);
    assert!(g.v.stats().rx_malformed >= 3);
    // An ARM in a MAVLink 1 frame is accepted and answered.
    let arm = MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
        param1: 1.0,
        command: MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
        target_system: 1,
        target_component: 1,
        ..Default::default()
    });
    let out = g.v.handle_datagram(0.1, &encode_v1(GCS, &arm));
    assert!(out.iter().any(|o| matches!(&o.msg, MavMessage::COMMAND_ACK(a) if a.result == MavResult::MAV_RESULT_ACCEPTED)));
    assert!(g.v.armed());
}

#[test]
fn message_interval_changes_the_rate() {
    let mut g = Gcs::ground();
    let mark = g.out.len();
    g.advance(2.0);
    let n = g.count(32, mark);
    assert!(
        (59..=61).contains(&n),
        "LOCAL_POSITION_NED default 30 Hz: {n}"
    );
    let a = g
        .command(
            MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
            [32.0, 100_000.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        )
        .unwrap();
    assert_eq!(a.result, MavResult::MAV_RESULT_ACCEPTED);
    let mark = g.out.len();
    g.advance(2.0);
    let n = g.count(32, mark);
    assert!((19..=21).contains(&n), "10 Hz: {n}");
    g.command(
        MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
        [32.0, -1.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    );
    let mark = g.out.len();
    g.advance(1.0);
    assert_eq!(g.count(32, mark), 0);
}

#[test]
fn requests_params_and_ping_are_answered() {
    let mut g = Gcs::ground();
    let a = g
        .command(
            MavCmd::MAV_CMD_REQUEST_MESSAGE,
            [148.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        )
        .unwrap();
    assert_eq!(a.result, MavResult::MAV_RESULT_ACCEPTED);
    assert!(
        g.out
            .iter()
            .any(|o| matches!(o.msg, MavMessage::AUTOPILOT_VERSION(_)))
    );
    let o = g.send(MavMessage::PARAM_SET(PARAM_SET_DATA {
        param_value: 5.0,
        target_system: 1,
        target_component: 1,
        param_id: "MIS_TAKEOFF_ALT".into(),
        param_type: MavParamType::MAV_PARAM_TYPE_REAL32,
    }));
    assert!(
        o.iter()
            .any(|x| matches!(&x.msg, MavMessage::PARAM_VALUE(p) if p.param_value == 5.0))
    );
    let o = g.send(MavMessage::PARAM_REQUEST_READ(PARAM_REQUEST_READ_DATA {
        param_index: -1,
        target_system: 1,
        target_component: 1,
        param_id: "COM_OF_LOSS_T".into(),
    }));
    assert!(
        o.iter()
            .any(|x| matches!(&x.msg, MavMessage::PARAM_VALUE(p) if p.param_value == 1.0))
    );
    let o = g.send(MavMessage::PARAM_REQUEST_LIST(PARAM_REQUEST_LIST_DATA {
        target_system: 1,
        target_component: 1,
    }));
    assert!(o.len() >= 8);
    let o = g.send(MavMessage::PING(PING_DATA {
        time_usec: 77,
        seq: 5,
        target_system: 0,
        target_component: 0,
    }));
    assert!(
        o.iter()
            .any(|x| matches!(&x.msg, MavMessage::PING(p) if p.seq == 5 && p.target_system == 245))
    );
    // Takeoff now goes to the new MIS_TAKEOFF_ALT.
    g.arm(true);
    g.command(MavCmd::MAV_CMD_NAV_TAKEOFF, [f32::NAN; 7]);
    g.advance(10.0);
    assert!((g.last_local_position().z + 5.0).abs() < 0.2);
}

#[test]
fn command_ids_outside_the_dialect_are_answered_unsupported() {
    use adp_sim::codec::encode_v2_ack_with_command;
    let mut g = Gcs::ground();
    // A COMMAND_LONG for command id 4242 (no MavCmd variant): build it by patching the bytes.
    let msg = MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
        param1: 1.0,
        command: MavCmd::MAV_CMD_USER_1,
        target_system: 1,
        target_component: 1,
        ..Default::default()
    });
    let mut buf = encode_v2(GCS, &msg);
    let len = buf[1] as usize;
    buf[10 + 28..10 + 30].copy_from_slice(&4242u16.to_le_bytes());
    let crc = mavlink::calculate_crc(&buf[1..10 + len], 152); // COMMAND_LONG CRC_EXTRA
    buf[10 + len..12 + len].copy_from_slice(&crc.to_le_bytes());
    let out = g.v.handle_datagram(0.0, &buf);
    let a = out
        .iter()
        .find(|o| o.wire_command.is_some())
        .expect("an ACK");
    assert_eq!(a.wire_command, Some(4242));
    assert_eq!(a.route, Route::Reply);
    // On the wire the ACK carries 4242 and UNSUPPORTED, with a valid CRC.
    let wire = encode_v2_ack_with_command(g.v.header(), &a.msg, 4242);
    let n = wire[1] as usize;
    let crc = mavlink::calculate_crc(&wire[1..10 + n], 143); // COMMAND_ACK CRC_EXTRA
    assert_eq!(crc.to_le_bytes(), [wire[10 + n], wire[11 + n]]);
    assert_eq!(u16::from_le_bytes([wire[10], wire[11]]), 4242);
    assert_eq!(wire[12], MavResult::MAV_RESULT_UNSUPPORTED as u8);
}

#[test]
fn the_paper_scenario_starts_airborne_armed_and_holding() {
    let mut g = Gcs::new(SimConfig::paper());
    g.advance(3.0);
    let h = g.last_heartbeat();
    assert_eq!(h.custom_mode, POSCTL);
    assert!(h.base_mode.bits() & 128 != 0);
    let p = g.last_local_position();
    // NED of ENU [-5, 3, 2] is [3, -5, -2]; POSCTL holds it against the Table 1 wind.
    assert!(
        (p.x - 3.0).abs() < 1.0 && (p.y + 5.0).abs() < 1.0 && (p.z + 2.0).abs() < 0.5,
        "{p:?}"
    );
    let t = g.v.truth();
    assert!(t.delta_v.norm() > 0.0, "the lumped disturbance is logged");
}
