//! `adp-sim`: a MAVLink quadrotor that behaves like PX4 SITL (see the crate docs).

use adp_sim::SimError;
use adp_sim::config::{FileConfig, InitialMode};
use adp_sim::disturbance::Disturbance;
use adp_sim::quadrotor::AttitudeModelKind;
use adp_sim::server::{self, ServerConfig, SigningSetup};
use adp_sim::signing;
use clap::Parser;
use std::io::IsTerminal;
use std::net::SocketAddr;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

#[derive(Parser, Debug)]
#[command(
    name = "adp-sim",
    version,
    about = "A MAVLink quadrotor that behaves like PX4 SITL",
    long_about = "A MAVLink quadrotor that behaves like PX4 SITL. By default it is a realistic \
                  vehicle: PX4 SITL's identified inner loop (px4 attitude model) and a light wind. --ideal \
                  gives the paper's setting (attitude reached instantly, the Table 1 wind).",
    // `--speed -2` is a value for clap, then an error of ours that names it; not "unexpected
    // argument '-2'".
    allow_negative_numbers = true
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
    /// The paper's setting: ideal attitude and the Table 1 disturbance (unless --attitude or
    /// --disturbance say otherwise).
    #[arg(long)]
    ideal: bool,
    /// Attitude model: ideal, first-order, rigid-body, px4 or fast-pd [default: px4; --ideal: ideal].
    #[arg(long)]
    attitude: Option<String>,
    /// Disturbance: none, table1, section4b, constant:FX,FY,FZ, gusts:SEED[,RMS[,HZ]]
    /// [default: a light wind; --ideal: table1].
    #[arg(long)]
    disturbance: Option<String>,
    /// Initial position x,y,z (ENU, m). z > 0 starts airborne, armed and holding in Position
    /// mode (a PX4 vehicle in the air is armed).
    #[arg(long, allow_hyphen_values = true)]
    initial: Option<String>,
    /// Start armed (on the ground: PX4's auto-disarm applies after COM_DISARM_PRFLT).
    #[arg(long)]
    armed: bool,
    /// Truth log CSV (missing parent directories are created).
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

/// What the command line asks for, checked: the server, signing, and what to tell the user
/// about the start state.
fn build(args: Args) -> Result<(ServerConfig, SigningSetup, Option<String>), SimError> {
    let signing = signing_setup(&args)?;
    let file = match &args.config {
        Some(p) => FileConfig::load(p)?,
        None => FileConfig::default(),
    };
    let mut sim = file.sim;
    if args.ideal {
        sim.vehicle.attitude = AttitudeModelKind::Ideal;
        sim.disturbance = Disturbance::Table1;
    }
    if let Some(a) = &args.attitude {
        sim.vehicle.attitude = AttitudeModelKind::parse(a)
            .map_err(|e| SimError::invalid("--attitude", e.to_string()))?;
    }
    if let Some(d) = &args.disturbance {
        sim.disturbance = Disturbance::parse(d)?;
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
    let airborne = sim.initial.position[2] > 0.0;
    let mut note = None;
    if airborne && !sim.armed {
        note = Some(format!(
            "starting airborne at z = {} m: armed and holding in Position mode (a PX4 vehicle \
             in the air is armed; a client takes over by streaming setpoints and switching to \
             OFFBOARD, e.g. `adp-bridge fly --takeover`)",
            sim.initial.position[2]
        ));
    }
    if args.armed || airborne {
        sim.armed = true;
        if sim.mode == InitialMode::AutoLoiter && airborne {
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
        note,
    ))
}

/// The disturbance in the command line's words.
fn describe(d: &Disturbance) -> String {
    match d {
        Disturbance::None => "none".into(),
        Disturbance::Table1 => "table1".into(),
        Disturbance::Section4b => "section4b".into(),
        Disturbance::Constant { force: f } => format!("constant:{},{},{}", f[0], f[1], f[2]),
        Disturbance::Gusts {
            seed,
            rms,
            max_freq_hz,
            mean: m,
        } => format!(
            "gusts:{seed},{rms},{max_freq_hz} + mean [{}, {}, {}] N",
            m[0], m[1], m[2]
        ),
    }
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
    // Colour only for a terminal: journals and redirected logs get plain text.
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info")),
        )
        .with_writer(std::io::stderr)
        .with_ansi(std::io::stderr().is_terminal())
        .init();
    let (cfg, signing, note) = match build(Args::parse()) {
        Ok(c) => c,
        Err(e) => {
            eprintln!("adp-sim: {e}");
            return ExitCode::from(2);
        }
    };
    let (bind, peer, speed) = (cfg.bind, cfg.peer, cfg.speed);
    let attitude = cfg.sim.vehicle.attitude.name();
    let disturbance = describe(&cfg.sim.disturbance);
    let (signed, require) = (signing.key.is_some(), signing.require);
    let handle = match server::spawn_signed(cfg, signing) {
        Ok(h) => h,
        Err(e) => {
            let hint = match &e {
                SimError::Bind { .. } => {
                    " (is another adp-sim or a PX4 SITL using it? pick another with --bind)"
                }
                _ => "",
            };
            eprintln!("adp-sim: cannot start: {e}{hint}");
            return ExitCode::FAILURE;
        }
    };
    if let Some(n) = note {
        tracing::info!("{n}");
    }
    tracing::info!(%bind, local = %handle.local_addr(), %peer, speed, attitude, %disturbance, signed, require_signing = require, "adp-sim running");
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
