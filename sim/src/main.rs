//! `adp-sim`: a MAVLink quadrotor that behaves like PX4 SITL (see the crate docs).

use adp_sim::SimError;
use adp_sim::config::{FileConfig, InitialMode};
use adp_sim::disturbance::Disturbance;
use adp_sim::quadrotor::AttitudeModelKind;
use adp_sim::server::{self, ServerConfig, SigningSetup};
use adp_sim::signing;
use clap::Parser;
use std::net::SocketAddr;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

#[derive(Parser, Debug)]
#[command(
    name = "adp-sim",
    version,
    about = "A MAVLink quadrotor that behaves like PX4 SITL"
)]
struct Args {
    /// TOML config (see configs/sim.toml); command-line options override it.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Local UDP address to bind [default: 127.0.0.1:14580].
    #[arg(long)]
    bind: Option<SocketAddr>,
    /// Where telemetry is sent from the start [default: 127.0.0.1:14540].
    #[arg(long)]
    peer: Option<SocketAddr>,
    /// Sim clock speed relative to the wall clock [default: 1].
    #[arg(long)]
    speed: Option<f64>,
    /// Attitude model: ideal, first-order or rigid-body [default: ideal].
    #[arg(long)]
    attitude: Option<String>,
    /// Disturbance: none, table1, section4b, constant:FX,FY,FZ, gusts:SEED[,RMS[,HZ]].
    #[arg(long)]
    disturbance: Option<String>,
    /// Initial position x,y,z (ENU, m); z > 0 starts airborne.
    #[arg(long, allow_hyphen_values = true)]
    initial: Option<String>,
    /// Start armed (with an airborne --initial, the vehicle holds position in POSCTL/Hold).
    #[arg(long)]
    armed: bool,
    /// Truth log CSV.
    #[arg(long)]
    log: Option<PathBuf>,
    /// MAVLink 2 signing key file (64 hex characters; or set ADP_MAVLINK_SIGNING_KEY): sign
    /// everything sent, drop wrongly signed or replayed input.
    #[arg(long)]
    signing_key_file: Option<PathBuf>,
    /// Drop unsigned input too (commands, setpoints, everything) and count it; refuse to
    /// start without a valid key.
    #[arg(long)]
    require_signing: bool,
}

fn signing_setup(args: &Args) -> Result<SigningSetup, SimError> {
    let file = args.signing_key_file.as_deref();
    let key = if args.require_signing {
        Some(signing::require_key(file, signing::KEY_ENV)?)
    } else {
        signing::load_key(file, signing::KEY_ENV)?
    };
    Ok(SigningSetup {
        key,
        require: args.require_signing,
    })
}

fn build(args: Args) -> Result<(ServerConfig, SigningSetup), SimError> {
    let signing = signing_setup(&args)?;
    let file = match &args.config {
        Some(p) => FileConfig::load(p)?,
        None => FileConfig::default(),
    };
    let mut sim = file.sim;
    if let Some(a) = &args.attitude {
        sim.vehicle.attitude =
            AttitudeModelKind::parse(a).map_err(|e| SimError::invalid("--attitude", e))?;
    }
    if let Some(d) = &args.disturbance {
        sim.disturbance =
            Disturbance::parse(d).map_err(|e| SimError::invalid("--disturbance", e))?;
    }
    if let Some(i) = &args.initial {
        let v: Vec<f64> = i
            .split(',')
            .map(|x| x.trim().parse::<f64>())
            .collect::<Result<_, _>>()
            .map_err(|e| SimError::invalid("--initial", format!("{i:?}: {e}")))?;
        if v.len() != 3 {
            return Err(SimError::invalid(
                "--initial",
                format!("needs x,y,z, got {i:?}"),
            ));
        }
        sim.initial.position = [v[0], v[1], v[2]];
    }
    if args.armed {
        sim.armed = true;
        if sim.mode == InitialMode::AutoLoiter && sim.initial.position[2] > 0.0 {
            sim.mode = InitialMode::Posctl;
        }
    }
    sim.validate()?;
    let speed = args.speed.unwrap_or(file.server.speed);
    if !(speed.is_finite() && speed > 0.0) {
        return Err(SimError::invalid(
            "--speed",
            format!("must be > 0, got {speed}"),
        ));
    }
    Ok((
        ServerConfig {
            bind: args.bind.unwrap_or(file.server.bind),
            peer: args.peer.unwrap_or(file.server.peer),
            speed,
            log: args.log.or(file.server.log),
            log_rate_hz: file.server.log_rate_hz,
            sim,
        },
        signing,
    ))
}

async fn shutdown_signal(handle: &server::SimHandle) {
    #[cfg(unix)]
    let mut term = tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()).ok();
    let term_fut = async {
        #[cfg(unix)]
        if let Some(t) = term.as_mut() {
            t.recv().await;
            return;
        }
        std::future::pending::<()>().await
    };
    let died = async {
        while !handle.is_finished() {
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
    };
    tokio::select! {
        _ = tokio::signal::ctrl_c() => tracing::info!("Ctrl-C: stopping"),
        _ = term_fut => tracing::info!("SIGTERM: stopping"),
        _ = died => tracing::error!("sim thread ended"),
    }
}

fn main() -> ExitCode {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info")),
        )
        .with_writer(std::io::stderr)
        .init();
    let (cfg, signing) = match build(Args::parse()) {
        Ok(c) => c,
        Err(e) => {
            eprintln!("adp-sim: {e}");
            return ExitCode::from(2);
        }
    };
    let (bind, peer, speed) = (cfg.bind, cfg.peer, cfg.speed);
    let attitude = cfg.sim.vehicle.attitude.name();
    let (signed, require) = (signing.key.is_some(), signing.require);
    let handle = match server::spawn_signed(cfg, signing) {
        Ok(h) => h,
        Err(e) => {
            eprintln!("adp-sim: cannot start: {e}");
            return ExitCode::FAILURE;
        }
    };
    tracing::info!(%bind, local = %handle.local_addr(), %peer, speed, attitude, signed, require_signing = require, "adp-sim running");
    let rt = match tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
    {
        Ok(rt) => rt,
        Err(e) => {
            eprintln!("adp-sim: runtime: {e}");
            return ExitCode::FAILURE;
        }
    };
    rt.block_on(shutdown_signal(&handle));
    match handle.stop() {
        Ok(s) => {
            tracing::info!(
                sim_time_s = format!("{:.1}", s.sim_time_s),
                rx = s.rx_messages,
                malformed = s.rx_malformed,
                foreign = s.rx_foreign,
                unknown = s.rx_unknown,
                tx = s.tx_datagrams,
                armed = s.final_armed,
                landed = s.final_landed,
                mode = %s.final_mode,
                log_rows = s.log_rows,
                signed_accepted = s.signing.accepted,
                rejected_unsigned = s.signing.unsigned,
                rejected_bad_signature = s.signing.bad_signature,
                rejected_replayed = s.signing.replayed,
                rejected_commands = s.signing.rejected_commands,
                rejected_setpoints = s.signing.rejected_setpoints,
                "adp-sim stopped"
            );
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("adp-sim: {e}");
            ExitCode::FAILURE
        }
    }
}
