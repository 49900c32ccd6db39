//! One loopback UDP test of `adp_sim::server::spawn`: free ports, every wait bounded, and the
//! sim it starts is stopped (the truth log is then complete).

use adp_sim::codec::{Frame, encode_v1, encode_v2, parse_datagram};
use adp_sim::server::{ServerConfig, spawn};
use mavlink::MavHeader;
use mavlink::dialects::common::*;
use std::net::{SocketAddr, UdpSocket};
use std::time::{Duration, Instant};

const GCS: MavHeader = MavHeader {
    system_id: 245,
    component_id: 190,
    sequence: 0,
};

fn recv_until<T>(
    sock: &UdpSocket,
    timeout: Duration,
    mut f: impl FnMut(&MavHeader, &MavMessage) -> Option<T>,
) -> Option<T> {
    let deadline = Instant::now() + timeout;
    let mut buf = [0u8; 2048];
    while Instant::now() < deadline {
        let Ok((n, _)) = sock.recv_from(&mut buf) else {
            continue;
        };
        for fr in parse_datagram(&buf[..n]) {
            if let Frame::Message(h, m, _) = fr
                && let Some(t) = f(&h, &m)
            {
                return Some(t);
            }
        }
    }
    None
}

fn command(cmd: MavCmd, p1: f32, p2: f32, p3: f32) -> MavMessage {
    MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
        param1: p1,
        param2: p2,
        param3: p3,
        param4: f32::NAN,
        param5: f32::NAN,
        param6: f32::NAN,
        param7: f32::NAN,
        command: cmd,
        target_system: 1,
        target_component: 1,
        confirmation: 0,
    })
}

#[test]
fn spawn_serves_udp_clients_and_stops_cleanly() {
    // The "peer" (where telemetry goes from the start, like 14540) and a second client that
    // only talks to the sim (like a script on another port).
    let peer = UdpSocket::bind("127.0.0.1:0").unwrap();
    peer.set_read_timeout(Some(Duration::from_millis(50)))
        .unwrap();
    let client = UdpSocket::bind("127.0.0.1:0").unwrap();
    client
        .set_read_timeout(Some(Duration::from_millis(50)))
        .unwrap();
    let log = std::env::temp_dir().join(format!("adp-sim-loopback-{}.csv", std::process::id()));
    let cfg = ServerConfig {
        bind: SocketAddr::from(([127, 0, 0, 1], 0)),
        peer: peer.local_addr().unwrap(),
        speed: 2.0,
        log: Some(log.clone()),
        ..ServerConfig::default()
    };
    let sim = spawn(cfg).unwrap();
    let addr = sim.local_addr();
    assert_ne!(addr.port(), 0);

    // Telemetry reaches the peer without it ever sending anything.
    let hb = recv_until(&peer, Duration::from_secs(5), |h, m| match m {
        MavMessage::HEARTBEAT(hb) if h.system_id == 1 && h.component_id == 1 => Some(hb.clone()),
        _ => None,
    })
    .expect("a HEARTBEAT at the peer");
    assert_eq!(hb.autopilot, MavAutopilot::MAV_AUTOPILOT_PX4);

    // A MAVLink 1 ARM from the second client is answered to that client.
    let arm = command(
        MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
        1.0,
        f32::NAN,
        f32::NAN,
    );
    client.send_to(&encode_v1(GCS, &arm), addr).unwrap();
    let ack = recv_until(&client, Duration::from_secs(5), |_, m| match m {
        MavMessage::COMMAND_ACK(a) if a.command == MavCmd::MAV_CMD_COMPONENT_ARM_DISARM => {
            Some(a.clone())
        }
        _ => None,
    })
    .expect("an ACK at the requester");
    assert_eq!(ack.result, MavResult::MAV_RESULT_ACCEPTED);
    assert_eq!((ack.target_system, ack.target_component), (245, 190));

    // Junk and foreign traffic are counted, not fatal.
    client.send_to(b"not mavlink at all", addr).unwrap();
    let mut foreign = arm.clone();
    if let MavMessage::COMMAND_LONG(c) = &mut foreign {
        c.target_system = 7;
    }
    client.send_to(&encode_v2(GCS, &foreign), addr).unwrap();

    // Take off (MAVLink 2 this time), and see the client get telemetry too.
    let takeoff = command(MavCmd::MAV_CMD_NAV_TAKEOFF, f32::NAN, f32::NAN, f32::NAN);
    client.send_to(&encode_v2(GCS, &takeoff), addr).unwrap();
    let z = recv_until(&client, Duration::from_secs(10), |_, m| match m {
        MavMessage::LOCAL_POSITION_NED(p) if p.z < -1.0 => Some(p.z),
        _ => None,
    })
    .expect("climbing");
    assert!(z < -1.0);
    assert!(sim.truth().is_some_and(|t| t.armed && t.p.z > 0.5));

    let stats = sim.stop().unwrap();
    assert!(stats.rx_messages >= 3);
    assert!(stats.rx_malformed >= 1);
    assert_eq!(stats.rx_foreign, 1);
    assert!(stats.final_armed);
    assert!(!stats.final_landed);
    assert!(stats.tx_datagrams > 10);

    // The truth log is complete and has the required columns. Deliberately spelled out here,
    // not taken from `adp_bridge::offline::flightlog` (whose columns share these names): adp-sim's
    // tests never depend on adp-bridge.
    let text = std::fs::read_to_string(&log).unwrap();
    let _ = std::fs::remove_file(&log);
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    for col in [
        "time_boot_ms",
        "x",
        "y",
        "z",
        "vx",
        "vy",
        "vz",
        "delta_vx",
        "delta_vy",
        "delta_vz",
        "thrust_n",
        "mode",
        "armed",
    ] {
        assert!(header.contains(&col), "column {col}");
    }
    let rows: Vec<&str> = lines.collect();
    assert_eq!(rows.len() as u64, stats.log_rows);
    let last: Vec<&str> = rows.last().unwrap().split(',').collect();
    assert_eq!(last.len(), header.len());
    let t_ms: f64 = last[0].parse().unwrap();
    assert!((t_ms / 1000.0 - stats.sim_time_s).abs() < 0.05);
}

#[test]
fn configs_sim_toml_parses_to_the_defaults_and_typos_name_the_key() {
    use adp_sim::config::FileConfig;
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../configs/sim.toml");
    let text = std::fs::read_to_string(path).unwrap();
    let cfg = FileConfig::from_toml(&text).unwrap();
    assert_eq!(
        cfg,
        FileConfig::default(),
        "configs/sim.toml documents the defaults"
    );
    let bad = text.replace("MIS_TAKEOFF_ALT = 2.5", "MIS_TAKEOF_ALT = 2.5");
    let err = FileConfig::from_toml(&bad).unwrap_err();
    assert!(err.contains("MIS_TAKEOF_ALT"), "{err}");
    let bad = text.replace("attitude = \"px4\"", "attitude = \"perfect\"");
    assert!(FileConfig::from_toml(&bad).unwrap_err().contains("perfect"));
}
