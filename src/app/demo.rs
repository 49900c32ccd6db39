//! `adp-bridge demo`: start `adp-sim` in-process (real UDP on loopback, free ports; PX4-like
//! attitude, Table 1 disturbance, on the ground at the origin), fly the paper's trajectory from
//! the ground, write the flight log, the sim's truth log and the plots, print a summary.

use std::net::{SocketAddr, UdpSocket};
use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::Args;

use adp_sim::disturbance::Disturbance;
use adp_sim::quadrotor::AttitudeModelKind;
use adp_sim::server::{ServerConfig, SimStats};

use super::summary::Summary;
use super::{Config, RawConfig};

/// `adp-bridge demo`.
#[derive(Args, Debug, Clone)]
pub struct DemoArgs {
    /// Output directory (flight.csv, sim_truth.csv, PNGs).
    #[arg(long, default_value = "demo-out")]
    pub out: PathBuf,
    /// Sim clock ÷ wall clock (e.g. 4 finishes 4× faster than real time).
    #[arg(long, default_value_t = 1.0, allow_negative_numbers = true)]
    pub speed: f64,
    #[command(flatten)]
    pub mission: super::cli::MissionArgs,
    /// Sim attitude model: `px4` (default: PX4 SITL's inner loop as identified), `first-order`,
    /// `ideal`, `rigid-body`, `fast-pd` (a fast PD attitude loop with motor lag).
    #[arg(long, default_value = "px4")]
    pub attitude: String,
    /// Sim disturbance (`table1`, `none`, `section4b`, `constant:FX,FY,FZ`, `gusts:SEED`).
    #[arg(long, default_value = "table1")]
    pub disturbance: String,
    /// Skip the PNG report.
    #[arg(long)]
    pub no_plots: bool,
}

/// What [`fly_sim`] produced.
pub struct DemoRun {
    /// The bridge's summary.
    pub summary: Summary,
    /// The sim's statistics.
    pub sim: SimStats,
    /// Flight log path.
    pub flight_log: PathBuf,
    /// Truth log path.
    pub truth_log: PathBuf,
}

/// Fly `cfg` against an in-process adp-sim. `cfg.connect`, `time_scale` and `log` are set
/// here, then the config is validated, before the sim starts. `shutdown` is raced against the
/// mission like Ctrl-C.
pub async fn fly_sim(
    mut cfg: RawConfig,
    sim: adp_sim::config::SimConfig,
    speed: f64,
    out: &std::path::Path,
    shutdown: impl std::future::Future<Output = ()>,
) -> Result<DemoRun> {
    if !(speed.is_finite() && speed > 0.0) {
        anyhow::bail!("--speed must be finite and > 0, got {speed}");
    }
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let sock = UdpSocket::bind("127.0.0.1:0").context("binding the bridge socket")?;
    let bridge_addr = sock.local_addr()?;
    let flight_log = out.join("flight.csv");
    let truth_log = out.join("sim_truth.csv");
    cfg.connect = format!("udpin:{bridge_addr}");
    cfg.time_scale = speed;
    cfg.log = Some(flight_log.clone());
    let cfg = Config::try_from(cfg)?;
    let handle = adp_sim::server::spawn(ServerConfig {
        bind: SocketAddr::from(([127, 0, 0, 1], 0)),
        peer: bridge_addr,
        speed,
        log: Some(truth_log.clone()),
        log_rate_hz: 50.0,
        sim,
    })
    .context("starting adp-sim")?;
    tracing::info!(sim = %handle.local_addr(), bridge = %bridge_addr, speed, "adp-sim started");
    let conn = crate::transport::connect_udp_socket(sock).await?;
    let result = super::run_on(cfg, conn, shutdown).await;
    let sim_stats = tokio::task::spawn_blocking(move || handle.stop())
        .await
        .context("joining adp-sim")?
        .context("adp-sim")?;
    let summary = result?;
    Ok(DemoRun {
        summary,
        sim: sim_stats,
        flight_log,
        truth_log,
    })
}

/// The demo's sim: the given attitude model and disturbance, on the ground at the origin.
pub fn demo_sim(attitude: &str, disturbance: &str) -> Result<adp_sim::config::SimConfig> {
    let mut sim = adp_sim::config::SimConfig::default();
    sim.vehicle.attitude = AttitudeModelKind::parse(attitude).map_err(anyhow::Error::msg)?;
    sim.disturbance = Disturbance::parse(disturbance).map_err(anyhow::Error::msg)?;
    Ok(sim)
}

/// `adp-bridge demo`.
pub fn run(args: &DemoArgs) -> Result<()> {
    let cfg = args.mission.raw_config()?;
    let sim = demo_sim(&args.attitude, &args.disturbance)?;
    let rt = super::runtime::runtime()?;
    let t0 = std::time::Instant::now();
    let run = rt
        .block_on(fly_sim(
            cfg,
            sim,
            args.speed,
            &args.out,
            super::runtime::shutdown_signal(),
        ))
        .inspect_err(|e| {
            // A failed flight still has its summary; the error is printed once, by `main`.
            if let Some(s) = super::FlightFailed::summary_of(e) {
                s.print();
            }
        })?;
    let wall = t0.elapsed().as_secs_f64();
    if !args.no_plots {
        let files = crate::offline::report::run(&run.flight_log, &args.out)?;
        println!("plots: {} PNGs in {}", files.len(), args.out.display());
    }
    println!(
        "flight log: {}\nsim truth log: {}",
        run.flight_log.display(),
        run.truth_log.display()
    );
    run.summary.print();
    let sim = &run.sim;
    println!(
        "sim: {:.1} s simulated, final mode {}, armed {}, landed {}, setpoints received {}, failsafes {}",
        sim.sim_time_s,
        sim.final_mode,
        sim.final_armed,
        sim.final_landed,
        sim.rx_setpoints,
        sim.failsafes
    );
    println!("wall time: {wall:.1} s at speed {}", args.speed);
    Ok(())
}
