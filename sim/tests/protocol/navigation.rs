//! The geofence, DO_REPOSITION, DO_ORBIT, MANUAL_CONTROL, GET_MESSAGE_INTERVAL, MAVFTP and
//! the parameter table, as PX4 v1.17 SITL answers them.

use super::missions::{FENCE, MISSION, REL, Spec, latlon, square};
use super::*;
use adp_sim::config::Home;

fn command_int(
    g: &mut Gcs,
    cmd: MavCmd,
    frame: MavFrame,
    p: [f32; 4],
    ne: Option<(f64, f64)>,
    z: f32,
) -> COMMAND_ACK_DATA {
    let (x, y) = ne.map_or((0, 0), |(n, e)| latlon(n, e));
    let o = g.send(MavMessage::COMMAND_INT(COMMAND_INT_DATA {
        param1: p[0],
        param2: p[1],
        param3: p[2],
        param4: p[3],
        x,
        y,
        z,
        command: cmd,
        target_system: 1,
        target_component: 1,
        frame,
        current: 0,
        autocontinue: 0,
    }));
    o.iter()
        .find_map(|x| match &x.msg {
            MavMessage::COMMAND_ACK(a) if a.command == cmd => Some(a.clone()),
            _ => None,
        })
        .expect("a COMMAND_ACK")
}

/// Airborne at 10 m over home (armed, POSCTL), a second later.
fn flying() -> Gcs {
    let mut g = Gcs::airborne();
    g.advance(1.0);
    g
}

fn circle_fence(radius: f32) -> Vec<Spec> {
    vec![(
        MavCmd::MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION,
        MavFrame::MAV_FRAME_GLOBAL_INT,
        [radius, 0.0, 0.0, 0.0],
        Some((0.0, 0.0)),
        0.0,
    )]
}

#[test]
fn reposition_flies_to_a_global_position_and_holds_there() {
    let mut g = flying();
    let amsl = Home::default().alt_m as f32 + 15.0;
    let a = command_int(
        &mut g,
        MavCmd::MAV_CMD_DO_REPOSITION,
        MavFrame::MAV_FRAME_GLOBAL_INT,
        [-1.0, 1.0, 0.0, f32::NAN],
        Some((20.0, -10.0)),
        amsl,
    );
    assert_eq!(a.result, MavResult::MAV_RESULT_ACCEPTED);
    assert_eq!(g.v.mode(), Mode::AutoLoiter, "PX4 repositions in Hold");
    g.advance(20.0);
    let p = g.enu();
    assert!(
        (p.y - 20.0).abs() < 0.3 && (p.x + 10.0).abs() < 0.3,
        "{p:?}"
    );
    assert!(
        (p.z - 15.0).abs() < 0.3,
        "AMSL altitude → 15 m above home: {p:?}"
    );
    // Relative-altitude frame, and COMMAND_LONG (degrees in params 5/6) too.
    let a = command_int(
        &mut g,
        MavCmd::MAV_CMD_DO_REPOSITION,
        REL,
        [3.0, 1.0, 0.0, f32::NAN],
        Some((0.0, 0.0)),
        4.0,
    );
    assert_eq!(a.result, MavResult::MAV_RESULT_ACCEPTED);
    let mut vmax: f64 = 0.0;
    for _ in 0..200 {
        g.advance(0.1);
        vmax = vmax.max(g.v.quad().state().v.xy().norm());
    }
    assert!(vmax < 3.3, "ground speed param1 = 3 m/s: {vmax:.2}");
    let p = g.enu();
    assert!(p.xy().norm() < 0.3 && (p.z - 4.0).abs() < 0.3, "{p:?}");
    // Disarmed: refused.
    let mut d = Gcs::ground();
    let a = command_int(
        &mut d,
        MavCmd::MAV_CMD_DO_REPOSITION,
        REL,
        [-1.0, 1.0, 0.0, 0.0],
        Some((5.0, 5.0)),
        5.0,
    );
    assert_eq!(a.result, MavResult::MAV_RESULT_TEMPORARILY_REJECTED);
}

#[test]
fn orbit_circles_the_centre_at_the_radius_and_speed() {
    let mut g = flying();
    let a = command_int(
        &mut g,
        MavCmd::MAV_CMD_DO_ORBIT,
        MavFrame::MAV_FRAME_GLOBAL_INT,
        [5.0, 2.0, 0.0, 0.0],
        Some((5.0, 0.0)),
        f32::NAN,
    );
    assert_eq!(a.result, MavResult::MAV_RESULT_ACCEPTED);
    assert_eq!(g.v.mode(), Mode::Orbit);
    let h = g.last_heartbeat();
    assert_eq!(h.custom_mode, (3 << 16) | (1 << 24), "POSCTL / ORBIT");
    assert_eq!(h.base_mode.bits(), 17 | 128);
    g.advance(10.0);
    // Settled on the circle: radius 5 m around (east 0, north 5), 2 m/s, clockwise (positive
    // radius) seen from above, height kept.
    let mut last_angle: Option<f64> = None;
    let mut turned = 0.0;
    for _ in 0..100 {
        g.advance(0.1);
        let s = g.v.quad().state();
        let (dx, dy) = (s.p.x, s.p.y - 5.0);
        let r = dx.hypot(dy);
        assert!((r - 5.0).abs() < 0.5, "radius {r:.2}");
        assert!(
            (s.v.xy().norm() - 2.0).abs() < 0.4,
            "speed {:.2}",
            s.v.xy().norm()
        );
        assert!((s.p.z - 10.0).abs() < 0.3);
        let ang = dy.atan2(dx);
        if let Some(l) = last_angle {
            turned += adp_sim::frames::wrap_pi(ang - l);
        }
        last_angle = Some(ang);
    }
    // 10 s at 2 m/s on r = 5 m: 4 rad, clockwise = negative in ENU.
    assert!((turned + 4.0).abs() < 0.5, "turned {turned:.2} rad");
    // Radius larger than MC_ORBIT_RAD_MAX: DENIED.
    let a = command_int(
        &mut g,
        MavCmd::MAV_CMD_DO_ORBIT,
        MavFrame::MAV_FRAME_GLOBAL_INT,
        [5000.0, 2.0, 0.0, 0.0],
        None,
        f32::NAN,
    );
    assert_eq!(a.result, MavResult::MAV_RESULT_DENIED);
}

#[test]
fn geofence_breach_holds_and_plans_outside_it_are_refused() {
    let mut g = Gcs::ground();
    assert_eq!(
        g.upload(&circle_fence(15.0), FENCE).mavtype,
        MavMissionResult::MAV_MISSION_ACCEPTED
    );
    // A mission with a waypoint 25 m east is stored but not valid: seq 65535, NO_MISSION,
    // and AUTO.MISSION / MISSION_START are refused (PX4: "Geofence violation for waypoint").
    let mut plan = square();
    plan[2].3 = Some((0.0, 25.0));
    assert_eq!(
        g.upload(&plan, MISSION).mavtype,
        MavMissionResult::MAV_MISSION_ACCEPTED
    );
    g.advance(1.1);
    let mc = g.mission_current();
    assert_eq!((mc.seq, mc.total), (u16::MAX, 6));
    assert_eq!(mc.mission_state, MissionState::MISSION_STATE_NO_MISSION);
    g.arm(true);
    let a = g.command(MavCmd::MAV_CMD_MISSION_START, [0.0; 7]).unwrap();
    assert_eq!(a.result, MavResult::MAV_RESULT_DENIED);
    assert!(g.out.iter().any(|o| matches!(&o.msg, MavMessage::STATUSTEXT(t) if t.text.to_str().unwrap_or("").contains("Geofence violation for waypoint 2"))));
    // Takeoff, then a reposition outside: acknowledged, not flown.
    g.command(MavCmd::MAV_CMD_NAV_TAKEOFF, [f32::NAN; 7]);
    g.advance(8.0);
    let a = command_int(
        &mut g,
        MavCmd::MAV_CMD_DO_REPOSITION,
        REL,
        [-1.0, 1.0, 0.0, f32::NAN],
        Some((0.0, 25.0)),
        2.5,
    );
    assert_eq!(a.result, MavResult::MAV_RESULT_ACCEPTED);
    g.advance(5.0);
    assert!(g.enu().xy().norm() < 1.0, "stayed: {:?}", g.enu());
    // Flying out in offboard: GF_ACTION 2 (default) → Hold just outside, failsafe.
    for _ in 0..15 {
        g.position_setpoint(0.0, 30.0, -2.5);
        g.advance(0.1);
    }
    assert_eq!(g.set_mode(6, 0), MavResult::MAV_RESULT_ACCEPTED);
    for _ in 0..150 {
        g.position_setpoint(0.0, 30.0, -2.5);
        g.advance(0.1);
        if g.v.mode() != Mode::Offboard {
            break;
        }
    }
    assert_eq!(g.v.mode(), Mode::AutoLoiter);
    assert!(g.v.failsafe());
    assert_eq!(
        g.last_heartbeat().system_status,
        MavState::MAV_STATE_CRITICAL
    );
    let x = g.enu().x;
    assert!(
        (15.0..19.0).contains(&x),
        "held just outside the 15 m fence: {x:.1}"
    );
    g.advance(5.0);
    assert!((g.enu().x - x).abs() < 3.0, "holding");
    // GF_ACTION 3 (Return): the next breach returns home.
    let mut r = Gcs::airborne();
    r.upload(&circle_fence(15.0), FENCE);
    r.send(MavMessage::PARAM_SET(PARAM_SET_DATA {
        param_value: f32::from_bits(3),
        target_system: 1,
        target_component: 1,
        param_id: "GF_ACTION".into(),
        param_type: MavParamType::MAV_PARAM_TYPE_INT32,
    }));
    for _ in 0..15 {
        r.position_setpoint(30.0, 0.0, -10.0);
        r.advance(0.1);
    }
    r.set_mode(6, 0);
    for _ in 0..150 {
        r.position_setpoint(30.0, 0.0, -10.0);
        r.advance(0.1);
    }
    assert_eq!(r.v.mode(), Mode::AutoRtl);
}

#[test]
fn manual_control_flies_position_mode_and_its_loss_fails_safe() {
    let mut g = flying();
    let stick = |g: &mut Gcs, x: i16, y: i16, z: i16, r: i16, secs: f64| {
        for _ in 0..(secs * 20.0).round() as usize {
            g.send(MavMessage::MANUAL_CONTROL(MANUAL_CONTROL_DATA {
                x,
                y,
                z,
                r,
                target: 1,
                ..Default::default()
            }));
            g.advance(0.05);
        }
    };
    // Facing north (yaw 90° ENU at boot): full forward → north at MPC_VEL_MANUAL 10 m/s.
    stick(&mut g, 1000, 0, 500, 0, 5.0);
    let s = *g.v.quad().state();
    assert!(
        (s.v.y - 10.0).abs() < 1.0 && s.v.x.abs() < 0.5,
        "v {:?}",
        s.v
    );
    // Centred: brakes and holds, height kept.
    stick(&mut g, 0, 0, 500, 0, 6.0);
    let held = g.enu();
    stick(&mut g, 0, 0, 500, 0, 3.0);
    assert!((g.enu() - held).norm() < 0.3, "holding");
    assert!((held.z - 10.0).abs() < 0.5);
    // Throttle up: climbs at up to MPC_Z_VEL_MAX_UP; yaw right turns clockwise.
    stick(&mut g, 0, 0, 1000, 0, 3.0);
    assert!(g.v.quad().state().v.z > 2.0);
    let yaw0 = adp_sim::frames::yaw_enu_of(&g.v.quad().state().q);
    stick(&mut g, 0, 0, 500, 500, 1.0);
    let yaw1 = adp_sim::frames::yaw_enu_of(&g.v.quad().state().q);
    assert!(
        adp_sim::frames::wrap_pi(yaw1 - yaw0) < -0.5,
        "yaw {yaw0:.2} → {yaw1:.2}"
    );
    // The stream stops: Hold (failsafe) after COM_RC_LOSS_T, then NAV_RCL_ACT (Return) after
    // COM_FAIL_ACT_T (5 s).
    g.advance(0.7);
    assert_eq!(g.v.mode(), Mode::AutoLoiter);
    assert!(g.v.failsafe());
    g.advance(4.0);
    assert_eq!(g.v.mode(), Mode::AutoLoiter);
    g.advance(1.5);
    assert_eq!(g.v.mode(), Mode::AutoRtl);
    // Arming in Position mode needs live sticks (PX4: TEMPORARILY_REJECTED).
    let mut d = Gcs::ground();
    assert_eq!(d.set_mode(3, 0), MavResult::MAV_RESULT_ACCEPTED);
    assert_eq!(d.arm(true), MavResult::MAV_RESULT_TEMPORARILY_REJECTED);
    stick(&mut d, 0, 0, 0, 0, 0.2);
    assert_eq!(d.arm(true), MavResult::MAV_RESULT_ACCEPTED);
}

#[test]
fn get_message_interval_answers_like_px4() {
    let mut g = Gcs::ground();
    let ask = |g: &mut Gcs, id: f32| {
        let o = g.send(MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
            param1: id,
            command: MavCmd::MAV_CMD_GET_MESSAGE_INTERVAL,
            target_system: 1,
            target_component: 1,
            ..Default::default()
        }));
        // MESSAGE_INTERVAL first, then the ACK (as PX4 sends them).
        let kinds: Vec<&str> = o
            .iter()
            .map(|x| mavlink::Message::message_name(&x.msg))
            .collect();
        assert_eq!(kinds, ["MESSAGE_INTERVAL", "COMMAND_ACK"]);
        match (&o[0].msg, &o[1].msg) {
            (MavMessage::MESSAGE_INTERVAL(m), MavMessage::COMMAND_ACK(a)) => {
                assert_eq!(a.result, MavResult::MAV_RESULT_ACCEPTED);
                assert_eq!(u32::from(m.message_id), id as u32);
                m.interval_us
            }
            _ => unreachable!(),
        }
    };
    assert_eq!(ask(&mut g, 32.0), 33_333);
    assert_eq!(ask(&mut g, 0.0), 1_000_000);
    assert_eq!(ask(&mut g, 42.0), 1_000_000, "MISSION_CURRENT at 1 Hz");
    assert_eq!(ask(&mut g, 26.0), -1, "SCALED_IMU is not streamed");
    assert_eq!(ask(&mut g, 24.0), 100_000, "GPS_RAW_INT at 10 Hz");
    // GPS_RAW_INT (MAVSDK's gps_info): a 3D fix where GLOBAL_POSITION_INT says we are.
    g.advance(0.5);
    let find = |g: &Gcs| {
        let gps = g.out.iter().rev().find_map(|o| match &o.msg {
            MavMessage::GPS_RAW_INT(m) => Some(m.clone()),
            _ => None,
        });
        let gpi = g.out.iter().rev().find_map(|o| match &o.msg {
            MavMessage::GLOBAL_POSITION_INT(m) => Some(m.clone()),
            _ => None,
        });
        (gps.unwrap(), gpi.unwrap())
    };
    let (gps, gpi) = find(&g);
    assert_eq!(gps.fix_type, GpsFixType::GPS_FIX_TYPE_3D_FIX);
    assert!(gps.satellites_visible >= 6);
    assert_eq!((gps.lat, gps.lon, gps.alt), (gpi.lat, gpi.lon, gpi.alt));
    g.command(
        MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
        [32.0, 100_000.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    );
    assert_eq!(ask(&mut g, 32.0), 100_000);
    g.command(
        MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
        [32.0, -1.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    );
    assert_eq!(ask(&mut g, 32.0), -1);
}

#[test]
fn mavftp_is_answered_at_once_with_a_nak() {
    let mut g = Gcs::ground();
    let mut ftp = |opcode: u8, seq: u16, path: &[u8]| {
        let mut payload = [0u8; 251];
        payload[0..2].copy_from_slice(&seq.to_le_bytes());
        payload[3] = opcode;
        payload[4] = path.len() as u8;
        payload[12..12 + path.len()].copy_from_slice(path);
        let o = g.send(MavMessage::FILE_TRANSFER_PROTOCOL(
            FILE_TRANSFER_PROTOCOL_DATA {
                target_network: 0,
                target_system: 1,
                target_component: 1,
                payload,
            },
        ));
        assert_eq!(o.len(), 1);
        assert_eq!(o[0].route, Route::Reply);
        match &o[0].msg {
            MavMessage::FILE_TRANSFER_PROTOCOL(r) => {
                assert_eq!((r.target_system, r.target_component), (245, 190));
                let p = r.payload;
                assert_eq!(u16::from_le_bytes([p[0], p[1]]), seq + 1);
                assert_eq!(p[5], opcode, "req_opcode");
                (p[3], p[4], p[12])
            }
            m => panic!("{m:?}"),
        }
    };
    // OpenFileRO of MAVProxy's parameter file: NAK FileNotFound (as PX4).
    assert_eq!(ftp(4, 7, b"@PARAM/param.pck"), (129, 1, 10));
    assert_eq!(ftp(3, 8, b"/"), (129, 1, 10));
    assert_eq!(ftp(5, 9, b""), (129, 1, 4), "ReadFile: no session");
    assert_eq!(ftp(2, 10, b""), (128, 0, 0), "ResetSessions: ACK");
    assert_eq!(ftp(99, 11, b""), (129, 1, 7), "unknown opcode");
}

#[test]
fn parameters_clients_read_on_connect_are_there_and_live() {
    let mut g = Gcs::ground();
    let o = g.send(MavMessage::PARAM_REQUEST_LIST(PARAM_REQUEST_LIST_DATA {
        target_system: 1,
        target_component: 1,
    }));
    let values: Vec<PARAM_VALUE_DATA> = o
        .iter()
        .filter_map(|x| match &x.msg {
            MavMessage::PARAM_VALUE(p) => Some(p.clone()),
            _ => None,
        })
        .collect();
    let n = values.len();
    assert!(n >= 40, "{n} parameters");
    let mut names = Vec::new();
    for (i, p) in values.iter().enumerate() {
        assert_eq!(
            (usize::from(p.param_index), usize::from(p.param_count)),
            (i, n)
        );
        names.push(p.param_id.to_str().unwrap().to_string());
    }
    for want in [
        "SYS_AUTOSTART",
        "CAL_ACC0_ID",
        "CAL_GYRO0_ID",
        "CAL_MAG0_ID",
        "BAT1_N_CELLS",
        "COM_RC_IN_MODE",
        "MIS_TAKEOFF_ALT",
        "MPC_XY_CRUISE",
        "MPC_XY_VEL_MAX",
        "RTL_RETURN_ALT",
        "NAV_ACC_RAD",
        "GF_ACTION",
        "MAV_SYS_ID",
    ] {
        assert!(names.iter().any(|n| n == want), "{want} missing");
    }
    let get = |name: &str| {
        values
            .iter()
            .find(|p| p.param_id.to_str().unwrap() == name)
            .unwrap()
            .clone()
    };
    // Integers are bytewise (PX4's encoding): SYS_AUTOSTART 10040 (SIH quad X).
    let a = get("SYS_AUTOSTART");
    assert_eq!(a.param_type, MavParamType::MAV_PARAM_TYPE_INT32);
    assert_eq!(a.param_value.to_bits(), 10040);
    // A live one: MPC_XY_CRUISE sets the mission speed.
    g.send(MavMessage::PARAM_SET(PARAM_SET_DATA {
        param_value: 3.0,
        target_system: 1,
        target_component: 1,
        param_id: "MPC_XY_CRUISE".into(),
        param_type: MavParamType::MAV_PARAM_TYPE_REAL32,
    }));
    let nan = f32::NAN;
    let plan: Vec<Spec> = vec![
        (
            MavCmd::MAV_CMD_NAV_TAKEOFF,
            REL,
            [0.0, 0.0, 0.0, nan],
            Some((0.0, 0.0)),
            5.0,
        ),
        (
            MavCmd::MAV_CMD_NAV_WAYPOINT,
            REL,
            [0.0, 0.0, 0.0, nan],
            Some((30.0, 0.0)),
            5.0,
        ),
    ];
    g.upload(&plan, MISSION);
    g.arm(true);
    g.set_mode(4, 4);
    let mut vmax: f64 = 0.0;
    for _ in 0..300 {
        g.advance(0.1);
        vmax = vmax.max(g.v.quad().state().v.xy().norm());
    }
    assert!((vmax - 3.0).abs() < 0.3, "cruise {vmax:.2}");
    // A position-controller gain is live too and a value it would reject is refused.
    let o = g.send(MavMessage::PARAM_SET(PARAM_SET_DATA {
        param_value: 0.9,
        target_system: 1,
        target_component: 1,
        param_id: "MPC_THR_MIN".into(),
        param_type: MavParamType::MAV_PARAM_TYPE_REAL32,
    }));
    g.send(MavMessage::PARAM_SET(PARAM_SET_DATA {
        param_value: 0.5,
        target_system: 1,
        target_component: 1,
        param_id: "MPC_THR_MAX".into(),
        param_type: MavParamType::MAV_PARAM_TYPE_REAL32,
    }));
    assert!(o.iter().any(
        |x| matches!(&x.msg, MavMessage::PARAM_VALUE(p) if (p.param_value - 0.9).abs() < 1e-6)
    ));
    let o = g.send(MavMessage::PARAM_REQUEST_READ(PARAM_REQUEST_READ_DATA {
        param_index: -1,
        target_system: 1,
        target_component: 1,
        param_id: "MPC_THR_MAX".into(),
    }));
    assert!(
        o.iter()
            .any(|x| matches!(&x.msg, MavMessage::PARAM_VALUE(p) if p.param_value == 1.0)),
        "THR_MAX 0.5 < THR_MIN 0.9 refused"
    );
}

#[test]
fn home_is_where_the_vehicle_arms_and_rtl_returns_there() {
    let mut cfg = SimConfig::ideal();
    cfg.initial.position = [12.0, -7.0, 0.0];
    let mut g = Gcs::new(cfg);
    g.advance(1.0);
    // Boot home is the start position; arming there on the ground sets it again.
    let home_msg = |g: &mut Gcs| {
        g.command(
            MavCmd::MAV_CMD_REQUEST_MESSAGE,
            [242.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        );
        g.out
            .iter()
            .rev()
            .find_map(|o| match &o.msg {
                MavMessage::HOME_POSITION(h) => Some(h.clone()),
                _ => None,
            })
            .unwrap()
    };
    let h = home_msg(&mut g);
    assert!(
        (h.x - -7.0).abs() < 1e-3 && (h.y - 12.0).abs() < 1e-3,
        "NED home {h:?}"
    );
    let (lat, lon) = latlon(-7.0, 12.0);
    assert!((h.latitude - lat).abs() <= 1 && (h.longitude - lon).abs() <= 1);
    g.arm(true);
    g.command(MavCmd::MAV_CMD_NAV_TAKEOFF, [f32::NAN; 7]);
    g.advance(6.0);
    let amsl = Home::default().alt_m as f32 + 5.0;
    command_int(
        &mut g,
        MavCmd::MAV_CMD_DO_REPOSITION,
        MavFrame::MAV_FRAME_GLOBAL_INT,
        [-1.0, 1.0, 0.0, f32::NAN],
        Some((20.0, 20.0)),
        amsl,
    );
    g.advance(15.0);
    // GLOBAL_POSITION_INT.relative_alt is above home; RTL (within RTL_MIN_DIST? no: 30 m
    // away) climbs to RTL_RETURN_ALT, returns to the arming point and lands there.
    let a = g
        .command(MavCmd::MAV_CMD_NAV_RETURN_TO_LAUNCH, [0.0; 7])
        .unwrap();
    assert_eq!(a.result, MavResult::MAV_RESULT_ACCEPTED);
    let mut top: f64 = 0.0;
    for _ in 0..900 {
        g.advance(0.1);
        top = top.max(g.enu().z);
        if !g.v.armed() {
            break;
        }
    }
    assert!(
        (top - 30.0).abs() < 1.0,
        "climbed to RTL_RETURN_ALT: {top:.1}"
    );
    let p = g.enu();
    assert!(
        (p.x - 12.0).abs() < 1.0 && (p.y + 7.0).abs() < 1.0,
        "landed at home: {p:?}"
    );
    assert!(!g.v.armed());
}

#[test]
fn mission_mode_while_disarmed_is_accepted_then_arming_is_refused_without_a_mission() {
    let mut g = Gcs::ground();
    assert_eq!(
        g.set_mode(4, 4),
        MavResult::MAV_RESULT_ACCEPTED,
        "PX4 accepts any mode while disarmed"
    );
    assert_eq!(g.arm(true), MavResult::MAV_RESULT_TEMPORARILY_REJECTED);
    g.upload(&square(), MISSION);
    assert_eq!(g.arm(true), MavResult::MAV_RESULT_ACCEPTED);
    g.advance(5.0);
    assert!(g.enu().z > 2.0, "the mission flies: {:?}", g.enu());
}

#[test]
fn mavsdks_geofence_example_plan_is_accepted_and_fence_points_are_taken_literally() {
    // MAVSDK-Python's published `geofence.py` uploads an inclusion polygon and, beside it, a
    // radius-0 inclusion circle at latitude/longitude 0: PX4 stores both (it checks only a
    // polygon's vertex count), so must we.
    use MavCmd::*;
    let g5 = MavFrame::MAV_FRAME_GLOBAL_INT;
    let polygon = |cmd| -> Vec<Spec> {
        [(-40.0, -40.0), (40.0, -40.0), (40.0, 40.0), (-40.0, 40.0)]
            .into_iter()
            .map(|ne| (cmd, g5, [4.0, 0.0, 0.0, 0.0], Some(ne), 0.0))
            .collect()
    };
    for (circle, radius) in [
        (MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION, 0.0),
        // Centred on 0°/0°, thousands of km away: it must not exclude the home area (a fence
        // point at latitude/longitude 0 is that point, not "unset → home").
        (MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION, 100.0),
    ] {
        let mut g = Gcs::ground();
        let mut fence = polygon(MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION);
        fence.push((circle, g5, [radius, 0.0, 0.0, 0.0], None, 0.0));
        assert_eq!(
            g.upload(&fence, FENCE).mavtype,
            MavMissionResult::MAV_MISSION_ACCEPTED,
            "{circle:?} radius {radius}"
        );
        let back = g.download(FENCE);
        assert_eq!(back.len(), 5);
        assert_eq!((back[4].param1, back[4].x, back[4].y), (radius, 0, 0));
        // A mission inside the polygon is valid under this fence.
        assert_eq!(
            g.upload(&square(), MISSION).mavtype,
            MavMissionResult::MAV_MISSION_ACCEPTED
        );
        g.advance(1.1);
        let mc = g.mission_current();
        assert_eq!(
            mc.mission_state,
            MissionState::MISSION_STATE_NOT_STARTED,
            "{circle:?}: the square mission is outside the fence"
        );
    }
}

#[test]
fn an_emulated_estimator_reset_moves_the_reported_position_not_the_vehicle() {
    // Armed and holding at 10 m from the start (armed at t = 0): a 10 m north jump with the
    // counter at 1 s, a 2 m east jump without it at 2 s.
    let mut cfg = SimConfig::ideal();
    cfg.initial.position = [0.0, 0.0, 10.0];
    cfg.armed = true;
    cfg.mode = adp_sim::config::InitialMode::Posctl;
    cfg.estimator_resets = vec![
        adp_sim::config::EstimatorReset {
            after_arm_s: 1.0,
            shift: [0.0, 10.0, 0.0],
            counter: true,
        },
        adp_sim::config::EstimatorReset {
            after_arm_s: 2.0,
            shift: [2.0, 0.0, 0.0],
            counter: false,
        },
    ];
    let mut g = Gcs::new(cfg);
    g.command(
        MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
        [331.0, 20_000.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    );
    let odometry = |g: &Gcs| {
        g.out
            .iter()
            .rev()
            .find_map(|o| match &o.msg {
                MavMessage::ODOMETRY(m) => Some(m.clone()),
                _ => None,
            })
            .expect("ODOMETRY once asked for")
    };
    let snapshot = |g: &mut Gcs, t: f64| {
        g.advance(t - g.t);
        let p = g.last_local_position();
        let o = odometry(g);
        let truth = g.v.truth();
        (p, o, truth)
    };
    let (p0, o0, t0) = snapshot(&mut g, 0.9);
    assert_eq!(o0.reset_counter, 0);
    assert!((p0.x - t0.p.y as f32).abs() < 0.05 && (p0.y - t0.p.x as f32).abs() < 0.05);
    let (p1, o1, t1) = snapshot(&mut g, 1.5);
    assert_eq!(o1.reset_counter, 1, "counted");
    // NED north = ENU y + 10; the truth did not move.
    assert!(
        (p1.x - (t1.p.y as f32 + 10.0)).abs() < 0.05,
        "{p1:?} {:?}",
        t1.p
    );
    assert!((o1.x - p1.x).abs() < 0.05);
    assert!((t1.p - t0.p).norm() < 0.2, "the vehicle holds");
    assert_eq!(t1.est_offset, nalgebra::Vector3::new(0.0, 10.0, 0.0));
    let (p2, o2, t2) = snapshot(&mut g, 2.5);
    assert_eq!(o2.reset_counter, 1, "the second one is not counted");
    assert!((p2.y - (t2.p.x as f32 + 2.0)).abs() < 0.05, "{p2:?}");
    assert_eq!(t2.est_offset, nalgebra::Vector3::new(2.0, 10.0, 0.0));
    // Out of order or not finite: refused, naming the key.
    let mut bad = SimConfig::ideal();
    bad.estimator_resets = vec![
        adp_sim::config::EstimatorReset {
            after_arm_s: 2.0,
            shift: [0.0; 3],
            counter: true,
        },
        adp_sim::config::EstimatorReset {
            after_arm_s: 1.0,
            shift: [f64::NAN, 0.0, 0.0],
            counter: true,
        },
    ];
    let e = bad.validate().unwrap_err().to_string();
    assert!(e.contains("estimator_resets[1].after_arm_s"), "{e}");
}
