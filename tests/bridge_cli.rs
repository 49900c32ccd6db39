//! The `adp-bridge` binary: SIGINT mid-flight (demo on the bundled sim), bad input exits.

mod bridge_common;

use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

const BIN: &str = env!("CARGO_BIN_EXE_adp-bridge");

#[test]
fn sigint_mid_flight_lands_completes_the_log_and_exits_zero() {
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
    let d = adp_bridge::flightlog::read(&log).expect("complete, parseable log");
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
