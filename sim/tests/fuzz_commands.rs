//! Fuzz of the sim's command and setpoint handling ([`Vehicle::handle_datagram`], the path
//! every UDP datagram takes): every message id of the common dialect with random payloads
//! (NaN / ±inf / huge floats, bad enums), MAVLink 1/2, bad CRCs, truncated / oversized frames,
//! unknown ids and flags, random bytes, wrong target ids. Nothing panics, every datagram is
//! counted, the vehicle state stays finite, and nothing addressed to another system changes it.
//!
//! Case counts: the `cases` below (a longer run: `PROPTEST_CASES=100000 cargo test --release
//! -p adp-sim --test fuzz_commands`).

#[path = "../../tests/util/junk.rs"]
mod junk;

use adp_sim::config::{InitialMode, SimConfig};
use adp_sim::vehicle::{Vehicle, VehicleStats};
use mavlink::dialects::common::*;
use proptest::prelude::*;

fn flying_offboard() -> Vehicle {
    let cfg = SimConfig {
        mode: InitialMode::Offboard,
        ..SimConfig::paper()
    };
    Vehicle::new(cfg).expect("vehicle")
}

fn seen(s: &VehicleStats) -> u64 {
    s.rx_messages + s.rx_malformed + s.rx_unknown
}

fn finite(v: &Vehicle) -> bool {
    let t = v.truth();
    t.p.iter().chain(t.v.iter()).all(|c| c.is_finite()) && t.thrust_n.is_finite()
}

proptest! {
    #![proptest_config(junk::proptest_config(3000))]

    /// Junk of every kind from any system: counted, no panic, state finite.
    #[test]
    fn any_datagram_is_counted_and_harmless(specs in proptest::collection::vec(junk::spec(0..=255), 1..6)) {
        let mut v = flying_offboard();
        let mut t = 0.0;
        for s in &specs {
            let b = s.bytes();
            let before = seen(v.stats());
            t += 0.002;
            v.handle_datagram(t, &b);
            if !b.is_empty() {
                prop_assert!(seen(v.stats()) > before, "{:?} datagram left no trace", s.kind);
            }
        }
        let all: Vec<u8> = specs.iter().flat_map(junk::Spec::bytes).collect();
        v.handle_datagram(t + 0.002, &all);
        v.tick(t + 0.2);
        prop_assert!(finite(&v));
    }

    /// Commands and setpoints addressed to another system never change the vehicle.
    #[test]
    fn wrong_target_is_ignored(
        target in 2u8..=255,
        which in 0usize..4,
        p in proptest::array::uniform4(any::<f32>()),
    ) {
        let mut v = flying_offboard();
        v.tick(0.01);
        let (armed, mode) = (v.armed(), v.mode());
        let msg = rogue(which, target, p);
        let b = junk::encode(true, 245, 190, &msg);
        let foreign0 = v.stats().rx_foreign;
        v.handle_datagram(0.02, &b);
        prop_assert_eq!(v.stats().rx_foreign, foreign0 + 1);
        prop_assert_eq!((v.armed(), v.mode()), (armed, mode));
        prop_assert_eq!(v.stats().rx_setpoints, 0);
    }

    /// Attitude setpoints with any floats (NaN, ±inf, huge, denormal): a non-finite thrust
    /// or rate, or a non-unit / non-finite quaternion, is rejected and counted; the vehicle
    /// stays finite whatever is accepted.
    #[test]
    fn attitude_setpoint_fields_any_float(
        q in proptest::array::uniform4(any::<f32>()),
        thrust in any::<f32>(),
        rates in proptest::array::uniform3(any::<f32>()),
        mask in any::<u8>(),
    ) {
        let mut v = flying_offboard();
        let m = MavMessage::SET_ATTITUDE_TARGET(SET_ATTITUDE_TARGET_DATA {
            time_boot_ms: 0,
            q,
            body_roll_rate: rates[0],
            body_pitch_rate: rates[1],
            body_yaw_rate: rates[2],
            thrust,
            target_system: 1,
            target_component: 1,
            type_mask: AttitudeTargetTypemask::from_bits_truncate(mask),
            thrust_body: [0.0, 0.0, thrust],
        });
        let b = junk::encode(true, 1, 191, &m);
        let before = v.stats().rx_setpoints + v.stats().rx_invalid_setpoints;
        for k in 1..=50 {
            v.handle_datagram(0.004 * f64::from(k), &b);
        }
        let st = v.stats();
        prop_assert_eq!(st.rx_setpoints + st.rx_invalid_setpoints, before + 50);
        if mask & 64 == 0 && mask & 32 == 0 && !thrust.is_finite() {
            prop_assert_eq!(st.rx_setpoints, 0, "non-finite thrust accepted");
        }
        v.tick(0.5);
        prop_assert!(finite(&v), "state not finite after {:?}", v.truth());
    }
}

fn rogue(which: usize, target: u8, p: [f32; 4]) -> MavMessage {
    let cmd = |command, p1, p2, p3| {
        MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
            param1: p1,
            param2: p2,
            param3: p3,
            param4: p[3],
            param5: 0.0,
            param6: 0.0,
            param7: 0.0,
            command,
            target_system: target,
            target_component: 1,
            confirmation: 0,
        })
    };
    match which {
        0 => cmd(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, 0.0, 21196.0, p[2]),
        1 => cmd(MavCmd::MAV_CMD_DO_SET_MODE, 1.0, 4.0, 6.0),
        2 => cmd(MavCmd::MAV_CMD_NAV_LAND, p[0], p[1], p[2]),
        _ => MavMessage::SET_ATTITUDE_TARGET(SET_ATTITUDE_TARGET_DATA {
            time_boot_ms: 0,
            q: [1.0, 0.0, 0.0, 0.0],
            body_roll_rate: p[0],
            body_pitch_rate: p[1],
            body_yaw_rate: p[2],
            thrust: 0.0,
            target_system: target,
            target_component: 1,
            type_mask: AttitudeTargetTypemask::empty(),
            thrust_body: [0.0; 3],
        }),
    }
}

/// Every message id with extreme payloads (all 0xFF = NaN floats, 0x7F.., 0x80.., zeros)
/// from a GCS to the vehicle: counted, state finite.
#[test]
fn every_message_id_with_extreme_fields() {
    let mut v = flying_offboard();
    let ids = junk::known_ids();
    let mut t = 0.0;
    let mut frames = 0u64;
    let before = v.stats().clone();
    for &id in ids {
        for fill in [0xFFu8, 0x7F, 0x80, 0x00] {
            for v2 in [false, true] {
                if !v2 && id > 255 {
                    continue;
                }
                // Targets in the payload are whatever the fill makes them; sysid 1 is the
                // vehicle's own, so send as a GCS (245).
                let b = junk::frame(v2, 0, 245, 190, id, &[fill; 255]);
                t += 0.001;
                v.handle_datagram(t, &b);
                frames += 1;
            }
        }
    }
    v.tick(t + 1.0);
    let s = v.stats();
    println!(
        "sim, every message id ({} ids, {frames} frames): messages {}, malformed {}, unknown or \
         unhandled {}, foreign target {}, setpoints accepted {}, rejected {}; mode {}, armed {}",
        ids.len(),
        s.rx_messages - before.rx_messages,
        s.rx_malformed - before.rx_malformed,
        s.rx_unknown - before.rx_unknown,
        s.rx_foreign - before.rx_foreign,
        s.rx_setpoints - before.rx_setpoints,
        s.rx_invalid_setpoints - before.rx_invalid_setpoints,
        v.mode().name(),
        v.armed()
    );
    assert_eq!(
        (s.rx_messages - before.rx_messages) + (s.rx_malformed - before.rx_malformed),
        frames,
        "a frame went uncounted"
    );
    assert!(finite(&v));
}
