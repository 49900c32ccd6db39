//! `adp-bridge serve` (issue 22, item 4) on adp-sim behind the fault proxy: idle without arming
//! until a trigger, MAV_CMD_MISSION_START answered (DENIED with item numbers, ACCEPTED when
//! idle, TEMPORARILY_REJECTED in flight and while the autopilot is gone), the mission flown
//! and landed, idle again across an autopilot reboot, SIGUSR1 as the second trigger, stop.

use crate::util::rig as support;

use std::time::{Duration, Instant};

use adp_bridge::app::EndAction;
use adp_bridge::app::service::{AckCounts, Service, Trigger};
use adp_bridge::app::{Config, Outcome};
use adp_bridge::link::parser::{Inbound, parse_datagram};
use mavlink::dialects::common::{COMMAND_LONG_DATA, MavCmd, MavMessage, MavResult};
use tokio_util::sync::CancellationToken;

use crate::util::fault_proxy::{Dir, FaultProxy};
use crate::util::junk::encode;
use support::{Rig, bridge_config, demo_sim, ids, init_tracing, spawn_sim};

const SPEED: f64 = 4.0;

/// MAV_CMD_MISSION_START from a GCS (255/190) to the bridge (1/191), first/last item given.
fn mission_start(first: f32, last: f32) -> Vec<u8> {
    let cmd = MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
        target_system: 1,
        target_component: 191,
        command: MavCmd::MAV_CMD_MISSION_START,
        param1: first,
        param2: last,
        ..Default::default()
    });
    encode(true, 255, 190, &cmd)
}

/// The bridge's COMMAND_ACKs to 255/190 seen by the proxy after `after`, in order.
fn acks_after(proxy: &FaultProxy, after: Instant) -> Vec<MavResult> {
    let mut out = Vec::new();
    for e in proxy.events() {
        let (Some(bytes), Dir::ToSim) = (&e.bytes, e.dir) else {
            continue;
        };
        if e.at <= after || !e.msg_ids.contains(&77) {
            continue;
        }
        parse_datagram(bytes, None, false, |r| {
            if let Ok((h, Inbound::Mav(MavMessage::COMMAND_ACK(a)))) = r
                && h.component_id == 191
                && a.command == MavCmd::MAV_CMD_MISSION_START
                && (a.target_system, a.target_component) == (255, 190)
            {
                out.push(a.result);
            }
        });
    }
    out
}

/// Inject `bytes` and wait (≤ 5 s) for the bridge's answer.
async fn ask(proxy: &FaultProxy, bytes: &[u8]) -> MavResult {
    let t0 = Instant::now();
    assert!(proxy.inject(bytes));
    let deadline = t0 + Duration::from_secs(5);
    while Instant::now() < deadline {
        if let Some(r) = acks_after(proxy, t0).first() {
            return *r;
        }
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
    panic!("no COMMAND_ACK to MAV_CMD_MISSION_START within 5 s");
}

/// COMMAND_LONGs (arming, modes) the bridge sent the vehicle since `after`.
fn commands_after(proxy: &FaultProxy, after: Instant) -> usize {
    proxy
        .events()
        .iter()
        .filter(|e| e.dir == Dir::ToSim && e.at > after && e.msg_ids.contains(&ids::COMMAND_LONG))
        .count()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn serve_idles_flies_on_each_trigger_and_idles_again() {
    init_tracing();
    let _slot = support::flight_slot().await;
    let mut rig = Rig::start(SPEED, 22, demo_sim());
    let mut raw = bridge_config("hover", 3.0, EndAction::Land, SPEED);
    raw.mission.altitude = 2.0;
    raw.mission.climb_s = 4.0;
    raw.mission.hold_s = 1.0;
    let cfg = Config::try_from(raw).unwrap();
    let conn = rig.connect().await;
    let stop = CancellationToken::new();
    let (usr1, signals) = tokio::sync::mpsc::channel(4);
    let service = Service::new(cfg, signals, stop.clone()).unwrap();
    let t_start = Instant::now();
    let serving = tokio::spawn(service.run_on(conn));

    // Idle: heartbeats to the vehicle, no command, no arming, for 8 s of vehicle time.
    let deadline = Instant::now() + Duration::from_secs(10);
    while !rig
        .proxy
        .events()
        .iter()
        .any(|e| e.dir == Dir::ToSim && e.msg_ids.contains(&0))
    {
        assert!(Instant::now() < deadline, "the idle bridge never heartbeat");
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    tokio::time::sleep(Duration::from_secs_f64(8.0 / SPEED)).await;
    assert_eq!(
        commands_after(&rig.proxy, t_start),
        0,
        "the idle bridge commanded the vehicle"
    );
    assert!(!rig.truth().expect("truth").armed, "armed while idle");

    // The bridge flies its configured mission: item numbers are refused for good.
    assert_eq!(
        ask(&rig.proxy, &mission_start(2.0, 5.0)).await,
        MavResult::MAV_RESULT_DENIED
    );
    assert!(!rig.truth().unwrap().armed);
    // Idle and the autopilot heard: accepted, and flown.
    assert_eq!(
        ask(&rig.proxy, &mission_start(0.0, 0.0)).await,
        MavResult::MAV_RESULT_ACCEPTED
    );
    rig.wait_truth(Duration::from_secs(20), |t| t.armed && t.p.z > 1.0)
        .await
        .expect("the triggered mission never took off");
    // In flight: a second trigger is refused for now, SIGUSR1 ignored.
    assert_eq!(
        ask(&rig.proxy, &mission_start(0.0, 0.0)).await,
        MavResult::MAV_RESULT_TEMPORARILY_REJECTED
    );
    usr1.send(()).await.unwrap();
    rig.wait_truth(Duration::from_secs(30), |t| !t.armed && t.landed)
        .await
        .expect("the mission never landed and disarmed");

    // The autopilot reboots while the bridge idles: it waits for it again.
    rig.stop_sim();
    tokio::time::sleep(Duration::from_secs_f64(6.0 / SPEED)).await;
    assert_eq!(
        ask(&rig.proxy, &mission_start(0.0, 0.0)).await,
        MavResult::MAV_RESULT_TEMPORARILY_REJECTED,
        "a trigger while the autopilot is gone"
    );
    let sim2 = spawn_sim(rig.proxy.sim_side_addr(), SPEED, demo_sim());
    rig.proxy.set_sim(sim2.local_addr());
    rig.sim = Some(sim2);
    // Heard again (its heartbeats reach the bridge), then SIGUSR1 flies the mission once more.
    tokio::time::sleep(Duration::from_secs_f64(6.0 / SPEED)).await;
    let t_sig = Instant::now();
    usr1.send(()).await.unwrap();
    rig.wait_truth(Duration::from_secs(20), |t| t.armed && t.p.z > 1.0)
        .await
        .expect("SIGUSR1 after the reboot never flew");
    rig.wait_truth(Duration::from_secs(30), |t| !t.armed && t.landed)
        .await
        .expect("the second mission never landed");
    assert!(commands_after(&rig.proxy, t_sig) > 0);

    stop.cancel();
    let report = tokio::time::timeout(Duration::from_secs(10), serving)
        .await
        .expect("serve did not stop within 10 s")
        .unwrap()
        .expect("serve failed");
    rig.stop_sim();
    let triggers: Vec<Trigger> = report.missions.iter().map(|m| m.trigger).collect();
    assert_eq!(
        triggers,
        vec![
            Trigger::Command {
                sysid: 255,
                compid: 190
            },
            Trigger::Signal
        ],
        "{report:?}"
    );
    for m in &report.missions {
        assert_eq!(m.outcome, Outcome::Completed, "{m:?}");
    }
    assert_eq!(
        report.acks,
        AckCounts {
            accepted: 1,
            temporarily_rejected: 2,
            denied: 1,
            unsupported: 0
        }
    );
    // DENIED, the two TEMPORARILY_REJECTED and the SIGUSR1 in flight.
    assert_eq!(report.refused, 4, "{report:?}");
}

/// `mission.start = "at_boot"`: flown once when the autopilot is first heard, with no
/// trigger; then idle, and a broadcast MISSION_START (component 0: the autopilot's business)
/// is neither answered nor flown.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn serve_at_boot_flies_once_and_ignores_broadcasts() {
    init_tracing();
    let _slot = support::flight_slot().await;
    let mut rig = Rig::start(SPEED, 23, demo_sim());
    let mut raw = bridge_config("hover", 2.0, EndAction::Land, SPEED);
    raw.mission.start = adp_bridge::app::config::StartMode::AtBoot;
    raw.mission.altitude = 2.0;
    raw.mission.climb_s = 4.0;
    raw.mission.hold_s = 1.0;
    let cfg = Config::try_from(raw).unwrap();
    let conn = rig.connect().await;
    let stop = CancellationToken::new();
    let (_usr1, signals) = tokio::sync::mpsc::channel(4);
    let serving = tokio::spawn(
        Service::new(cfg, signals, stop.clone())
            .unwrap()
            .run_on(conn),
    );
    rig.wait_truth(Duration::from_secs(20), |t| t.armed && t.p.z > 1.0)
        .await
        .expect("at_boot never took off");
    rig.wait_truth(Duration::from_secs(30), |t| !t.armed && t.landed)
        .await
        .expect("the at_boot mission never landed");
    // Idle again: not flown a second time, a broadcast command not taken.
    tokio::time::sleep(Duration::from_secs_f64(8.0 / SPEED)).await;
    let t0 = Instant::now();
    let mut cmd = COMMAND_LONG_DATA {
        target_system: 1,
        target_component: 0,
        command: MavCmd::MAV_CMD_MISSION_START,
        ..Default::default()
    };
    assert!(rig.proxy.inject(&encode(
        true,
        255,
        190,
        &MavMessage::COMMAND_LONG(cmd.clone())
    )));
    cmd.target_component = 191;
    cmd.command = MavCmd::MAV_CMD_COMPONENT_ARM_DISARM;
    assert!(
        rig.proxy
            .inject(&encode(true, 255, 190, &MavMessage::COMMAND_LONG(cmd)))
    );
    tokio::time::sleep(Duration::from_secs_f64(8.0 / SPEED)).await;
    assert!(
        acks_after(&rig.proxy, t0).is_empty(),
        "a broadcast MISSION_START was answered"
    );
    assert_eq!(
        commands_after(&rig.proxy, t0),
        0,
        "the bridge commanded the vehicle"
    );
    assert!(!rig.truth().unwrap().armed);
    stop.cancel();
    let report = tokio::time::timeout(Duration::from_secs(10), serving)
        .await
        .expect("serve did not stop")
        .unwrap()
        .expect("serve failed");
    rig.stop_sim();
    assert_eq!(report.missions.len(), 1, "{report:?}");
    assert_eq!(report.missions[0].trigger, Trigger::Boot);
    assert_eq!(report.missions[0].outcome, Outcome::Completed);
    assert!(
        report.missions[0].rms_m > 0.0 && report.missions[0].rms_m < 0.3,
        "{report:?}"
    );
    // The ARM_DISARM addressed to the bridge: UNSUPPORTED (the bridge takes only MISSION_START).
    assert_eq!(
        report.acks,
        AckCounts {
            unsupported: 1,
            ..AckCounts::default()
        }
    );
}

const BIN: &str = env!("CARGO_BIN_EXE_adp-bridge");

fn repo(path: &str) -> std::path::PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join(path)
}

/// The packaged config (deploy/bridge.toml → /etc/adp-bridge/bridge.toml) parses and
/// validates, says on_command, and logs into the unit's StateDirectory; the unit reads it.
#[test]
fn service_hardware_config_and_unit_agree() {
    use adp_bridge::app::RawConfig;
    use adp_bridge::app::config::StartMode;
    let mut raw = RawConfig::load(&repo("deploy/bridge.toml")).expect("deploy/bridge.toml");
    assert_eq!(raw.mission.start, StartMode::OnCommand);
    assert!(raw.connect.starts_with("serial:"), "{}", raw.connect);
    assert!(raw.link.reconnect);
    let log = raw.log.clone().expect("a flight log");
    assert!(log.starts_with("/var/lib/adp-bridge/"), "{}", log.display());
    // Validated as the service would (the log redirected: /var/lib may not exist here).
    let dir = crate::util::fake::temp_dir("service-config");
    raw.log = Some(dir.join("flight.csv"));
    let cfg = Config::try_from(raw).expect("deploy/bridge.toml validates");
    adp_bridge::app::mission::check_config_plan(&cfg).expect("its plan fits its geofence");
    let plan = cfg.link_plan().expect("its link budget fits");
    assert_eq!(plan.rate_hz, 100.0, "921600 baud carries 100 Hz");
    std::fs::remove_dir_all(dir).ok();

    let unit = std::fs::read_to_string(repo("deploy/debian/adp-bridge.service")).unwrap();
    let line = |key: &str| -> Vec<String> {
        unit.lines()
            .filter_map(|l| l.strip_prefix(key).map(str::to_string))
            .collect()
    };
    assert_eq!(
        line("ExecStart="),
        vec!["/usr/bin/adp-bridge serve --log-format json"]
    );
    assert!(line("Environment=").contains(&"ADP_BRIDGE_CONFIG=/etc/adp-bridge/bridge.toml".into()));
    assert_eq!(line("StateDirectory="), vec!["adp-bridge"]);
    assert_eq!(line("RestartPreventExitStatus="), vec!["2"]);
    assert_eq!(adp_bridge::app::service::EXIT_BAD_CONFIG, 2);
}

/// A config `serve` cannot run on exits 2 (missing file, unknown key, a link too slow),
/// naming the problem.
#[test]
fn service_bad_config_exits_2() {
    let dir = crate::util::fake::temp_dir("service-bad");
    let bad_key = dir.join("bad.toml");
    std::fs::write(&bad_key, "[mission]\nstart = \"whenever\"\n").unwrap();
    let slow = dir.join("slow.toml");
    std::fs::write(&slow, "connect = \"serial:/dev/null:9600\"\n").unwrap();
    for (args, env, want) in [
        (
            vec!["serve"],
            Some(dir.join("missing.toml")),
            "missing.toml",
        ),
        (
            vec!["serve", "--config", bad_key.to_str().unwrap()],
            None,
            "whenever",
        ),
        (
            vec!["serve", "--config", slow.to_str().unwrap()],
            None,
            "link budget",
        ),
    ] {
        let mut cmd = std::process::Command::new(BIN);
        cmd.args(&args).env_remove("JOURNAL_STREAM");
        match &env {
            Some(p) => cmd.env("ADP_BRIDGE_CONFIG", p),
            None => cmd.env_remove("ADP_BRIDGE_CONFIG"),
        };
        let out = cmd.output().unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {err}");
        assert!(err.contains(want), "{args:?}: {err}");
    }
    std::fs::remove_dir_all(dir).ok();
}

/// Under systemd (`$JOURNAL_STREAM` naming stderr's device and inode) the log is JSON; the
/// variable inherited by a process whose stderr goes elsewhere does not count. SIGTERM while
/// idle (waiting for an autopilot that never comes) exits 0 at once.
#[test]
fn service_logs_json_to_the_journal_and_stops_on_sigterm() {
    use std::os::unix::fs::MetadataExt;
    let dir = crate::util::fake::temp_dir("service-journal");
    let port = std::net::UdpSocket::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let serve = |log: &std::path::Path, journal: &str| {
        let file = std::fs::OpenOptions::new().append(true).open(log).unwrap();
        std::process::Command::new(BIN)
            .args(["serve", "--connect", &format!("udpin:127.0.0.1:{port}")])
            .env("ADP_BRIDGE_CONFIG", repo("configs/bridge.toml"))
            .env("JOURNAL_STREAM", journal)
            .env("RUST_LOG", "info")
            .stderr(file)
            .spawn()
            .unwrap()
    };
    let waiting_line = |log: &std::path::Path| {
        let deadline = Instant::now() + Duration::from_secs(10);
        loop {
            let text = std::fs::read_to_string(log).unwrap();
            if let Some(l) = text
                .lines()
                .find(|l| l.contains("waiting for the autopilot"))
            {
                return l.to_string();
            }
            assert!(
                Instant::now() < deadline,
                "no 'waiting for the autopilot' line: {text}"
            );
            std::thread::sleep(Duration::from_millis(20));
        }
    };
    let stop = |mut child: std::process::Child| {
        let t0 = Instant::now();
        let kill = std::process::Command::new("kill")
            .args(["-TERM", &child.id().to_string()])
            .status()
            .unwrap();
        assert!(kill.success());
        loop {
            if let Some(s) = child.try_wait().unwrap() {
                return s;
            }
            if t0.elapsed() > Duration::from_secs(5) {
                child.kill().ok();
                panic!("serve did not stop within 5 s of SIGTERM");
            }
            std::thread::sleep(Duration::from_millis(20));
        }
    };

    // JOURNAL_STREAM inherited, stderr elsewhere: human lines.
    let human = dir.join("human.log");
    std::fs::File::create(&human).unwrap();
    let child = serve(&human, "8:12345");
    let line = waiting_line(&human);
    assert!(
        serde_json::from_str::<serde_json::Value>(&line).is_err(),
        "{line}"
    );
    assert_eq!(stop(child).code(), Some(0));

    // JOURNAL_STREAM naming stderr (the log file here): JSON.
    let json = dir.join("json.log");
    std::fs::File::create(&json).unwrap();
    let m = std::fs::metadata(&json).unwrap();
    let child = serve(&json, &format!("{}:{}", m.dev(), m.ino()));
    let line = waiting_line(&json);
    let v: serde_json::Value =
        serde_json::from_str(&line).unwrap_or_else(|e| panic!("{e}: {line}"));
    let msg = v["fields"]["message"].as_str().unwrap_or_default();
    assert!(
        msg.starts_with("waiting for the autopilot") && msg.contains("no timeout"),
        "{msg}"
    );
    assert_eq!(stop(child).code(), Some(0));
    let text = std::fs::read_to_string(&json).unwrap();
    assert!(
        text.lines()
            .all(|l| serde_json::from_str::<serde_json::Value>(l).is_ok()),
        "{text}"
    );
    assert!(text.contains("adp-bridge serve stopped"), "{text}");
    std::fs::remove_dir_all(dir).ok();
}
