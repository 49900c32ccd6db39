//! Fuzz of the bridge's telemetry path, in-process: datagrams → the bridge's UDP frame walker
//! (`link::parser::parse_datagram`, any version) → [`VehicleFilter`] → `messages::decode`.
//! Every message id of the common dialect with random payloads (NaN/±inf/huge floats, bad
//! enums), MAVLink 1/2 mixes, bad CRCs, truncated/oversized frames, unknown ids and flags,
//! random bytes, foreign systems. Nothing may panic; every frame is accounted for; broken
//! frames never yield a message; foreign systems never get through the filter.
//!
//! Case count: `PROPTEST_CASES` (default 20 000 datagrams of up to 8 frames here; a longer run:
//! `PROPTEST_CASES=200000 cargo test --release --test fuzz_telemetry`).

use mavlink::Message;
use mavlink::dialects::common::MavMessage;
use proptest::prelude::*;

use crate::util::junk::{self, Kind, Spec};
use adp_bridge::link::messages::{Telemetry, decode};
use adp_bridge::link::parser::{Inbound, parse_datagram};
use adp_bridge::link::{Discovery, VehicleFilter};

#[derive(Default, Debug)]
struct Tally {
    frames: u64,
    messages: u64,
    parse_errors: u64,
    accepted: u64,
    ignored: u64,
    decoded: u64,
    non_finite_positions: u64,
}

/// Everything the bridge's receive path does with a datagram `bytes`, received at `now` s: its
/// UDP transport's frame walker (`link::parser::parse_datagram`, no signing) → the filter →
/// the decoder.
fn feed_at(
    filter: &mut VehicleFilter,
    bytes: &[u8],
    now: f64,
    t: &mut Tally,
) -> Vec<(u8, MavMessage)> {
    let mut out = Vec::new();
    let mut events = 0usize;
    parse_datagram(bytes, None, false, |r| {
        events += 1;
        match r {
            Ok((h, Inbound::Mav(m))) => {
                t.messages += 1;
                let Ok(sysid) = u8::try_from(h.system_id) else {
                    t.ignored += 1;
                    return;
                };
                if filter.accept(sysid, h.component_id, &m, now) {
                    t.accepted += 1;
                    if let Some(tel) = decode(&m) {
                        t.decoded += 1;
                        if let Telemetry::Position { state, .. } = tel
                            && !state.is_finite()
                        {
                            t.non_finite_positions += 1;
                        }
                    }
                } else {
                    t.ignored += 1;
                }
                out.push((sysid, m));
            }
            Ok((_, Inbound::Extra(_))) => {
                // ArduPilot's EKF_STATUS_REPORT: not a telemetry message the filter sees.
                t.messages += 1;
                t.ignored += 1;
            }
            Err(_) => t.parse_errors += 1,
        }
    });
    // Bounded: every event consumes at least one byte.
    assert!(events <= bytes.len().max(1));
    out
}

/// [`feed_at`] one second after discovery started.
fn feed(filter: &mut VehicleFilter, bytes: &[u8], t: &mut Tally) -> Vec<(u8, MavMessage)> {
    feed_at(filter, bytes, 1.0, t)
}

fn new_filter() -> VehicleFilter {
    VehicleFilter::new(None, Discovery::default())
}

fn locked_filter() -> VehicleFilter {
    let mut f = new_filter();
    let hb = junk::encode(
        true,
        1,
        1,
        &MavMessage::HEARTBEAT(mavlink::dialects::common::HEARTBEAT_DATA {
            autopilot: mavlink::dialects::common::MavAutopilot::MAV_AUTOPILOT_PX4,
            ..Default::default()
        }),
    );
    let mut t = Tally::default();
    // Heard twice, the discovery window over: locked.
    feed_at(&mut f, &hb, 0.0, &mut t);
    feed_at(&mut f, &hb, 2.0, &mut t);
    assert_eq!(f.target(), Some(1));
    f
}

proptest! {
    #![proptest_config(junk::proptest_config(20_000))]

    /// Any mix of frames from any system, before and after locking onto the autopilot.
    #[test]
    fn telemetry_path_never_panics(specs in proptest::collection::vec(junk::spec(0..=255), 1..8)) {
        let _slot = crate::util::rig::cpu_slot_blocking(); // CPU-heavy: one share
        for mut filter in [new_filter(), locked_filter()] {
            let mut t = Tally::default();
            for s in &specs {
                t.frames += 1;
                let got = feed(&mut filter, &s.bytes(), &mut t);
                // A broken frame yields nothing of its own; the walker may resync onto bytes
                // inside it that happen to pass the 16-bit CRC (p ≈ 2⁻¹⁶ per candidate), but
                // never onto the damaged frame itself. And it is counted: at least one
                // rejection per broken frame.
                let bytes = s.bytes();
                if !bytes.is_empty() {
                    let mut probe = Tally::default();
                    feed(&mut filter.clone(), &bytes, &mut probe);
                    prop_assert!(
                        probe.parse_errors + probe.messages >= 1,
                        "{:?} frame left no trace", s.kind
                    );
                }
                if matches!(s.kind, Kind::BadCrc | Kind::Oversized | Kind::BadFlags | Kind::UnknownId) {
                    let id = s.msgid();
                    prop_assert!(
                        got.iter().all(|(sys, m)| !(*sys == s.sysid && m.message_id() == id) || s.payload.is_empty()),
                        "{:?} frame decoded as itself: {:?}", s.kind, got
                    );
                }
            }
            // And all of them in one datagram (frames back to back, like a router sends).
            let all: Vec<u8> = specs.iter().flat_map(Spec::bytes).collect();
            feed(&mut filter, &all, &mut t);
            prop_assert!(t.accepted + t.ignored == t.messages);
        }
    }

    /// After locking onto sysid 1, nothing from another system gets through, whatever it is.
    #[test]
    fn foreign_systems_never_pass_the_filter(specs in proptest::collection::vec(junk::spec(2..=255), 1..8)) {
        let _slot = crate::util::rig::cpu_slot_blocking(); // CPU-heavy: one share
        let mut filter = locked_filter();
        let mut t = Tally::default();
        for s in &specs {
            let mut s = s.clone();
            s.kind = Kind::Valid;
            feed(&mut filter, &s.bytes(), &mut t);
        }
        prop_assert_eq!(t.accepted, 0);
        prop_assert_eq!(t.ignored, t.messages);
    }
}

/// Every known message id with an all-0xFF and an all-0x7F payload (NaN / huge floats,
/// out-of-range enums) from the target autopilot, v1 and v2: counted, never a panic.
#[test]
fn every_message_id_with_extreme_fields() {
    let _slot = crate::util::rig::cpu_slot_blocking(); // CPU-heavy: one share
    let mut t = Tally::default();
    let mut filter = locked_filter();
    let ids = junk::known_ids();
    for &id in ids {
        for fill in [0xFFu8, 0x7F, 0x80, 0x00] {
            for v2 in [false, true] {
                if !v2 && id > 255 {
                    continue;
                }
                t.frames += 1;
                let b = junk::frame(v2, 0, 1, 1, id, &[fill; 255]);
                feed(&mut filter, &b, &mut t);
            }
        }
    }
    println!(
        "every message id ({} ids, {} frames): {} decoded messages, {} parse errors (counted as \
         rx_errors by the bridge), {} accepted, {} used as telemetry, {} non-finite positions \
         (the control loop trips NonFinite on those)",
        ids.len(),
        t.frames,
        t.messages,
        t.parse_errors,
        t.accepted,
        t.decoded,
        t.non_finite_positions
    );
    assert!(ids.len() > 200);
    assert_eq!(
        t.messages + t.parse_errors,
        t.frames,
        "a frame went missing"
    );
    assert!(t.non_finite_positions > 0);
}
