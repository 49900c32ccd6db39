//! The `adp-sim` binary as a newcomer meets it: readable errors that name the option, file or
//! address; negative numbers reach our own validation; log directories are created; no ANSI
//! colour on a redirected stderr; an airborne start is armed and holding, and says so. Free
//! loopback ports; every process started is stopped.

use std::net::UdpSocket;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

const SIM: &str = env!("CARGO_BIN_EXE_adp-sim");

fn free_port() -> u16 {
    UdpSocket::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

fn run(args: &[&str]) -> Output {
    Command::new(SIM)
        .args(args)
        .stdin(Stdio::null())
        .output()
        .expect("adp-sim runs")
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

fn temp_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("adp-sim-cli-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

/// A running sim on free ports, stopped (SIGTERM) on drop.
struct Running(Option<Child>);

impl Running {
    fn start(extra: &[&str]) -> Self {
        let (bind, peer) = (free_port(), free_port());
        let mut args = vec![
            "--bind".to_string(),
            format!("127.0.0.1:{bind}"),
            "--peer".to_string(),
            format!("127.0.0.1:{peer}"),
        ];
        args.extend(extra.iter().map(|s| s.to_string()));
        let child = Command::new(SIM)
            .args(&args)
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .expect("adp-sim starts");
        Running(Some(child))
    }

    /// Stops it with SIGTERM and returns its output.
    fn stop(mut self) -> Output {
        let child = self.0.take().expect("running");
        let _ = Command::new("kill")
            .args(["-TERM", &child.id().to_string()])
            .status();
        child.wait_with_output().expect("adp-sim exits")
    }
}

impl Drop for Running {
    fn drop(&mut self) {
        if let Some(mut c) = self.0.take() {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

fn wait_for_rows(path: &Path, rows: usize, timeout: Duration) -> Vec<Vec<String>> {
    let deadline = Instant::now() + timeout;
    loop {
        if let Ok(text) = std::fs::read_to_string(path) {
            let lines: Vec<Vec<String>> = text
                .lines()
                .map(|l| l.split(',').map(String::from).collect())
                .collect();
            if lines.len() > rows {
                return lines;
            }
        }
        assert!(
            Instant::now() < deadline,
            "{} rows in {}",
            rows,
            path.display()
        );
        std::thread::sleep(Duration::from_millis(50));
    }
}

#[test]
fn negative_numbers_get_our_error_not_clap_s() {
    for (args, want) in [
        (&["--speed", "-2"][..], "--speed must be > 0, got -2"),
        (&["--speed", "0"][..], "--speed must be > 0, got 0"),
        (
            &["--attitude", "perfect"][..],
            "--attitude unknown attitude model \"perfect\"",
        ),
        (
            &["--initial", "1,2"][..],
            "--initial needs x,y,z, got \"1,2\"",
        ),
    ] {
        let o = run(args);
        let e = stderr(&o);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {e}");
        assert!(e.contains(want), "{args:?}: {e}");
        assert!(!e.contains("unexpected argument"), "{args:?}: {e}");
    }
}

#[test]
fn errors_name_the_file_and_the_address() {
    let o = run(&["--config", "/nonexistent/sim.toml"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(
        stderr(&o).contains("/nonexistent/sim.toml"),
        "{}",
        stderr(&o)
    );
    // A busy port: the address is in the message, with a hint.
    let taken = UdpSocket::bind("127.0.0.1:0").unwrap();
    let addr = taken.local_addr().unwrap().to_string();
    let o = run(&["--bind", &addr, "--peer", "127.0.0.1:9"]);
    let e = stderr(&o);
    assert!(!o.status.success());
    assert!(e.contains(&format!("cannot bind UDP {addr}")), "{e}");
    assert!(e.contains("--bind"), "{e}");
    // A log path that can't be a file (a directory): named too, before anything runs.
    let dir = temp_dir("logdir");
    std::fs::create_dir_all(&dir).unwrap();
    let o = run(&["--bind", "127.0.0.1:0", "--log", dir.to_str().unwrap()]);
    assert!(!o.status.success());
    assert!(stderr(&o).contains(dir.to_str().unwrap()), "{}", stderr(&o));
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn log_directories_are_created_and_stderr_has_no_colour_when_redirected() {
    let dir = temp_dir("log");
    let log = dir.join("nested/deeper/truth.csv");
    let sim = Running::start(&["--log", log.to_str().unwrap(), "--speed", "4"]);
    let rows = wait_for_rows(&log, 5, Duration::from_secs(20));
    assert_eq!(rows[0][0], "time_boot_ms");
    let o = sim.stop();
    assert!(o.status.success(), "{}", stderr(&o));
    let e = stderr(&o);
    assert!(e.contains("adp-sim running"), "{e}");
    assert!(
        !e.contains('\u{1b}'),
        "ANSI escape in redirected stderr: {e:?}"
    );
    // The default vehicle is the realistic one, and the log line says which.
    assert!(
        e.contains("attitude=\"px4\"") || e.contains("attitude=px4"),
        "{e}"
    );
    assert!(e.contains("gusts:1,0.5,0.5"), "{e}");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn an_airborne_start_is_armed_and_holding_and_says_so() {
    let dir = temp_dir("airborne");
    let log = dir.join("truth.csv");
    let sim = Running::start(&[
        "--initial",
        "-5,3,2",
        "--log",
        log.to_str().unwrap(),
        "--speed",
        "4",
    ]);
    // 3 sim seconds at 50 rows/s; then read the whole, completed log.
    wait_for_rows(&log, 150, Duration::from_secs(20));
    let o = sim.stop();
    let rows = wait_for_rows(&log, 150, Duration::from_secs(1));
    let e = stderr(&o);
    assert!(
        e.contains("starting airborne at z = 2 m: armed and holding"),
        "{e}"
    );
    let last = rows.last().unwrap();
    let col = |name: &str| rows[0].iter().position(|c| c == name).unwrap();
    let z: f64 = last[col("z")].parse().unwrap();
    assert!(
        (z - 2.0).abs() < 0.3,
        "holding at 2 m, not dropped: z = {z}"
    );
    assert_eq!(last[col("armed")], "1");
    assert_eq!(last[col("mode")], "POSCTL");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn ideal_is_the_papers_setting() {
    let dir = temp_dir("ideal");
    let log = dir.join("truth.csv");
    let sim = Running::start(&["--ideal", "--log", log.to_str().unwrap()]);
    wait_for_rows(&log, 2, Duration::from_secs(20));
    let e = stderr(&sim.stop());
    assert!(
        e.contains("attitude=\"ideal\"") || e.contains("attitude=ideal"),
        "{e}"
    );
    assert!(e.contains("disturbance=table1"), "{e}");
    std::fs::remove_dir_all(&dir).unwrap();
}
