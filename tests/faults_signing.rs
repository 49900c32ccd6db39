//! MAVLink 2 signing: keys fail closed, three implementations agree (rust-mavlink's
//! `SigningData` on the bridge, `adp_sim::signing` in the sim, pymavlink's `setup_signing`),
//! forged / unsigned / replayed frames are rejected and counted.

mod support;

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

use adp_bridge::link::signing::{self as bsign, KeyError};
use adp_sim::signing::{Signer, Verifier, parse_key};
use mavlink::dialects::common::{self as mav, MavMessage};
use mavlink::{MAVLinkV2MessageRaw, MavHeader, MavlinkVersion, SigningData};

const KEY: &str = "8f3c1a0b5e6d7f8091a2b3c4d5e6f708192a3b4c5d6e7f8091a2b3c4d5e6f7a8";
const OTHER: &str = "1111111111111111111111111111111111111111111111111111111111111111";

fn py() -> Option<PathBuf> {
    let p = Path::new(env!("CARGO_MANIFEST_DIR")).join(".venv/bin/python");
    p.exists().then_some(p)
}

fn script() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/support/pymavlink_signing.py")
}

fn unhex(s: &str) -> Vec<u8> {
    (0..s.len())
        .step_by(2)
        .map(|i| u8::from_str_radix(&s[i..i + 2], 16).expect("hex"))
        .collect()
}

fn hex(b: &[u8]) -> String {
    b.iter().map(|x| format!("{x:02x}")).collect()
}

/// Run the pymavlink helper; `None` if the venv is missing (scripts/check.sh creates it).
fn pymavlink(args: &[&str], stdin: &str) -> Option<String> {
    let Some(python) = py() else {
        println!("SKIPPED pymavlink interop: .venv/bin/python missing (run scripts/check.sh)");
        return None;
    };
    let mut child = Command::new(python)
        .arg(script())
        .args(args)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .expect("python");
    child
        .stdin
        .take()
        .expect("stdin")
        .write_all(stdin.as_bytes())
        .expect("write");
    let out = child.wait_with_output().expect("python run");
    assert!(out.status.success(), "pymavlink helper failed");
    Some(String::from_utf8(out.stdout).expect("utf8"))
}

fn gcs() -> MavHeader {
    MavHeader {
        system_id: 245,
        component_id: 190,
        sequence: 0,
    }
}

fn arm(p1: f32) -> MavMessage {
    MavMessage::COMMAND_LONG(mav::COMMAND_LONG_DATA {
        param1: p1,
        param2: 21196.0,
        command: mav::MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
        target_system: 1,
        target_component: 1,
        ..Default::default()
    })
}

/// Signed by the bridge's configuration (rust-mavlink).
fn bridge_signed(msg: &MavMessage) -> Vec<u8> {
    let key = bsign::parse_key(KEY, "test").unwrap();
    let data = SigningData::from_config(bsign::config(&key, true));
    let mut b = Vec::new();
    mavlink::write_versioned_msg_signed(&mut b, MavlinkVersion::V2, gcs(), msg, Some(&data))
        .unwrap();
    b
}

/// `frame` re-signed with `key` and the signing timestamp `ts`.
fn resign(frame: &[u8], key: &str, ts: u64) -> Vec<u8> {
    let mut buf = [0u8; mavlink::consts::MAX_FRAME_SIZE];
    buf[..frame.len()].copy_from_slice(frame);
    let mut raw = MAVLinkV2MessageRaw::from_bytes_unparsed(buf);
    raw.signature_timestamp_bytes_mut()
        .copy_from_slice(&ts.to_le_bytes()[..6]);
    let mut sig = [0u8; 6];
    raw.calculate_signature(parse_key(key, "t").unwrap().bytes(), &mut sig);
    raw.signature_value_mut().copy_from_slice(&sig);
    raw.as_slice()[..frame.len()].to_vec()
}

#[test]
fn keys_fail_closed_with_clear_messages() {
    let dir = std::env::temp_dir().join(format!("adp-keys-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let write = |name: &str, text: &str| {
        let p = dir.join(name);
        std::fs::write(&p, text).unwrap();
        p
    };
    let good = write("good.key", &format!("{KEY}\n"));
    let zero = write("zero.key", &"0".repeat(64));
    let short = write("short.key", "abcdef");
    let nonhex = write("nonhex.key", &format!("{}xyz", &KEY[..61]));
    let missing = dir.join("missing.key");
    let unreadable = dir.clone(); // a directory: read_to_string fails
    let cases: [(&Path, &[&str]); 5] = [
        (&zero, &["all zeros", "zero.key"]),
        (&short, &["malformed", "64 hex", "short.key"]),
        (&nonhex, &["malformed", "non-hex", "nonhex.key"]),
        (&missing, &["cannot read", "missing.key"]),
        (&unreadable, &["cannot read"]),
    ];
    for (p, needles) in cases {
        for require in [false, true] {
            let e = bsign::resolve(Some(p), require).unwrap_err().to_string();
            println!("{} → {e}", p.display());
            for n in needles {
                assert!(e.contains(n), "{e:?} lacks {n:?}");
            }
            assert!(!e.contains(&KEY[..8]), "key material in the message");
        }
    }
    let k = bsign::resolve(Some(&good), true).unwrap().expect("key");
    assert_eq!(format!("{k:?}"), "SigningKey(<redacted>)");
    // No key at all: fine without --require-signing (when the variable is unset), an error
    // with it.
    if std::env::var_os(bsign::KEY_ENV).is_none() {
        assert!(bsign::resolve(None, false).unwrap().is_none());
        let e = bsign::resolve(None, true).unwrap_err();
        assert!(matches!(e, KeyError::Missing));
        assert!(e.to_string().contains("--signing-key-file"), "{e}");
    }
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn implementations_agree_and_forgeries_are_rejected() {
    let key = parse_key(KEY, "test").unwrap();
    // 1. Bridge (rust-mavlink) → sim verifier.
    let mut v = Verifier::new(key.clone());
    let msgs = [arm(0.0), arm(1.0)];
    for m in &msgs {
        let f = bridge_signed(m);
        assert_eq!(v.filter(&f), f, "bridge-signed frame rejected by the sim");
    }
    // 2. Sim signer → rust-mavlink verification (the bridge's receive path).
    let signer = Signer::new(&key, 0);
    let from_sim = signer.encode(
        MavHeader {
            system_id: 1,
            component_id: 1,
            sequence: 0,
        },
        &MavMessage::HEARTBEAT(mav::HEARTBEAT_DATA::default()),
    );
    let data = SigningData::from_config(bsign::config(&key, true));
    let mut buf = [0u8; mavlink::consts::MAX_FRAME_SIZE];
    buf[..from_sim.len()].copy_from_slice(&from_sim);
    assert!(data.verify_signature(&MAVLinkV2MessageRaw::from_bytes_unparsed(buf)));
    // 3. Forgeries: wrong key, unsigned, MAVLink 1, replay, old timestamp, tampered.
    let mut v = Verifier::new(key.clone());
    let good = bridge_signed(&arm(0.0));
    let wrong = resign(&good, OTHER, adp_sim::signing::now_timestamp());
    let mut unsigned = Vec::new();
    mavlink::write_versioned_msg(&mut unsigned, MavlinkVersion::V2, gcs(), &arm(0.0)).unwrap();
    let mut v1 = Vec::new();
    mavlink::write_versioned_msg(&mut v1, MavlinkVersion::V1, gcs(), &arm(0.0)).unwrap();
    let two_minutes = 2 * 60 * 100_000;
    let old = resign(&good, KEY, adp_sim::signing::now_timestamp() - two_minutes);
    let mut tampered = good.clone();
    tampered[14] ^= 0x40;
    for f in [&wrong, &unsigned, &v1, &old, &tampered] {
        assert!(v.filter(f).is_empty());
    }
    assert_eq!(v.filter(&good), good);
    assert!(v.filter(&good).is_empty(), "replay accepted");
    let s = v.stats();
    println!("verifier: {s:?}");
    assert_eq!(
        (s.bad_signature, s.unsigned, s.replayed, s.accepted),
        (2, 2, 2, 1)
    );
    assert_eq!(s.rejected_commands, 6);

    // 4. pymavlink (setup_signing) ↔ both Rust implementations.
    let Some(out) = pymavlink(&["sign", KEY], "") else {
        return;
    };
    let frames: Vec<Vec<u8>> = out.lines().map(unhex).collect();
    assert_eq!(frames.len(), 3);
    let mut v = Verifier::new(key.clone());
    for f in &frames {
        assert_eq!(&v.filter(f), f, "pymavlink frame rejected by the sim");
        let mut buf = [0u8; mavlink::consts::MAX_FRAME_SIZE];
        buf[..f.len()].copy_from_slice(f);
        assert!(
            data.verify_signature(&MAVLinkV2MessageRaw::from_bytes_unparsed(buf)),
            "pymavlink frame rejected by rust-mavlink"
        );
    }
    let mut wrong_key = Verifier::new(parse_key(OTHER, "t").unwrap());
    for f in &frames {
        assert!(wrong_key.filter(f).is_empty());
    }
    assert_eq!(wrong_key.stats().rejected_commands, 2);
    assert_eq!(wrong_key.stats().rejected_setpoints, 1);
    let ours = [
        hex(&bridge_signed(&arm(1.0))),
        hex(&signer.encode(gcs(), &arm(1.0))),
        hex(&wrong),
        hex(&unsigned),
    ]
    .join("\n");
    let verdicts = pymavlink(&["verify", KEY], &ours).expect("python");
    println!("pymavlink on ours: {}", verdicts.replace('\n', "; "));
    let v: Vec<&str> = verdicts.lines().collect();
    assert!(v[0].starts_with("ok COMMAND_LONG"), "{v:?}");
    assert!(v[1].starts_with("ok COMMAND_LONG"), "{v:?}");
    assert!(v[2].starts_with("bad"), "{v:?}");
}
