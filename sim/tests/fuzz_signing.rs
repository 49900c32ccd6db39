//! Fuzz of the sim's signature check ([`adp_sim::signing::Verifier`]): a correctly signed
//! frame of any message with any payload is accepted once; any single-bit change of it, a
//! replay, random bytes and frames signed with another key are never accepted, and every
//! rejection is counted.

#[path = "../../tests/support/junk.rs"]
mod junk;

use adp_sim::signing::{Signer, Verifier, parse_key};
use mavlink::dialects::common::MavMessage;
use mavlink::{MavHeader, MavlinkVersion, Message};
use proptest::prelude::*;

const KEY: &str = "8f3c1a0b5e6d7f8091a2b3c4d5e6f708192a3b4c5d6e7f8091a2b3c4d5e6f7a8";

/// A message of any id with random field values (payload bytes parsed by the dialect; the
/// id's default message when they do not parse, e.g. an out-of-range enum).
fn message(id_index: usize, payload: &[u8]) -> MavMessage {
    let ids = junk::known_ids();
    let id = ids[id_index % ids.len()];
    MavMessage::parse(MavlinkVersion::V2, id, payload)
        .ok()
        .or_else(|| MavMessage::default_message_from_id(id))
        .expect("known id")
}

proptest! {
    #![proptest_config(ProptestConfig {
        cases: junk::cases(20_000),
        failure_persistence: None,
        ..ProptestConfig::default()
    })]

    #[test]
    fn only_intact_fresh_signed_frames_pass(
        id_index in any::<usize>(),
        payload in proptest::collection::vec(any::<u8>(), 0..=255),
        sysid in 1u8..=255,
        bit in any::<usize>(),
        junk_bytes in proptest::collection::vec(any::<u8>(), 0..300),
    ) {
        let msg = message(id_index, &payload);
        let key = parse_key(KEY, "t").unwrap();
        let signer = Signer::new(&key, 0);
        let h = MavHeader { system_id: sysid.into(), component_id: 190, sequence: 0 };
        let frame = signer.encode(h, &msg);
        prop_assert!(!frame.is_empty());
        let mut v = Verifier::new(key.clone());
        // One bit flipped anywhere: never accepted.
        let mut bad = frame.clone();
        let k = bit % (bad.len() * 8);
        bad[k / 8] ^= 1 << (k % 8);
        prop_assert!(v.filter(&bad).is_empty(), "flipped bit {} accepted", k);
        // Random bytes, alone and in front of nothing: never accepted.
        prop_assert!(v.filter(&junk_bytes).is_empty());
        // Another key.
        let other = parse_key(&KEY.replace('8', "9"), "t").unwrap();
        prop_assert!(v.filter(&Signer::new(&other, 0).encode(h, &msg)).is_empty());
        // The intact frame: accepted once, then a replay.
        prop_assert_eq!(v.filter(&frame), frame.clone());
        prop_assert!(v.filter(&frame).is_empty());
        let s = v.stats().clone();
        prop_assert_eq!(s.accepted, 1);
        prop_assert!(s.replayed >= 1 && s.bad_signature >= 1);
        prop_assert!(s.rejected() >= 3);
    }
}
