//! MAVLink 2 signing: keys fail closed, three implementations agree (rust-mavlink's
//! `SigningData` on the bridge, `adp_sim::signing` in the sim, pymavlink's `setup_signing`),
//! forged / unsigned / replayed frames are rejected and counted.

use crate::util::rig as support;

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
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/util/pymavlink_signing.py")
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

/// Signed by the bridge's configuration (rust-mavlink). One signing state for the whole test
/// binary, as on a link: its timestamps only go up (two fresh states could stamp two frames
/// within the same 10 µs tick, and the second would rightly be taken for a replay).
fn bridge_signed(msg: &MavMessage) -> Vec<u8> {
    static DATA: std::sync::OnceLock<SigningData> = std::sync::OnceLock::new();
    let data = DATA.get_or_init(|| {
        let key = bsign::parse_key(KEY, "test").unwrap();
        SigningData::from_config(bsign::config(&key, true))
    });
    let mut b = Vec::new();
    mavlink::write_versioned_msg_signed(&mut b, MavlinkVersion::V2, gcs(), msg, Some(data))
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
    // The two programs read the key file with their own code: same bytes.
    let bridge_key = bsign::parse_key(KEY, "test").unwrap();
    assert_eq!(bridge_key.bytes(), key.bytes());
    let data = SigningData::from_config(bsign::config(&bridge_key, true));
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

// ---------------------------------------------------------------- end to end over UDP

/// A key file in a fresh temp dir (removed by the caller).
fn key_file(tag: &str, key: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("adp-sign-{}-{tag}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let p = dir.join("mavlink.key");
    std::fs::write(&p, key).unwrap();
    p
}

fn command(cmd: mav::MavCmd, p1: f32, p2: f32, p3: f32) -> MavMessage {
    MavMessage::COMMAND_LONG(mav::COMMAND_LONG_DATA {
        param1: p1,
        param2: p2,
        param3: p3,
        command: cmd,
        target_system: 1,
        target_component: 1,
        ..Default::default()
    })
}

/// What a rogue on the sim's UDP port sends: force-DISARM, DO_SET_MODE(AUTO_LAND) and a
/// zero-thrust attitude setpoint, as a GCS (245/190).
fn attack() -> [MavMessage; 3] {
    [
        command(mav::MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, 0.0, 21196.0, 0.0),
        command(mav::MavCmd::MAV_CMD_DO_SET_MODE, 1.0, 4.0, 6.0),
        MavMessage::SET_ATTITUDE_TARGET(mav::SET_ATTITUDE_TARGET_DATA {
            q: [1.0, 0.0, 0.0, 0.0],
            thrust: 0.0,
            target_system: 1,
            target_component: 1,
            type_mask: mav::AttitudeTargetTypemask::from_bits_truncate(7),
            ..Default::default()
        }),
    ]
}

struct Attack {
    sent: u64,
    truth: adp_sim::vehicle::TruthRow,
    sim: adp_sim::server::SimStats,
    bridge: Result<adp_bridge::app::Summary, String>,
    airborne_disarm: bool,
}

/// Fly a hover with the bridge; once in OFFBOARD, a rogue sends [`attack`] every 10 ms (wall)
/// for 2 s vehicle time: unsigned, signed with a wrong key, and replays of a genuine bridge
/// packet captured by the proxy.
async fn fly_under_attack(signing: bool) -> Attack {
    let _slot = support::flight_slot().await;
    use crate::util::fault_proxy::Dir;
    use support::{Rig, bridge_config, demo_sim, fly_with, wall};
    const SPEED: f64 = 4.0;
    support::init_tracing();
    let path = key_file(if signing { "on" } else { "off" }, KEY);
    let setup = adp_sim::server::SigningSetup {
        key: signing.then(|| parse_key(KEY, "test").unwrap()),
        require: signing,
    };
    let mut rig = Rig::start_signed(SPEED, 21, demo_sim(), setup);
    let mut cfg = bridge_config("hover", 6.0, adp_bridge::app::EndAction::Hold, SPEED);
    if signing {
        cfg.link.signing_key_file = Some(path.clone());
        cfg.link.require_signing = true;
    }
    let sim_addr = rig.sim.as_ref().unwrap().local_addr();
    let conn = rig.connect().await;
    let rogue = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    let mut sent = 0u64;
    let mut airborne_disarm = false;
    let r = fly_with(cfg, conn, std::time::Duration::from_secs(60), async {
        rig.wait_truth(std::time::Duration::from_secs(30), |t| {
            t.armed && t.mode.name() == "OFFBOARD" && t.p.z > 2.0
        })
        .await
        .expect("never reached offboard flight");
        // A genuine packet of the bridge, captured on the wire.
        let captured = rig
            .proxy
            .events()
            .into_iter()
            .filter(|e| e.dir == Dir::ToSim)
            .find_map(|e| e.bytes)
            .expect("bridge traffic");
        let wrong = parse_key(OTHER, "t").unwrap();
        let forger = Signer::new(&wrong, 0);
        let end = std::time::Instant::now() + wall(2.0, SPEED);
        while std::time::Instant::now() < end {
            for m in attack() {
                let mut plain = Vec::new();
                mavlink::write_versioned_msg(&mut plain, MavlinkVersion::V2, gcs(), &m).unwrap();
                for d in [plain, forger.encode(gcs(), &m), captured.clone()] {
                    rogue.send_to(&d, sim_addr).ok();
                    sent += 1;
                }
            }
            if let Some(t) = rig.truth()
                && !t.armed
                && t.p.z > 1.0
            {
                airborne_disarm = true;
            }
            tokio::time::sleep(std::time::Duration::from_millis(10)).await;
        }
    })
    .await;
    let truth = rig.truth().expect("truth");
    let sim = rig.stop_sim();
    std::fs::remove_dir_all(path.parent().unwrap()).ok();
    Attack {
        sent,
        truth,
        sim,
        bridge: r.map_err(|e| format!("{e:#}")),
        airborne_disarm,
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn rogue_commands_and_setpoints_rejected_when_signing_is_on() {
    let a = fly_under_attack(true).await;
    let s = &a.sim.signing;
    println!(
        "signing on: rogue sent {} datagrams (DISARM, DO_SET_MODE, attitude setpoint: unsigned, \
         wrong key, replayed capture); sim dropped {} commands and {} setpoints ({} unsigned, \
         {} bad signature, {} replayed), accepted {} signed frames; vehicle: mode {}, armed {}, \
         z {:.2} m; failsafes {}; bridge: {:?}",
        a.sent,
        s.rejected_commands,
        s.rejected_setpoints,
        s.unsigned,
        s.bad_signature,
        s.replayed,
        s.accepted,
        a.truth.mode.name(),
        a.truth.armed,
        a.truth.p.z,
        a.sim.failsafes,
        a.bridge.as_ref().map(|x| x.metrics.rms())
    );
    assert!(a.bridge.is_ok(), "flight failed: {:?}", a.bridge.err());
    assert!(
        !a.airborne_disarm,
        "the rogue disarmed the vehicle in the air"
    );
    assert!(a.truth.armed && a.truth.p.z > 2.0);
    assert_eq!(a.sim.failsafes, 0);
    assert!(s.rejected_commands >= a.sent / 9 * 4, "{s:?}");
    assert!(s.rejected_setpoints >= a.sent / 9, "{s:?}");
    assert!(
        s.replayed >= a.sent / 9,
        "captured packet replay accepted: {s:?}"
    );
    assert!(
        s.accepted > 100,
        "the bridge's own traffic was not accepted"
    );
}

/// Baseline: the same attack on an unsigned link (what PX4 accepts without signing).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn unsigned_link_lets_a_rogue_disarm_in_flight() {
    let a = fly_under_attack(false).await;
    println!(
        "signing off: rogue sent {} datagrams; vehicle disarmed in the air: {}; end: mode {}, \
         armed {}, z {:.2} m; bridge: {:?}",
        a.sent,
        a.airborne_disarm,
        a.truth.mode.name(),
        a.truth.armed,
        a.truth.p.z,
        a.bridge.as_ref().map(|x| x.metrics.rms())
    );
    assert!(
        a.airborne_disarm,
        "expected the unsigned link to accept the rogue DISARM"
    );
}

/// pymavlink with `setup_signing` (same key) talks to `adp-sim --require-signing` over UDP:
/// it verifies the sim's signed HEARTBEATs and gets its signed ARM acknowledged; with
/// another key it gets nothing.
#[test]
fn pymavlink_setup_signing_interoperates_with_the_sim() {
    if py().is_none() {
        println!("SKIPPED pymavlink interop: .venv/bin/python missing (run scripts/check.sh)");
        return;
    }
    let run = |key: &str| {
        let peer = std::net::SocketAddr::from(([127, 0, 0, 1], 9));
        let sim = adp_sim::server::spawn_signed(
            adp_sim::server::ServerConfig {
                bind: std::net::SocketAddr::from(([127, 0, 0, 1], 0)),
                peer,
                speed: 4.0,
                ..Default::default()
            },
            adp_sim::server::SigningSetup {
                key: Some(parse_key(KEY, "test").unwrap()),
                require: true,
            },
        )
        .expect("sim");
        let port = sim.local_addr().port().to_string();
        let out = pymavlink(&["udp", key, &port], "").expect("python");
        let stats = sim.stop().expect("sim stop");
        (out, stats)
    };
    let (good, st) = run(KEY);
    println!(
        "pymavlink, same key: {}; sim signing {:?}",
        good.replace('\n', "; "),
        st.signing
    );
    assert!(good.contains("ack 400 0"), "{good}");
    assert!(!good.contains("hb 0\n"), "{good}");
    assert!(
        st.signing.accepted >= 2 && st.signing.rejected() == 0,
        "{:?}",
        st.signing
    );
    let (bad, st) = run(OTHER);
    println!(
        "pymavlink, other key: {}; sim signing {:?}",
        bad.replace('\n', "; "),
        st.signing
    );
    assert!(bad.contains("ack 400 -1"), "{bad}");
    assert_eq!(st.signing.accepted, 0);
    // It only sends HEARTBEATs (the ARM waits for the vehicle's, which never come).
    assert!(st.signing.bad_signature >= 1);
}

/// Both binaries refuse to start with `--require-signing` and no usable key.
#[test]
fn bridge_binary_fails_closed() {
    let exe = env!("CARGO_BIN_EXE_adp-bridge");
    let zero = key_file("zero", &"0".repeat(64));
    for args in [
        vec!["fly", "--require-signing"],
        vec![
            "fly",
            "--require-signing",
            "--signing-key-file",
            zero.to_str().unwrap(),
        ],
        vec!["fly", "--signing-key-file", "/nonexistent/adp.key"],
    ] {
        let out = Command::new(exe)
            .args(&args)
            .args(["--connect", "udpin:127.0.0.1:0"])
            .env_remove(bsign::KEY_ENV)
            .output()
            .expect("run adp-bridge");
        let err = String::from_utf8_lossy(&out.stderr);
        println!(
            "adp-bridge {args:?} → exit {:?}: {}",
            out.status.code(),
            err.trim()
        );
        assert!(!out.status.success());
        assert!(
            err.contains("signing key") || err.contains("signing is required"),
            "{err}"
        );
    }
    std::fs::remove_dir_all(zero.parent().unwrap()).ok();
}
