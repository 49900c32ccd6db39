//! Command-line front ends of `fly` and `demo` (parsed by `main`).

use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::Args;

use super::EndAction;
use crate::link::Profile;

use super::{Config, RawConfig, Summary};

/// `adp-bridge fly`. Numbers may be negative on the command line (`--duration -5`), so that
/// the validation names the key and the rule instead of clap calling them unknown flags.
#[derive(Args, Debug, Clone)]
pub struct FlyArgs {
    /// MAVLink address: rust-mavlink (`udpin:0.0.0.0:14540`, `udpout:`, `tcpin:`, `tcpout:`,
    /// `serial:/dev/ttyUSB0:57600`) or MAVSDK style (`udp://:14540`, `udpin://`, `tcp://`).
    #[arg(long)]
    pub connect: Option<String>,
    /// Config file (TOML); default: built-in defaults.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// `paper`, `hover`, `circle`, `figure8` or a waypoint file (CSV `x,y,z[,t]` / TOML).
    #[arg(long)]
    pub trajectory: Option<String>,
    /// Trajectory length (s).
    #[arg(long, allow_negative_numbers = true)]
    pub duration: Option<f64>,
    /// Flight log CSV.
    #[arg(long)]
    pub log: Option<PathBuf>,
    /// Autopilot (default px4).
    #[arg(long, value_enum)]
    pub profile: Option<Profile>,
    /// Vehicle clock ÷ wall clock (a sim's `--speed`); scales every timeout.
    #[arg(long, allow_negative_numbers = true)]
    pub time_scale: Option<f64>,
    /// At the end of the mission.
    #[arg(long, value_enum)]
    pub end: Option<EndAction>,
    /// MAVLink 2 signing key file (64 hex characters); default `$ADP_MAVLINK_SIGNING_KEY`.
    #[arg(long)]
    pub signing_key_file: Option<PathBuf>,
    /// Drop unsigned input (needs a key).
    #[arg(long)]
    pub require_signing: bool,
    /// Take over an already armed vehicle (`mission.takeover_armed`) instead of refusing it.
    #[arg(long)]
    pub takeover: bool,
}

impl FlyArgs {
    /// Config file, then flags, then the one validation step.
    pub fn config(&self) -> Result<Config> {
        Config::try_from(self.raw_config()?)
    }

    /// Config file, then flags; not yet checked.
    pub fn raw_config(&self) -> Result<RawConfig> {
        let mut cfg = match &self.config {
            Some(p) => RawConfig::load(p)?,
            None => RawConfig::default(),
        };
        if let Some(c) = &self.connect {
            cfg.connect = c.clone();
        }
        if let Some(t) = &self.trajectory {
            cfg.mission.trajectory = t.clone();
        }
        if let Some(d) = self.duration {
            cfg.mission.duration_s = Some(d);
        }
        if let Some(l) = &self.log {
            cfg.log = Some(l.clone());
        }
        if let Some(p) = self.profile {
            cfg.profile = p;
        }
        if let Some(s) = self.time_scale {
            cfg.time_scale = s;
        }
        if let Some(e) = self.end {
            cfg.mission.end = e;
        }
        if self.takeover {
            cfg.mission.takeover_armed = true;
        }
        if let Some(k) = &self.signing_key_file {
            cfg.link.signing_key_file = Some(k.clone());
        }
        if self.require_signing {
            cfg.link.require_signing = true;
        }
        Ok(cfg)
    }
}

/// Ctrl-C or SIGTERM.
pub async fn shutdown_signal() {
    #[cfg(unix)]
    {
        use tokio::signal::unix::{SignalKind, signal};
        match signal(SignalKind::terminate()) {
            Ok(mut term) => {
                tokio::select! {
                    _ = tokio::signal::ctrl_c() => {}
                    _ = term.recv() => {}
                }
            }
            Err(_) => {
                tokio::signal::ctrl_c().await.ok();
            }
        }
    }
    #[cfg(not(unix))]
    {
        tokio::signal::ctrl_c().await.ok();
    }
}

/// The daemon's runtime: by default a 2-worker multi-thread runtime; `ADP_BRIDGE_RUNTIME=current`
/// for a current-thread one. The latency bench measures both: on this 2-core machine the
/// current-thread runtime misses a few 1 kHz cycles in 30 s (the receive task and the control
/// loop share the one thread, so a brief hold-up of either delays both), the multi-thread one
/// none.
pub fn runtime() -> Result<tokio::runtime::Runtime> {
    let current = std::env::var("ADP_BRIDGE_RUNTIME").is_ok_and(|v| v == "current");
    let mut b = if current {
        tokio::runtime::Builder::new_current_thread()
    } else {
        let mut b = tokio::runtime::Builder::new_multi_thread();
        b.worker_threads(2);
        b
    };
    b.enable_all().build().context("starting the tokio runtime")
}

/// `adp-bridge fly`.
pub fn fly(args: &FlyArgs) -> Result<()> {
    let cfg = args.config()?;
    let summary: Summary = runtime()?.block_on(super::run(cfg, shutdown_signal()))?;
    super::demo::print_summary(&summary, None);
    Ok(())
}
