//! The mission protocol (upload, download, clear; mission, fence and rally plans) as PX4
//! speaks it, and AUTO.MISSION flown end to end.

use super::*;
use adp_sim::config::Home;
use nalgebra::Vector3;

/// One plan item: command, frame, param1–4, (north, east) m from home or None, z.
pub(super) type Spec = (MavCmd, MavFrame, [f32; 4], Option<(f64, f64)>, f32);

pub(super) const REL: MavFrame = MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT;
pub(super) const MISSION: MavMissionType = MavMissionType::MAV_MISSION_TYPE_MISSION;
pub(super) const FENCE: MavMissionType = MavMissionType::MAV_MISSION_TYPE_FENCE;
pub(super) const RALLY: MavMissionType = MavMissionType::MAV_MISSION_TYPE_RALLY;

/// (lat, lon) × 1e7 of a point `north`/`east` metres from the default home.
pub(super) fn latlon(north: f64, east: f64) -> (i32, i32) {
    let (lat, lon) = adp_sim::geo::lat_lon_of(&Home::default(), &Vector3::new(east, north, 0.0));
    ((lat * 1e7).round() as i32, (lon * 1e7).round() as i32)
}

pub(super) fn item(seq: u16, s: &Spec, kind: MavMissionType) -> MavMessage {
    let (command, frame, p, ne, z) = *s;
    let (x, y) = ne.map_or((0, 0), |(n, e)| latlon(n, e));
    MavMessage::MISSION_ITEM_INT(MISSION_ITEM_INT_DATA {
        param1: p[0],
        param2: p[1],
        param3: p[2],
        param4: p[3],
        x,
        y,
        z,
        seq,
        command,
        target_system: 1,
        target_component: 1,
        frame,
        current: u8::from(seq == 0),
        autocontinue: 1,
        mission_type: kind,
    })
}

fn acks(o: &[Outgoing]) -> Vec<MISSION_ACK_DATA> {
    o.iter()
        .filter_map(|x| match &x.msg {
            MavMessage::MISSION_ACK(a) => Some(a.clone()),
            _ => None,
        })
        .collect()
}

fn requests(o: &[Outgoing]) -> Vec<u16> {
    o.iter()
        .filter_map(|x| match &x.msg {
            MavMessage::MISSION_REQUEST_INT(r) => {
                assert_eq!((r.target_system, r.target_component), (245, 190));
                Some(r.seq)
            }
            _ => None,
        })
        .collect()
}

impl Gcs {
    /// Uploads a plan the way MAVSDK does (answering each MISSION_REQUEST_INT) and returns
    /// the final MISSION_ACK.
    pub(super) fn upload(&mut self, specs: &[Spec], kind: MavMissionType) -> MISSION_ACK_DATA {
        let mut o = self.send(MavMessage::MISSION_COUNT(MISSION_COUNT_DATA {
            count: specs.len() as u16,
            target_system: 1,
            target_component: 1,
            mission_type: kind,
            opaque_id: 0,
        }));
        for _ in 0..=specs.len() {
            if let Some(a) = acks(&o).pop() {
                return a;
            }
            let seq = *requests(&o).last().expect("a MISSION_REQUEST_INT");
            o = self.send(item(seq, &specs[usize::from(seq)], kind));
        }
        panic!("no MISSION_ACK after {} items", specs.len());
    }

    /// Downloads a plan (MISSION_REQUEST_LIST, then each item) and ACKs it.
    pub(super) fn download(&mut self, kind: MavMissionType) -> Vec<MISSION_ITEM_INT_DATA> {
        let o = self.send(MavMessage::MISSION_REQUEST_LIST(
            MISSION_REQUEST_LIST_DATA {
                target_system: 1,
                target_component: 1,
                mission_type: kind,
            },
        ));
        let count = o
            .iter()
            .find_map(|x| match &x.msg {
                MavMessage::MISSION_COUNT(c) => Some(c.count),
                _ => None,
            })
            .expect("MISSION_COUNT");
        let mut items = Vec::new();
        for seq in 0..count {
            let o = self.send(MavMessage::MISSION_REQUEST_INT(MISSION_REQUEST_INT_DATA {
                seq,
                target_system: 1,
                target_component: 1,
                mission_type: kind,
            }));
            items.push(
                o.iter()
                    .find_map(|x| match &x.msg {
                        MavMessage::MISSION_ITEM_INT(i) => Some(i.clone()),
                        _ => None,
                    })
                    .expect("MISSION_ITEM_INT"),
            );
        }
        self.send(MavMessage::MISSION_ACK(MISSION_ACK_DATA {
            target_system: 1,
            target_component: 1,
            mavtype: MavMissionResult::MAV_MISSION_ACCEPTED,
            mission_type: kind,
            opaque_id: 0,
        }));
        items
    }

    pub(super) fn mission_current(&self) -> MISSION_CURRENT_DATA {
        self.out
            .iter()
            .rev()
            .find_map(|o| match &o.msg {
                MavMessage::MISSION_CURRENT(m) => Some(m.clone()),
                _ => None,
            })
            .expect("a MISSION_CURRENT")
    }

    /// Position ENU (m) of the vehicle now.
    pub(super) fn enu(&self) -> Vector3<f64> {
        self.v.quad().state().p
    }
}

/// Takeoff to 5 m, a 10 m square of waypoints at 5 m, back to the start, RTL.
pub(super) fn square() -> Vec<Spec> {
    use MavCmd::*;
    let nan = f32::NAN;
    let wp = |n, e| {
        (
            MAV_CMD_NAV_WAYPOINT,
            REL,
            [0.0, 0.0, 0.0, nan],
            Some((n, e)),
            5.0,
        )
    };
    vec![
        (
            MAV_CMD_NAV_TAKEOFF,
            REL,
            [0.0, 0.0, 0.0, nan],
            Some((0.0, 0.0)),
            5.0,
        ),
        wp(10.0, 0.0),
        wp(10.0, 10.0),
        wp(0.0, 10.0),
        wp(0.0, 0.0),
        (
            MAV_CMD_NAV_RETURN_TO_LAUNCH,
            MavFrame::MAV_FRAME_MISSION,
            [0.0; 4],
            None,
            0.0,
        ),
    ]
}

#[test]
fn upload_download_and_clear_each_plan_type() {
    let mut g = Gcs::ground();
    g.advance(1.2);
    // No plan: PX4 says seq 0, total 65535, NO_MISSION, and counts 0.
    let mc = g.mission_current();
    assert_eq!((mc.seq, mc.total), (0, u16::MAX));
    assert_eq!(mc.mission_state, MissionState::MISSION_STATE_NO_MISSION);
    assert_eq!(mc.mission_mode, 2);
    assert!(g.download(MISSION).is_empty());

    let plan = square();
    let a = g.upload(&plan, MISSION);
    assert_eq!(a.mavtype, MavMissionResult::MAV_MISSION_ACCEPTED);
    assert_eq!((a.target_system, a.target_component), (245, 190));
    g.advance(1.1);
    let mc = g.mission_current();
    assert_eq!((mc.seq, mc.total), (0, 6));
    assert_eq!(mc.mission_state, MissionState::MISSION_STATE_NOT_STARTED);
    let back = g.download(MISSION);
    assert_eq!(back.len(), plan.len());
    for (i, (b, s)) in back.iter().zip(&plan).enumerate() {
        let want = match item(i as u16, s, MISSION) {
            MavMessage::MISSION_ITEM_INT(m) => m,
            _ => unreachable!(),
        };
        assert_eq!(
            (b.seq, b.command, b.frame),
            (want.seq, want.command, want.frame)
        );
        assert_eq!(
            (b.x, b.y, b.z.to_bits()),
            (want.x, want.y, want.z.to_bits())
        );
        assert_eq!(b.current, u8::from(i == 0), "item 0 is current");
        assert_eq!((b.target_system, b.target_component), (245, 190));
    }

    // Fence (a circle and a square) and rally point.
    use MavCmd::*;
    let v = MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION;
    let g5 = MavFrame::MAV_FRAME_GLOBAL_INT;
    let fence: Vec<Spec> = vec![
        (
            MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION,
            g5,
            [50.0, 0.0, 0.0, 0.0],
            Some((0.0, 0.0)),
            0.0,
        ),
        (v, g5, [4.0, 0.0, 0.0, 0.0], Some((-40.0, -40.0)), 0.0),
        (v, g5, [4.0, 0.0, 0.0, 0.0], Some((40.0, -40.0)), 0.0),
        (v, g5, [4.0, 0.0, 0.0, 0.0], Some((40.0, 40.0)), 0.0),
        (v, g5, [4.0, 0.0, 0.0, 0.0], Some((-40.0, 40.0)), 0.0),
    ];
    assert_eq!(
        g.upload(&fence, FENCE).mavtype,
        MavMissionResult::MAV_MISSION_ACCEPTED
    );
    let rally: Vec<Spec> = vec![(
        MAV_CMD_NAV_RALLY_POINT,
        REL,
        [0.0; 4],
        Some((5.0, 5.0)),
        10.0,
    )];
    assert_eq!(
        g.upload(&rally, RALLY).mavtype,
        MavMissionResult::MAV_MISSION_ACCEPTED
    );
    assert_eq!(g.download(FENCE).len(), 5);
    let r = g.download(RALLY);
    assert_eq!(r.len(), 1);
    assert_eq!(r[0].command, MAV_CMD_NAV_RALLY_POINT);
    assert_eq!(r[0].mission_type, RALLY);
    // Each plan is separate: the mission is still there.
    assert_eq!(g.download(MISSION).len(), 6);

    // MISSION_CLEAR_ALL of one type, then of all (255, echoed in the ACK).
    let o = g.send(MavMessage::MISSION_CLEAR_ALL(MISSION_CLEAR_ALL_DATA {
        target_system: 1,
        target_component: 1,
        mission_type: RALLY,
    }));
    assert_eq!(acks(&o)[0].mavtype, MavMissionResult::MAV_MISSION_ACCEPTED);
    assert!(g.download(RALLY).is_empty());
    assert_eq!(g.download(FENCE).len(), 5);
    let o = g.send(MavMessage::MISSION_CLEAR_ALL(MISSION_CLEAR_ALL_DATA {
        target_system: 1,
        target_component: 1,
        mission_type: MavMissionType::MAV_MISSION_TYPE_ALL,
    }));
    let a = &acks(&o)[0];
    assert_eq!(a.mission_type, MavMissionType::MAV_MISSION_TYPE_ALL);
    assert!(g.download(MISSION).is_empty() && g.download(FENCE).is_empty());
    // A zero-count upload clears too, ACKed at once.
    g.upload(&plan, MISSION);
    let a = g.upload(&[], MISSION);
    assert_eq!(a.mavtype, MavMissionResult::MAV_MISSION_ACCEPTED);
    assert!(g.download(MISSION).is_empty());
}

#[test]
fn bad_items_abort_the_upload_with_px4s_error_and_keep_the_old_plan() {
    use MavCmd::*;
    let mut g = Gcs::ground();
    assert_eq!(
        g.upload(&square(), MISSION).mavtype,
        MavMissionResult::MAV_MISSION_ACCEPTED
    );
    let nan = f32::NAN;
    let cases: [(Spec, MavMissionResult); 3] = [
        (
            (
                MAV_CMD_NAV_SPLINE_WAYPOINT,
                REL,
                [0.0, 0.0, 0.0, nan],
                Some((1.0, 1.0)),
                5.0,
            ),
            MavMissionResult::MAV_MISSION_UNSUPPORTED,
        ),
        (
            (
                MAV_CMD_NAV_WAYPOINT,
                MavFrame::MAV_FRAME_LOCAL_NED,
                [0.0; 4],
                None,
                5.0,
            ),
            MavMissionResult::MAV_MISSION_UNSUPPORTED_FRAME,
        ),
        (
            (
                MAV_CMD_NAV_WAYPOINT,
                MavFrame::MAV_FRAME_GLOBAL_TERRAIN_ALT_INT,
                [0.0; 4],
                Some((1.0, 1.0)),
                5.0,
            ),
            MavMissionResult::MAV_MISSION_UNSUPPORTED_FRAME,
        ),
    ];
    for (bad, result) in cases {
        let mut plan = square();
        plan[2] = bad;
        let a = g.upload(&plan, MISSION);
        assert_eq!(a.mavtype, result, "{:?}", bad.0);
        assert_eq!(g.download(MISSION).len(), 6, "old plan kept");
    }
    // A mission item in a fence upload is refused.
    let a = g.upload(&square()[1..2], FENCE);
    assert_eq!(a.mavtype, MavMissionResult::MAV_MISSION_UNSUPPORTED);
    // A polygon whose vertex count doesn't match is refused at the end.
    let v = (
        MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION,
        MavFrame::MAV_FRAME_GLOBAL_INT,
        [4.0, 0.0, 0.0, 0.0],
        Some((1.0, 1.0)),
        0.0,
    );
    let a = g.upload(&[v, v, v], FENCE);
    assert_eq!(a.mavtype, MavMissionResult::MAV_MISSION_INVALID);
}

#[test]
fn an_item_with_a_command_outside_the_dialect_is_refused_unsupported() {
    let mut g = Gcs::ground();
    let o = g.send(MavMessage::MISSION_COUNT(MISSION_COUNT_DATA {
        count: 1,
        target_system: 1,
        target_component: 1,
        mission_type: MISSION,
        opaque_id: 0,
    }));
    assert_eq!(requests(&o), [0]);
    // MISSION_ITEM_INT with command id 4242: patch the bytes (no MavCmd variant for it).
    let mut buf = encode_v2(GCS, &item(0, &square()[1], MISSION));
    let len = buf[1] as usize;
    buf[10 + 30..10 + 32].copy_from_slice(&4242u16.to_le_bytes());
    let crc = mavlink::calculate_crc(&buf[1..10 + len], 38); // MISSION_ITEM_INT CRC_EXTRA
    buf[10 + len..12 + len].copy_from_slice(&crc.to_le_bytes());
    let o = g.v.handle_datagram(0.1, &buf);
    let a = acks(&o);
    assert_eq!(a.len(), 1, "{o:?}");
    assert_eq!(a[0].mavtype, MavMissionResult::MAV_MISSION_UNSUPPORTED);
}

#[test]
fn a_missing_item_is_asked_for_again_then_the_upload_is_cancelled() {
    let mut g = Gcs::ground();
    g.send(MavMessage::MISSION_COUNT(MISSION_COUNT_DATA {
        count: 3,
        target_system: 1,
        target_component: 1,
        mission_type: MISSION,
        opaque_id: 0,
    }));
    let mark = g.out.len();
    g.advance(0.6);
    assert_eq!(requests(&g.out[mark..]), [0, 0], "repeated every 250 ms");
    // An item out of order gets the expected one requested again.
    let o = g.send(item(1, &square()[1], MISSION));
    assert_eq!(requests(&o), [0]);
    g.advance(2.0);
    let cancelled = acks(&g.out[mark..]);
    assert_eq!(cancelled.len(), 1);
    assert_eq!(
        cancelled[0].mavtype,
        MavMissionResult::MAV_MISSION_OPERATION_CANCELLED
    );
    // Items after that are ignored: the transfer is over.
    let o = g.send(item(0, &square()[0], MISSION));
    assert!(acks(&o).is_empty() && requests(&o).is_empty());
}

#[test]
fn requests_are_answered_only_inside_a_download_and_in_kind() {
    let mut g = Gcs::ground();
    g.upload(&square(), MISSION);
    let req = |seq| {
        MavMessage::MISSION_REQUEST_INT(MISSION_REQUEST_INT_DATA {
            seq,
            target_system: 1,
            target_component: 1,
            mission_type: MISSION,
        })
    };
    // PX4 answers nothing outside a transfer.
    assert!(g.send(req(0)).is_empty());
    g.send(MavMessage::MISSION_REQUEST_LIST(
        MISSION_REQUEST_LIST_DATA {
            target_system: 1,
            target_component: 1,
            mission_type: MISSION,
        },
    ));
    // MISSION_REQUEST (float, MAVLink 1 clients) gets MISSION_ITEM with degrees.
    let o = g.send(MavMessage::MISSION_REQUEST(MISSION_REQUEST_DATA {
        seq: 1,
        target_system: 1,
        target_component: 1,
        mission_type: MISSION,
    }));
    let it = o
        .iter()
        .find_map(|x| match &x.msg {
            MavMessage::MISSION_ITEM(i) => Some(i.clone()),
            _ => None,
        })
        .expect("MISSION_ITEM");
    let (lat, _) = latlon(10.0, 0.0);
    assert!(
        (f64::from(it.x) - f64::from(lat) * 1e-7).abs() < 1e-5,
        "{}",
        it.x
    );
    // Out of range: MAV_MISSION_INVALID_SEQUENCE.
    let a = acks(&g.send(req(6)));
    assert_eq!(a[0].mavtype, MavMissionResult::MAV_MISSION_INVALID_SEQUENCE);
}

/// The mission the issue asks for: takeoff, four waypoints, RTL, flown from the ground by
/// AUTO.MISSION, each waypoint reached (MISSION_ITEM_REACHED) within its acceptance radius,
/// MISSION_CURRENT following, and back home landed and disarmed.
#[test]
fn auto_mission_flies_takeoff_four_waypoints_and_rtl() {
    let mut g = Gcs::ground();
    g.advance(1.0);
    let plan = square();
    g.upload(&plan, MISSION);
    assert_eq!(g.arm(true), MavResult::MAV_RESULT_ACCEPTED);
    // MAVSDK's start_mission: DO_SET_MODE AUTO / MISSION.
    assert_eq!(g.set_mode(4, 4), MavResult::MAV_RESULT_ACCEPTED);
    assert_eq!(g.last_heartbeat().custom_mode, (4 << 16) | (4 << 24));
    let mut reached = Vec::new();
    let mut max_alt: f64 = 0.0;
    let mut mark = g.out.len();
    let mut t = 0.0;
    while t < 150.0 && g.v.armed() {
        g.advance(0.05);
        t += 0.05;
        max_alt = max_alt.max(g.enu().z);
        for o in &g.out[mark..] {
            if let MavMessage::MISSION_ITEM_REACHED(r) = &o.msg
                && reached.last().is_none_or(|(s, _)| *s != r.seq)
            {
                reached.push((r.seq, g.enu()));
            }
        }
        mark = g.out.len();
        if reached.len() == 2 {
            let mc = g.mission_current();
            assert_eq!(mc.mission_state, MissionState::MISSION_STATE_ACTIVE);
            assert_eq!(mc.mission_mode, 1);
        }
    }
    let seqs: Vec<u16> = reached.iter().map(|r| r.0).collect();
    // Waypoint 4 and the RTL item complete in the same navigator pass: like PX4, only the
    // last one is reported (PX4 SITL sends 0 1 2 3 5 for this plan).
    assert_eq!(seqs, [0, 1, 2, 3, 5], "every item reached in order");
    assert!(
        (reached[0].1.z - 5.0).abs() < 0.8,
        "takeoff to 5 m: {:?}",
        reached[0].1
    );
    for (i, (seq, p)) in reached[1..5].iter().enumerate() {
        let wp = if *seq == 5 { 4 } else { *seq };
        assert_eq!(usize::from(wp), i + 1);
        let (_, _, _, ne, _) = plan[usize::from(wp)];
        let (n, e) = ne.unwrap();
        let d = ((p.y - n).powi(2) + (p.x - e).powi(2)).sqrt();
        assert!(
            d < 2.0,
            "waypoint {seq} reached {d:.2} m from it (NAV_ACC_RAD 2 m)"
        );
        assert!((p.z - 5.0).abs() < 0.8, "at 5 m: {p:?}");
    }
    // Within RTL_MIN_DIST of home: RTL does not climb to RTL_RETURN_ALT.
    assert!(max_alt < 6.0, "max altitude {max_alt}");
    // Disarmed after the RTL landing: PX4 shows Hold.
    assert_eq!(g.v.mode(), Mode::AutoLoiter);
    assert!(!g.v.armed(), "landed and auto-disarmed within 150 s");
    let p = g.enu();
    assert!(p.xy().norm() < 1.5 && p.z < 0.01, "landed at home: {p:?}");
    g.advance(1.1);
    let mc = g.mission_current();
    assert_eq!(mc.mission_state, MissionState::MISSION_STATE_COMPLETE);
    assert_eq!((mc.seq, mc.mission_mode), (5, 2));
}

#[test]
fn item_reached_is_repeated_with_the_next_ten_mission_currents() {
    let mut g = Gcs::ground();
    g.upload(&square(), MISSION);
    g.arm(true);
    g.set_mode(4, 4);
    let mark = g.out.len();
    g.advance(20.0);
    let (mut first, mut repeats, mut currents) = (None, 0, 0);
    for (i, o) in g.out[mark..].iter().enumerate() {
        match &o.msg {
            MavMessage::MISSION_ITEM_REACHED(r) if r.seq == 0 => {
                if first.is_none() {
                    first = Some(i);
                } else {
                    repeats += 1;
                    // Each repeat comes right after a MISSION_CURRENT.
                    assert!(matches!(
                        g.out[mark + i - 1].msg,
                        MavMessage::MISSION_CURRENT(_)
                    ));
                }
            }
            MavMessage::MISSION_CURRENT(_) if first.is_some() => currents += 1,
            _ => {}
        }
    }
    assert!(first.is_some(), "takeoff reached within 20 s");
    assert!(currents >= 10, "{currents}");
    // Until item 1 is reached (later, which resets the count) it is at most 10 repeats.
    assert!((1..=10).contains(&repeats), "{repeats}");
}

#[test]
fn mission_mode_needs_a_valid_mission() {
    let mut g = Gcs::ground();
    g.arm(true);
    assert_eq!(g.set_mode(4, 4), MavResult::MAV_RESULT_TEMPORARILY_REJECTED);
    let a = g.command(MavCmd::MAV_CMD_MISSION_START, [0.0; 7]).unwrap();
    assert_eq!(
        a.result,
        MavResult::MAV_RESULT_DENIED,
        "PX4: DENIED without a mission"
    );
    assert_eq!(g.v.mode(), Mode::AutoLoiter);
    g.upload(&square(), MISSION);
    let a = g.command(MavCmd::MAV_CMD_MISSION_START, [0.0; 7]).unwrap();
    assert_eq!(a.result, MavResult::MAV_RESULT_ACCEPTED);
    assert_eq!(g.v.mode(), Mode::AutoMission);
    g.advance(8.0);
    assert!(g.enu().z > 4.0, "taking off: {:?}", g.enu());
}

#[test]
fn a_mission_started_on_the_ground_without_takeoff_climbs_first_then_change_speed_holds() {
    use MavCmd::*;
    let nan = f32::NAN;
    let mut g = Gcs::ground();
    // Like MAVSDK's mission.py: waypoints only, with DO_CHANGE_SPEED 2 m/s in between.
    let plan: Vec<Spec> = vec![
        (
            MAV_CMD_NAV_WAYPOINT,
            REL,
            [0.0, 3.0, 0.0, nan],
            Some((0.0, 0.0)),
            8.0,
        ),
        (
            MAV_CMD_DO_CHANGE_SPEED,
            MavFrame::MAV_FRAME_MISSION,
            [1.0, 2.0, -1.0, 0.0],
            None,
            nan,
        ),
        (
            MAV_CMD_NAV_WAYPOINT,
            REL,
            [0.0, 3.0, 0.0, nan],
            Some((40.0, 0.0)),
            8.0,
        ),
    ];
    g.upload(&plan, MISSION);
    g.arm(true);
    g.set_mode(4, 4);
    let mut vmax: f64 = 0.0;
    let mut t = 0.0;
    let mut left_ground_vertically = true;
    while t < 60.0 && g.v.mode() == Mode::AutoMission {
        g.advance(0.1);
        t += 0.1;
        let s = g.v.quad().state();
        if s.p.z < 7.0 && s.p.xy().norm() > 1.0 {
            left_ground_vertically = false;
        }
        if s.p.y > 5.0 && s.p.y < 35.0 {
            vmax = vmax.max(s.v.xy().norm());
        }
    }
    assert!(
        left_ground_vertically,
        "climbed to the first waypoint's 8 m before moving"
    );
    assert!(
        (vmax - 2.0).abs() < 0.3,
        "cruise at DO_CHANGE_SPEED 2 m/s: {vmax:.2}"
    );
    // End of the mission (no RTL item): Hold at the last waypoint.
    assert_eq!(g.v.mode(), Mode::AutoLoiter);
    assert!((g.enu().y - 40.0).abs() < 2.0);
}

/// The same mission on the default (realistic) vehicle: rigid-body attitude, light wind.
#[test]
fn the_realistic_default_vehicle_flies_the_mission_too() {
    let cfg = SimConfig::default();
    assert_eq!(cfg.vehicle.attitude, adp_sim::config::REALISTIC_ATTITUDE);
    assert_ne!(cfg.disturbance, adp_sim::disturbance::Disturbance::None);
    let mut g = Gcs::new(cfg);
    g.upload(&square(), MISSION);
    g.arm(true);
    assert_eq!(g.set_mode(4, 4), MavResult::MAV_RESULT_ACCEPTED);
    let mut reached = Vec::new();
    let mut mark = 0;
    for _ in 0..1500 {
        g.advance(0.1);
        for o in &g.out[mark..] {
            if let MavMessage::MISSION_ITEM_REACHED(r) = &o.msg
                && reached.last() != Some(&r.seq)
            {
                reached.push(r.seq);
            }
        }
        mark = g.out.len();
        if !g.v.armed() {
            break;
        }
    }
    assert_eq!(reached, [0, 1, 2, 3, 5]);
    assert!(!g.v.armed() && g.enu().xy().norm() < 2.0, "{:?}", g.enu());
}

#[test]
fn a_config_that_leaves_the_attitude_out_gets_the_realistic_model() {
    let c = SimConfig::from_toml("[vehicle]\ntau = 0.1\n").unwrap();
    assert_eq!(c.vehicle.attitude, adp_sim::config::REALISTIC_ATTITUDE);
    assert_eq!(c.vehicle.tau, 0.1);
    let c = SimConfig::from_toml("[vehicle]\nattitude = \"ideal\"\n").unwrap();
    assert_eq!(
        c.vehicle.attitude,
        adp_sim::quadrotor::AttitudeModelKind::Ideal
    );
    let e = SimConfig::from_toml("[vehicle]\ntua = 0.1\n").unwrap_err();
    assert!(e.to_string().contains("tua"), "{e}");
    assert_eq!(SimConfig::from_toml("").unwrap(), SimConfig::default());
}

/// RTL from wherever the vehicle is, with home where it armed (the start position, not the
/// local origin): flies until disarmed (≤ 150 s), then asserts it landed at home.
fn assert_rtl_lands_at_home(g: &mut Gcs, home: Vector3<f64>, what: &str) {
    let mut modes = vec![g.v.mode()];
    let mut t = 0.0;
    while t < 150.0 && g.v.armed() {
        g.advance(0.05);
        t += 0.05;
        if modes.last() != Some(&g.v.mode()) {
            modes.push(g.v.mode());
        }
    }
    let p = g.enu();
    assert!(
        !g.v.armed(),
        "{what}: not landed after 150 s, {:.1} m from home, modes {modes:?}",
        (p.xy() - home.xy()).norm()
    );
    assert!(modes.contains(&Mode::AutoRtl), "{what}: modes {modes:?}");
    assert!(
        (p.xy() - home.xy()).norm() < 1.5 && p.z < 0.01,
        "{what}: landed at {p:?}, home {home:?}"
    );
}

/// A vehicle that starts (and so arms, and has its home) at `start` (ENU, m).
fn ground_at(start: [f64; 3]) -> Gcs {
    let mut cfg = SimConfig::ideal();
    cfg.initial.position = start;
    let mut g = Gcs::new(cfg);
    g.advance(1.0);
    g
}

/// Plan items around home (`north`, `east` from the local origin, m) at 5 m.
fn around(home_ne: (f64, f64), offsets: &[(f64, f64)], rtl: bool) -> Vec<Spec> {
    use MavCmd::*;
    let nan = f32::NAN;
    let (hn, he) = home_ne;
    let at =
        |cmd, (n, e): (f64, f64)| (cmd, REL, [0.0, 0.0, 0.0, nan], Some((hn + n, he + e)), 5.0);
    let mut plan = vec![at(MAV_CMD_NAV_TAKEOFF, (0.0, 0.0))];
    plan.extend(offsets.iter().map(|&o| at(MAV_CMD_NAV_WAYPOINT, o)));
    if rtl {
        plan.push((
            MAV_CMD_NAV_RETURN_TO_LAUNCH,
            MavFrame::MAV_FRAME_MISSION,
            [0.0; 4],
            None,
            0.0,
        ));
    }
    plan
}

/// Issue 21: a mission whose last waypoint is 3 m east of home, then its RTL item, left adp-sim
/// in AUTO_RTL over the local origin when home was elsewhere (RTL within RTL_MIN_DIST flew to
/// (0, 0), then waited to be within 1 m of home). PX4 lands within 1.5 m of home.
#[test]
fn rtl_after_a_mission_that_ends_away_from_home_lands_at_home() {
    // Home at the origin; 4 m east of it (the conformance probe's case: the vehicle landed
    // away from where it booted, so RTL within RTL_MIN_DIST of the origin flew to the origin);
    // far from it (RTL climbs first, then returns).
    for start in [
        [0.0, 0.0, 0.0],
        [4.0, 0.0, 0.0],
        [-3.0, 5.0, 0.0],
        [12.0, -7.0, 0.0],
    ] {
        let mut g = ground_at(start);
        let home = Vector3::from(start);
        let plan = around((start[1], start[0]), &[(6.0, 0.0), (0.0, 3.0)], true);
        assert_eq!(
            g.upload(&plan, MISSION).mavtype,
            MavMissionResult::MAV_MISSION_ACCEPTED
        );
        assert_eq!(g.arm(true), MavResult::MAV_RESULT_ACCEPTED);
        assert_eq!(g.set_mode(4, 4), MavResult::MAV_RESULT_ACCEPTED);
        assert_rtl_lands_at_home(&mut g, home, &format!("mission from {start:?}"));
    }
}

/// RTL commanded in the middle of a mission, between two waypoints, home off the origin
/// (all within RTL_MIN_DIST of it: no climb first).
#[test]
fn rtl_commanded_mid_mission_lands_at_home() {
    let start = [-3.0, -2.0, 0.0];
    let mut g = ground_at(start);
    let plan = around(
        (start[1], start[0]),
        &[(6.0, 0.0), (6.0, 6.0), (0.0, 6.0)],
        false,
    );
    g.upload(&plan, MISSION);
    assert_eq!(g.arm(true), MavResult::MAV_RESULT_ACCEPTED);
    assert_eq!(g.set_mode(4, 4), MavResult::MAV_RESULT_ACCEPTED);
    // Until the vehicle is on its way from the first waypoint to the second.
    let mut t = 0.0;
    while t < 60.0 && g.mission_current().seq < 2 {
        g.advance(0.1);
        t += 0.1;
    }
    g.advance(2.0);
    assert_eq!(g.mission_current().seq, 2, "flying to the second waypoint");
    let away = (g.enu().xy() - Vector3::from(start).xy()).norm();
    assert!(away > 4.0, "{away:.1} m from home");
    let a = g
        .command(MavCmd::MAV_CMD_NAV_RETURN_TO_LAUNCH, [0.0; 7])
        .unwrap();
    assert_eq!(a.result, MavResult::MAV_RESULT_ACCEPTED);
    assert_rtl_lands_at_home(&mut g, Vector3::from(start), "RTL mid-mission");
}

/// RTL commanded while flying OFFBOARD position setpoints 3 m east and 2 m north of home.
#[test]
fn rtl_commanded_from_offboard_lands_at_home() {
    let start = [3.0, 2.0, 0.0];
    let mut g = ground_at(start);
    let (n, e, d) = ((start[1] + 2.0) as f32, (start[0] + 3.0) as f32, -5.0);
    for _ in 0..15 {
        g.position_setpoint(n, e, d);
        g.advance(0.1);
    }
    assert_eq!(g.set_mode(6, 0), MavResult::MAV_RESULT_ACCEPTED);
    assert_eq!(g.arm(true), MavResult::MAV_RESULT_ACCEPTED);
    for _ in 0..150 {
        g.position_setpoint(n, e, d);
        g.advance(0.1);
    }
    assert_eq!(g.v.mode(), Mode::Offboard);
    let p = g.enu();
    assert!(
        (p.x - f64::from(e)).abs() < 0.5 && (p.y - f64::from(n)).abs() < 0.5 && p.z > 4.0,
        "at the offboard setpoint: {p:?}"
    );
    let a = g
        .command(MavCmd::MAV_CMD_NAV_RETURN_TO_LAUNCH, [0.0; 7])
        .unwrap();
    assert_eq!(a.result, MavResult::MAV_RESULT_ACCEPTED);
    assert_rtl_lands_at_home(&mut g, Vector3::from(start), "RTL from OFFBOARD");
}
