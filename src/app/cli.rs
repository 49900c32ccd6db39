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
    /// scale itself; `serve`: `$ADP_BRIDGE_CONFIG`, else /etc/adp-bridge/bridge.toml).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// `paper`, `hover`, `circle`, `figure8` or a waypoint file (CSV `x,y,z[,t]` / TOML);
    /// default: the config's (`paper` without one).
    #[arg(long)]
    pub trajectory: Option<String>,
    /// Trajectory length (s).
    #[arg(long, allow_negative_numbers = true)]
    pub duration: Option<f64>,
    /// Start the IRL critic (`controller.critic.law = "irl"`) from this snapshot, written by
    /// `--critic-out` (`critic_in`); checked before anything is sent.
    #[arg(long, value_name = "FILE")]
    pub critic_in: Option<PathBuf>,
    /// At the end of the flight, write the IRL critic's snapshot here, atomically
    /// (`critic_out`).
    #[arg(long, value_name = "FILE")]
    pub critic_out: Option<PathBuf>,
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
        if let Some(p) = &self.critic_in {
            cfg.critic_in = Some(p.clone());
        }
        if let Some(p) = &self.critic_out {
            cfg.critic_out = Some(p.clone());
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

/// `adp-bridge serve`: `fly`'s flags; the config defaults to `$ADP_BRIDGE_CONFIG`, else
/// [`super::service::DEFAULT_CONFIG`].
#[derive(Args, Debug, Clone)]
pub struct ServeArgs {
    #[command(flatten)]
    pub fly: FlyArgs,
}

impl ServeArgs {
    /// The config file `serve` reads: `--config`, `$ADP_BRIDGE_CONFIG`, the default path.
    pub fn config_path(&self) -> PathBuf {
        self.fly.mission.config.clone().unwrap_or_else(|| {
            std::env::var_os(super::service::CONFIG_ENV)
                .filter(|v| !v.is_empty())
                .map_or_else(|| super::service::DEFAULT_CONFIG.into(), PathBuf::from)
        })
    }

    /// The checked config; any error is a [`super::service::BadConfig`] (exit 2).
    pub fn config(&self) -> Result<Config> {
        let mut fly = self.fly.clone();
        fly.mission.config = Some(self.config_path());
        fly.config()
            .map_err(|e| super::service::BadConfig(e).into())
    }
}

/// `adp-bridge serve` (see [`super::service`]): `Ok` after a stop (SIGTERM / Ctrl-C); a config
/// it cannot run on is a [`super::service::BadConfig`].
pub fn serve(args: &ServeArgs) -> Result<()> {
    let cfg = args.config()?;
    tracing::info!(
        config = %args.config_path().display(),
        start = ?cfg.mission.start,
        "adp-bridge serve"
    );
    runtime()?.block_on(async move {
        let stop = tokio_util::sync::CancellationToken::new();
        let signals = usr1_signals()?;
        let on_stop = stop.clone();
        tokio::spawn(async move {
            shutdown_signal().await;
            tracing::info!("stop requested");
            on_stop.cancel();
        });
        let service = super::service::Service::new(cfg, signals, stop)?;
        let report = service.run().await?;
        tracing::info!(
            missions = report.missions.len(),
            refused = report.refused,
            "adp-bridge serve stopped"
        );
        Ok(())
    })
}

/// SIGUSR1, one `()` each (installed before the service idles: SIGUSR1's default action
/// would end the process).
fn usr1_signals() -> Result<tokio::sync::mpsc::Receiver<()>> {
    let (tx, rx) = tokio::sync::mpsc::channel(4);
    #[cfg(unix)]
    {
        use tokio::signal::unix::{SignalKind, signal};
        let mut usr1 = signal(SignalKind::user_defined1())
            .map_err(|e| anyhow::anyhow!("installing the SIGUSR1 handler: {e}"))?;
        tokio::spawn(async move {
            while usr1.recv().await.is_some() {
                tracing::info!("SIGUSR1 received");
                let _ = tx.try_send(());
            }
        });
    }
    #[cfg(not(unix))]
    drop(tx);
    Ok(rx)
}
