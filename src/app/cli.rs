//! Command-line front ends of `fly` and `demo` (parsed by `main`).

use std::path::PathBuf;

use anyhow::Result;
use clap::Args;

use super::EndAction;
use crate::link::Profile;

use super::runtime::{runtime, shutdown_signal};
use super::summary::Summary;
use super::{Config, RawConfig};

/// The config file and mission flags `fly` and `demo` share.
#[derive(Args, Debug, Clone)]
pub struct MissionArgs {
    /// Config file (TOML); default: built-in defaults (`demo` sets the connection and time
    /// scale itself).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// `paper`, `hover`, `circle`, `figure8` or a waypoint file (CSV `x,y,z[,t]` / TOML);
    /// default: the config's (`paper` without one).
    #[arg(long)]
    pub trajectory: Option<String>,
    /// Trajectory length (s).
    #[arg(long, allow_negative_numbers = true)]
    pub duration: Option<f64>,
}

impl MissionArgs {
    /// The config file (or the defaults) with these flags; not yet checked.
    pub fn raw_config(&self) -> Result<RawConfig> {
        let mut cfg = match &self.config {
            Some(p) => RawConfig::load(p)?,
            None => RawConfig::default(),
        };
        if let Some(t) = &self.trajectory {
            cfg.mission.trajectory = t.clone();
        }
        if let Some(d) = self.duration {
            cfg.mission.duration_s = Some(d);
        }
        Ok(cfg)
    }
}

/// `adp-bridge fly`. Numbers may be negative on the command line (`--duration -5`), so that
/// the validation names the key and the rule instead of clap calling them unknown flags.
#[derive(Args, Debug, Clone)]
pub struct FlyArgs {
    /// MAVLink address: rust-mavlink (`udpin:0.0.0.0:14540`, `udpout:`, `tcpin:`, `tcpout:`,
    /// `serial:/dev/ttyUSB0:57600`) or MAVSDK style (`udp://:14540`, `udpin://`, `tcp://`).
    #[arg(long)]
    pub connect: Option<String>,
    #[command(flatten)]
    pub mission: MissionArgs,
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
    /// ArduPilot: set GUID_OPTIONS bit 3 (thrust as thrust) if it is missing, checking the
    /// echo (`ardupilot.set_guid_options`).
    #[arg(long)]
    pub set_guid_options: bool,
    /// TCP/serial: reopen a dead link with backoff instead of ending the run (`link.reconnect`).
    #[arg(long)]
    pub reconnect: bool,
}

impl FlyArgs {
    /// Config file, then flags, then the validation: the config's own, then its plan against
    /// the geofence.
    pub fn config(&self) -> Result<Config> {
        let cfg = Config::try_from(self.raw_config()?)?;
        super::mission::check_config_plan(&cfg)?;
        Ok(cfg)
    }

    /// Config file, then flags; not yet checked.
    pub fn raw_config(&self) -> Result<RawConfig> {
        let mut cfg = self.mission.raw_config()?;
        if let Some(c) = &self.connect {
            cfg.connect = c.clone();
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
        if self.set_guid_options {
            cfg.ardupilot.set_guid_options = true;
        }
        if self.reconnect {
            cfg.link.reconnect = true;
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

/// `adp-bridge fly`.
/// `Ok` carries the exit status of a flight the bridge did not fail ([`super::Outcome::exit_code`]:
/// 0, or 3 when it was handed over to the autopilot); a failed flight is `Err`, its exit status
/// 1, or 4 when the stability guard held the vehicle (`main`).
pub fn fly(args: &FlyArgs) -> Result<std::process::ExitCode> {
    let cfg = args.config()?;
    let r: Result<Summary> = runtime()?.block_on(super::run(cfg, shutdown_signal()));
    match r {
        Ok(summary) => {
            summary.print();
            Ok(std::process::ExitCode::from(summary.outcome.exit_code()))
        }
        Err(e) => {
            // A failed flight still has its summary; the error is printed once, by `main`.
            if let Some(s) = super::FlightFailed::summary_of(&e) {
                s.print();
            }
            Err(e)
        }
    }
}
