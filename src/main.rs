//! The `adp-bridge` command line.

use clap::{Parser, Subcommand, ValueEnum};
use std::process::ExitCode;
use tracing_subscriber::EnvFilter;

#[derive(Parser)]
#[command(
    version,
    about = "ESO + critic-only ADP quadrotor control over MAVLink offboard"
)]
struct Cli {
    /// tracing output format (level via RUST_LOG, default `info`); default `json` when stderr
    /// is the journal (systemd's `$JOURNAL_STREAM` names it), else `human`.
    #[arg(long, value_enum, global = true)]
    log_format: Option<LogFormat>,
    #[command(subcommand)]
    command: Command,
}

#[derive(Clone, Copy, ValueEnum)]
enum LogFormat {
    Human,
    Json,
}

#[derive(Subcommand)]
enum Command {
    /// Reproduce the paper's Section IV (Table 2, value functions, Figures 3-12).
    #[cfg(feature = "reproduce")]
    Reproduce(adp_bridge::reproduce::ReproduceArgs),
    /// Fly a PX4 / ArduPilot vehicle in offboard with the composite controller.
    Fly(adp_bridge::app::cli::FlyArgs),
    /// Run as a service: wait for the autopilot (no timeout), idle, fly the mission on a
    /// trigger (SIGUSR1 or MAV_CMD_MISSION_START; `mission.start = "at_boot"`: once at start),
    /// idle again. Config: --config, else $ADP_BRIDGE_CONFIG, else /etc/adp-bridge/bridge.toml;
    /// exit 0 on SIGTERM, 2 on a bad config.
    Serve(adp_bridge::app::cli::ServeArgs),
    /// Fly the paper's trajectory on the bundled simulator (in-process, loopback UDP).
    #[cfg(feature = "demo")]
    Demo(adp_bridge::app::demo::DemoArgs),
    /// Plot a flight log (PNG figures).
    Report(adp_bridge::offline::report::ReportArgs),
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let filter = EnvFilter::try_from_default_env().unwrap_or_else(|_| EnvFilter::new("info"));
    // Colour only for a terminal (not in a log file or a pipe).
    let ansi = std::io::IsTerminal::is_terminal(&std::io::stderr());
    let fmt = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_ansi(ansi)
        .with_writer(std::io::stderr);
    let format = cli.log_format.unwrap_or(if stderr_is_journal() {
        LogFormat::Json
    } else {
        LogFormat::Human
    });
    match format {
        LogFormat::Human => fmt.init(),
        LogFormat::Json => fmt.json().init(),
    }
    let done = |r: anyhow::Result<()>| r.map(|()| ExitCode::SUCCESS);
    let result = match cli.command {
        #[cfg(feature = "reproduce")]
        Command::Reproduce(args) => done(adp_bridge::reproduce::run(&args)),
        // 0 completed, 1 failed, 3 handed over to the autopilot (`app::EXIT_HANDED_OVER`), 4
        // held by the stability guard (`app::EXIT_UNSTABLE`).
        Command::Fly(args) => adp_bridge::app::cli::fly(&args),
        Command::Serve(args) => done(adp_bridge::app::cli::serve(&args)),
        #[cfg(feature = "demo")]
        Command::Demo(args) => done(adp_bridge::app::demo::run(&args)),
        Command::Report(args) => done(adp_bridge::offline::report::run_cli(&args)),
    };
    match result {
        Ok(code) => code,
        Err(err) => {
            eprintln!("error: {err:#}");
            if err
                .downcast_ref::<adp_bridge::app::service::BadConfig>()
                .is_some()
            {
                return ExitCode::from(adp_bridge::app::service::EXIT_BAD_CONFIG);
            }
            // A failed flight's outcome may say more (the stability guard held it); never 0.
            let code = adp_bridge::app::FlightFailed::summary_of(&err)
                .map_or(1, |s| s.outcome.exit_code().max(1));
            ExitCode::from(code)
        }
    }
}

/// Whether stderr is the journal: systemd sets `$JOURNAL_STREAM` to `DEVICE:INODE` of the
/// stream it connects to the journal, and children inherit it even when their stderr is
/// redirected, so it counts only when it names our stderr (systemd.exec(5)).
fn stderr_is_journal() -> bool {
    #[cfg(unix)]
    {
        use std::os::fd::AsFd;
        use std::os::unix::fs::MetadataExt;
        let Some(v) = std::env::var_os("JOURNAL_STREAM") else {
            return false;
        };
        let Some((dev, ino)) = v.to_str().and_then(|s| s.split_once(':')) else {
            return false;
        };
        let (Ok(dev), Ok(ino)) = (dev.parse::<u64>(), ino.parse::<u64>()) else {
            return false;
        };
        let Ok(fd) = std::io::stderr().as_fd().try_clone_to_owned() else {
            return false;
        };
        std::fs::File::from(fd)
            .metadata()
            .is_ok_and(|m| m.dev() == dev && m.ino() == ino)
    }
    #[cfg(not(unix))]
    {
        false
    }
}
