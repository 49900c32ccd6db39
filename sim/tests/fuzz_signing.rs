//! Fuzz of the sim's signature check ([`adp_sim::signing::Verifier`]): a correctly signed
//! frame of any message with any payload is accepted once; any single-bit change of it, a
//! replay, random bytes and frames signed with another key are never accepted, and every
//! rejection is counted.

#[path = "../../tests/util/junk.rs"]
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
    #![proptest_config(junk::proptest_config(20_000))]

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

/// `adp-sim --require-signing` with no key, an all-zero key or an unreadable key file
/// refuses to start (exit 2) with a message naming the problem, before binding anything.
#[test]
fn sim_binary_fails_closed() {
    let exe = env!("CARGO_BIN_EXE_adp-sim");
    let dir = std::env::temp_dir().join(format!("adp-sim-keys-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let zero = dir.join("zero.key");
    std::fs::write(&zero, "0".repeat(64)).unwrap();
    let short = dir.join("short.key");
    std::fs::write(&short, "deadbeef").unwrap();
    let z = zero.to_str().unwrap();
    let s = short.to_str().unwrap();
    let cases: [(Vec<&str>, &str); 4] = [
        (vec!["--require-signing"], "signing is required"),
        (
            vec!["--require-signing", "--signing-key-file", z],
            "all zeros",
        ),
        (vec!["--signing-key-file", s], "64 hex"),
        (
            vec!["--require-signing", "--signing-key-file", "/nonexistent/k"],
            "cannot read",
        ),
    ];
    for (args, needle) in cases {
        let out = std::process::Command::new(exe)
            .args(["--bind", "127.0.0.1:0", "--peer", "127.0.0.1:9"])
            .args(&args)
            .env_remove(adp_sim::signing::KEY_ENV)
            .output()
            .expect("run adp-sim");
        let err = String::from_utf8_lossy(&out.stderr);
        println!(
            "adp-sim {args:?} → exit {:?}: {}",
            out.status.code(),
            err.trim()
        );
        assert_eq!(out.status.code(), Some(2), "{err}");
        assert!(err.contains(needle), "{err:?} lacks {needle:?}");
    }
    std::fs::remove_dir_all(&dir).ok();
}
