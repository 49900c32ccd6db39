//! The `adp-bridge` binary: SIGINT mid-flight (demo on the bundled sim), bad input exits.

use crate::util::fake as bridge_common;

use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

const BIN: &str = env!("CARGO_BIN_EXE_adp-bridge");

#[test]
fn sigint_mid_flight_lands_completes_the_log_and_exits_zero() {
    let _slot = crate::util::rig::flight_slot_blocking(); // a wall-clock flight
    let dir = bridge_common::temp_dir("cli-sigint");
    let mut child = Command::new(BIN)
        .args(["demo", "--speed", "5", "--no-plots", "--out"])
        .arg(&dir)
        .env("RUST_LOG", "info")
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn adp-bridge demo");
    // Wait until the flight log has rows past the climb start, then Ctrl-C.
    let log = dir.join("flight.csv");
    let deadline = Instant::now() + Duration::from_secs(30);
    loop {
        assert!(Instant::now() < deadline, "no flight-log rows within 30 s");
        let rows = std::fs::read_to_string(&log)
            .map(|s| s.lines().count())
            .unwrap_or(0);
        if rows > 300 {
            break;
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    let ok = Command::new("kill")
        .args(["-INT", &child.id().to_string()])
        .status()
        .expect("kill -INT");
    assert!(ok.success());
    let deadline = Instant::now() + Duration::from_secs(30);
    let status = loop {
        if let Some(s) = child.try_wait().unwrap() {
            break s;
        }
        if Instant::now() > deadline {
            child.kill().ok();
            panic!("adp-bridge did not exit within 30 s of SIGINT");
        }
        std::thread::sleep(Duration::from_millis(20));
    };
    let out = child.wait_with_output().unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(status.success(), "exit {status:?}\n{stdout}\n{stderr}");
    assert!(
        stdout.contains("Interrupted(Land)"),
        "stdout {} bytes: {stdout}\nstderr: {stderr}",
        stdout.len()
    );
    assert!(
        stderr.contains("shutdown: Land confirmed"),
        "stderr {} bytes",
        stderr.len()
    );
    let d = adp_bridge::offline::flightlog::read(&log).expect("complete, parseable log");
    let rows_line = stdout
        .lines()
        .find(|l| l.contains("flight-log rows"))
        .unwrap();
    let n: usize = rows_line.rsplit(' ').next().unwrap().parse().unwrap();
    assert_eq!(d.len(), n, "every row written");
    std::fs::remove_dir_all(dir).ok();
}

#[test]
fn bad_address_exits_nonzero_with_a_clear_message() {
    let out = Command::new(BIN)
        .args(["fly", "--connect", "udp:14540"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("bad connection address"), "{err}");
}

#[test]
fn report_on_a_missing_log_fails() {
    let out = Command::new(BIN)
        .args(["report", "/nonexistent/flight.csv", "--out", "/tmp/x"])
        .output()
        .unwrap();
    assert!(!out.status.success());
}

/// `adp-bridge fly ARGS --connect udpin:127.0.0.1:PORT` against the scripted fake vehicle, which
/// is already sending heartbeats to PORT when the bridge starts. `until_sent`: stop the bridge
/// with SIGINT once the vehicle has received a COMMAND_LONG (else wait for it to exit).
/// Returns (the exit status, stderr, what the vehicle received, stdout).
fn fly_bin_against_fake(
    args: &[&str],
    until_sent: bool,
) -> (
    std::process::ExitStatus,
    String,
    bridge_common::FakeLog,
    String,
) {
    fly_bin_against_fake_with(args, until_sent, bridge_common::FakeOpts::default())
}

/// [`fly_bin_against_fake`] with the fake vehicle's faults `opts`.
fn fly_bin_against_fake_with(
    args: &[&str],
    until_sent: bool,
    opts: bridge_common::FakeOpts,
) -> (
    std::process::ExitStatus,
    String,
    bridge_common::FakeLog,
    String,
) {
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(1)
        .enable_all()
        .build()
        .unwrap();
    let (sock, port) = bridge_common::bridge_socket();
    drop(sock); // the bridge binds it itself
    let fake = rt.block_on(bridge_common::Fake::start(port, opts));
    let log = fake.log.clone();
    // Heard before the bridge starts: a bridge that sent anything would be seen.
    std::thread::sleep(Duration::from_millis(300));
    let mut child = Command::new(BIN)
        .args(["fly", "--time-scale", "5", "--connect"])
        .arg(format!("udpin:127.0.0.1:{port}"))
        .args(args)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn adp-bridge fly");
    let deadline = Instant::now() + Duration::from_secs(20);
    let status = loop {
        if let Some(s) = child.try_wait().unwrap() {
            break s;
        }
        if until_sent && !log.lock().unwrap().commands.is_empty() {
            Command::new("kill")
                .args(["-INT", &child.id().to_string()])
                .status()
                .unwrap();
        }
        if Instant::now() > deadline {
            child.kill().ok();
            panic!("adp-bridge fly {args:?} did not exit within 20 s");
        }
        std::thread::sleep(Duration::from_millis(20));
    };
    // Anything still in flight arrives.
    std::thread::sleep(Duration::from_millis(300));
    let flog = rt.block_on(fake.stop());
    let out = child.wait_with_output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
    let stdout = String::from_utf8_lossy(&out.stdout).into_owned();
    (status, stderr, flog, stdout)
}

#[test]
fn input_errors_exit_before_anything_reaches_the_vehicle() {
    let dir = bridge_common::temp_dir("cli-validate");
    let one_row = dir.join("one.csv");
    std::fs::write(&one_row, "0,0,5\n").unwrap();
    let malformed = dir.join("bad.csv");
    std::fs::write(&malformed, "x,y,z\n0,0,5\n1,oops,5\n").unwrap();
    let not_a_dir = dir.join("file");
    std::fs::write(&not_a_dir, "").unwrap();
    let unwritable = not_a_dir.join("flight.csv");
    let cases: Vec<(Vec<String>, Vec<&str>)> = vec![
        (
            vec!["--trajectory".into(), "spiral".into()],
            vec!["`spiral`", "paper, hover, circle, figure8"],
        ),
        (
            vec!["--trajectory".into(), one_row.display().to_string()],
            vec!["at least 2 waypoints"],
        ),
        (
            vec!["--trajectory".into(), malformed.display().to_string()],
            vec!["line 3", "not numbers"],
        ),
        (
            vec!["--log".into(), unwritable.display().to_string()],
            vec!["log", "flight.csv"],
        ),
    ];
    for (args, needles) in &cases {
        let args: Vec<&str> = args.iter().map(String::as_str).collect();
        let (status, stderr, log, _) = fly_bin_against_fake(&args, false);
        assert_eq!(status.code(), Some(1), "{args:?} must fail\n{stderr}");
        for n in needles {
            assert!(
                stderr.contains(n),
                "{args:?}: stderr lacks {n:?}:\n{stderr}"
            );
        }
        assert_eq!(
            (log.commands.len(), log.setpoints.len()),
            (0, 0),
            "{args:?}: the vehicle received COMMAND_LONGs / SET_ATTITUDE_TARGETs\n{stderr}"
        );
        let printed = stderr
            .lines()
            .filter(|l| l.starts_with("error:") || l.contains(" ERROR "))
            .count();
        assert_eq!(printed, 1, "{args:?}: the error is printed once:\n{stderr}");
    }
    // The same harness sees what a valid bridge sends (so the zeros above can fail).
    let (_, stderr, log, stdout) = fly_bin_against_fake(&["--trajectory", "hover"], true);
    assert!(
        !log.commands.is_empty(),
        "a valid bridge sends commands:\n{stderr}"
    );
    // Issue 13: it says what it waits for; no colour codes into a pipe; a summary of a flight
    // that never tracked has no NaN in it.
    assert!(
        stderr.contains("waiting for a heartbeat on udpin:127.0.0.1:"),
        "{stderr}"
    );
    assert!(
        !stderr.contains('\x1b'),
        "ANSI escapes in a pipe:\n{stderr}"
    );
    assert!(stdout.contains("no tracking step flown"), "{stdout}");
    assert!(!stdout.contains("NaN"), "{stdout}");
    std::fs::remove_dir_all(dir).ok();
}

/// Issue 19, item 3: `--critic-in` is read and checked with the config, `--critic-out` checked,
/// before anything is sent: each refusal names the file and the reason, exit 1, nothing sent.
#[test]
fn critic_io_refusals_exit_before_anything_reaches_the_vehicle() {
    use adp_bridge::app::critic_file;
    use adp_bridge::control::{ControllerConfig, IrlCritic};
    let dir = bridge_common::temp_dir("cli-critic");
    let irl_toml = dir.join("irl.toml");
    std::fs::write(
        &irl_toml,
        "[controller.critic]\nlaw = \"irl\"\nbasis = \"quadratic_per_axis\"\n",
    )
    .unwrap();
    let raw = adp_bridge::app::RawConfig::load(&irl_toml).unwrap();
    let c: &ControllerConfig = &raw.controller;
    let mut snap = IrlCritic::new(&c.critic.irl, &c.critic.q, &c.critic.r)
        .unwrap()
        .snapshot();
    snap.p = [[1.2, 0.23, 0.23], [1.2, 0.23, 0.23], [1.0, 0.2, 0.25]];
    snap.converged = [true; 3];
    let good = dir.join("good.json");
    critic_file::write_atomic(&good, &snap).unwrap();
    let other_cost = dir.join("q10.json");
    let mut s = snap.clone();
    s.q = [10.0; 6];
    critic_file::write_atomic(&other_cost, &s).unwrap();
    let bad_json = dir.join("bad.json");
    std::fs::write(&bad_json, "{\"format\": \"adp-bridge-irl/1\", \"q\": [1, 1").unwrap();
    let missing = dir.join("missing.json");
    let s = |p: &std::path::Path| p.display().to_string();
    let irl = ["--config".to_string(), s(&irl_toml)];
    let with = |extra: &[String]| irl.iter().chain(extra).cloned().collect::<Vec<String>>();
    let cases: Vec<(Vec<String>, Vec<String>)> = vec![
        (
            with(&["--critic-in".into(), s(&missing)]),
            vec![
                "config `critic_in`".into(),
                s(&missing),
                "No such file".into(),
            ],
        ),
        (
            with(&["--critic-in".into(), s(&bad_json)]),
            vec![
                s(&bad_json),
                "not a critic snapshot".into(),
                "line 1".into(),
            ],
        ),
        (
            with(&["--critic-in".into(), s(&other_cost)]),
            vec![
                s(&other_cost),
                "learnt for another cost (Q = diag(10, 10, 10, 10, 10, 10)".into(),
                "controller.critic has Q = diag(1, 1, 1, 1, 1, 1)".into(),
            ],
        ),
        // The default controller: the paper's critic, not IRL.
        (
            vec!["--critic-in".into(), s(&good)],
            vec![
                "config `critic_in`".into(),
                s(&good),
                "law = \"irl\"".into(),
            ],
        ),
        (
            vec!["--critic-out".into(), s(&dir.join("out.json"))],
            vec!["config `critic_out`".into(), "law = \"irl\"".into()],
        ),
        (
            with(&["--critic-out".into(), s(&dir)]),
            vec!["config `critic_out`".into(), "not a regular file".into()],
        ),
    ];
    for (args, needles) in &cases {
        let args: Vec<&str> = args.iter().map(String::as_str).collect();
        let (status, stderr, log, _) = fly_bin_against_fake(&args, false);
        assert_eq!(status.code(), Some(1), "{args:?} must fail\n{stderr}");
        for n in needles {
            assert!(
                stderr.contains(n.as_str()),
                "{args:?}: stderr lacks {n:?}:\n{stderr}"
            );
        }
        assert_eq!(
            (log.commands.len(), log.setpoints.len()),
            (0, 0),
            "{args:?}: the vehicle received COMMAND_LONGs / SET_ATTITUDE_TARGETs\n{stderr}"
        );
        let printed = stderr
            .lines()
            .filter(|l| l.starts_with("error:") || l.contains(" ERROR "))
            .count();
        assert_eq!(printed, 1, "{args:?}: the error is printed once:\n{stderr}");
    }
    assert!(
        !dir.join("out.json").exists(),
        "a refused --critic-out creates nothing"
    );
    // The same harness with a good snapshot: it loads and the bridge talks to the vehicle.
    let args = with(&[
        "--critic-in".into(),
        s(&good),
        "--trajectory".into(),
        "hover".into(),
    ]);
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    let (_, stderr, log, _) = fly_bin_against_fake(&args, true);
    assert!(
        !log.commands.is_empty(),
        "a valid snapshot flies:\n{stderr}"
    );
    std::fs::remove_dir_all(dir).ok();
}

#[test]
fn a_failed_flight_prints_its_summary_and_its_error_once() {
    // The vehicle's position turns NaN 1.5 s after arming: the flight fails (exit 1), the
    // summary is printed (stdout), the error once (stderr).
    let _slot = crate::util::rig::flight_slot_blocking(); // a wall-clock flight
    let opts = bridge_common::FakeOpts {
        nan_after: Some(1.5),
        ..Default::default()
    };
    let (status, stderr, log, stdout) =
        fly_bin_against_fake_with(&["--trajectory", "hover"], false, opts);
    assert_eq!(status.code(), Some(1), "must fail\n{stderr}");
    assert!(log.armed_at.is_some(), "it flew\n{stderr}");
    assert!(
        stdout.contains("== adp-bridge flight summary =="),
        "{stdout}"
    );
    assert!(stdout.contains("outcome: Failed"), "{stdout}");
    let errors: Vec<&str> = stderr
        .lines()
        .filter(|l| l.starts_with("error:") || l.contains(" ERROR "))
        .collect();
    assert_eq!(errors.len(), 1, "the error is printed once:\n{stderr}");
    assert!(errors[0].contains("non-finite"), "{stderr}");
    assert_eq!(
        stderr.matches("non-finite").count(),
        1,
        "the cause is printed once:\n{stderr}"
    );
}

/// Issue 18.4: a hand-over to the autopilot (here a failsafe that says why, then the vehicle
/// lands and disarms) is not a failure: exit 3, no error, the mode and reason named, the
/// summary's last state the real one.
#[test]
fn a_hand_over_exits_3_naming_the_mode_and_the_reason() {
    let _slot = crate::util::rig::flight_slot_blocking(); // a wall-clock flight
    let opts = bridge_common::FakeOpts {
        pilot_takeover_after: Some(1.5),
        takeover_text: Some("Failsafe activated: Battery low"),
        pilot_disarms_after: Some(4.0),
        ..Default::default()
    };
    let (status, stderr, log, stdout) =
        fly_bin_against_fake_with(&["--trajectory", "hover"], false, opts);
    assert_eq!(status.code(), Some(3), "handed over\n{stderr}\n{stdout}");
    assert!(log.armed_at.is_some(), "it flew\n{stderr}");
    assert!(
        stdout.contains(
            "outcome: HandedOver (to the autopilot, exit 3): the vehicle left OFFBOARD for POSCTL"
        ),
        "{stdout}"
    );
    assert!(
        stdout.contains("the autopilot said \"Failsafe activated: Battery low\""),
        "{stdout}"
    );
    assert!(stdout.contains("at the end: armed false"), "{stdout}");
    assert!(!stderr.contains("error:"), "{stderr}");
    assert!(stderr.contains("handed over to the autopilot"), "{stderr}");
}

#[test]
fn negative_numbers_reach_the_validator() {
    // clap used to call `-5` an unexpected argument; now the rule that rejects it is named.
    for (args, want) in [
        (&["fly", "--duration", "-5"][..], "mission.duration_s"),
        (&["fly", "--time-scale", "-2"][..], "time_scale"),
        (&["demo", "--speed", "-2", "--no-plots"][..], "speed"),
        (
            &["reproduce", "--horizon", "-5", "--no-figures"][..],
            "--horizon",
        ),
    ] {
        let out = Command::new(BIN).args(args).output().unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{args:?}");
        assert!(!err.contains("unexpected argument"), "{args:?}: {err}");
        assert!(err.contains(want), "{args:?}: {err}");
    }
}

#[test]
fn reproduce_checks_its_outputs_and_horizon_before_running() {
    let run = |args: &[&str]| {
        let out = Command::new(BIN)
            .arg("reproduce")
            .args(args)
            .output()
            .unwrap();
        let text = |b: &[u8]| String::from_utf8_lossy(b).into_owned();
        (out.status.success(), text(&out.stdout), text(&out.stderr))
    };
    // --json into a directory that does not exist: refused, and nothing created at /.
    let (ok, stdout, stderr) = run(&["--no-figures", "--json", "/nonexistent-adp-bridge/d/x.json"]);
    assert!(!ok && stderr.contains("no directory"), "{stderr}");
    assert!(!std::path::Path::new("/nonexistent-adp-bridge").exists());
    assert!(!stdout.contains("simulated"), "ran anyway:\n{stdout}");
    // --out where nothing can be written: fails before the runs.
    let (ok, stdout, stderr) = run(&["--out", "/proc/adp-bridge-nope"]);
    assert!(!ok && stderr.contains("--out"), "{stderr}");
    assert!(!stdout.contains("simulated"), "ran anyway:\n{stdout}");
    // A horizon that would take hours and gigabytes: bounded.
    let (ok, _, stderr) = run(&["--no-figures", "--horizon", "1e9"]);
    assert!(!ok && stderr.contains("--horizon"), "{stderr}");
}

#[test]
fn report_on_a_file_that_is_not_a_flight_log_says_so() {
    let dir = bridge_common::temp_dir("report-not-csv");
    for (name, bytes) in [
        ("binary.csv", &b"\x7fELF\x02\x01\x01\x00\xff\xfe"[..]),
        ("other.csv", &b"a,b\n1,2\n"[..]),
        ("empty.csv", &b""[..]),
    ] {
        let p = dir.join(name);
        std::fs::write(&p, bytes).unwrap();
        let out = Command::new(BIN)
            .arg("report")
            .arg(&p)
            .arg("--out")
            .arg(dir.join("png"))
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{name}");
        assert!(
            err.contains("is not an adp-bridge flight log"),
            "{name}: {err}"
        );
    }
    std::fs::remove_dir_all(dir).ok();
}
