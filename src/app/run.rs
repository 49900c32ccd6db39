//! Start the daemon's tasks on a connection, run the mission, stop everything, finish the log.

use std::future::Future;
use std::sync::Arc;
use std::sync::atomic::{AtomicU8, AtomicU64};
use tokio::time::Instant;

use anyhow::{Context, Result};
use tokio::sync::{mpsc, watch};
use tokio_util::sync::CancellationToken;
use tokio_util::task::TaskTracker;

use super::state::{ControlMode, Metrics, Outcome, Shared, Stats, Summary, VehicleView};
use super::{Config, control_loop, rx, supervisor, tx, watchdog};
use crate::flightlog::{FlightLog, LogSender};
use crate::transport::Conn;

/// Run the daemon until the mission ends or `shutdown` resolves. `Err` = the flight failed
/// (clear message; the caller exits non-zero).
pub async fn run(cfg: Config, shutdown: impl Future<Output = ()>) -> Result<Summary> {
    let conn = crate::transport::connect(&cfg.connect).await?;
    run_on(cfg, conn, shutdown).await
}

/// [`run`] on an already open connection (tests and the demo bind their socket first).
pub async fn run_on(
    cfg: Config,
    mut conn: Conn,
    shutdown: impl Future<Output = ()>,
) -> Result<Summary> {
    if let Some(key) = &cfg.signing_key {
        conn.setup_signing(Some(key), cfg.link.require_signing);
        tracing::info!(require = cfg.link.require_signing, "MAVLink 2 signing on");
    }
    // The controller, built once (its configuration was checked with the rest).
    let law = crate::control::FlightLaw::new(&control_loop::flight_law_config(&cfg))
        .context("building the controller")?;
    let log = match &cfg.log {
        Some(p) => Some(
            FlightLog::create(
                p,
                crate::flightlog::MAX_WEIGHTS.min(law.controller().weights().len()),
            )
            .context("opening the flight log")?,
        ),
        None => None,
    };
    let log_tx: Option<LogSender> = log.as_ref().map(|l| l.sender());
    let (events_tx, events_rx) = mpsc::unbounded_channel();
    let (out_tx, out_rx) = mpsc::unbounded_channel();
    let stale_us = cfg.wall(cfg.link.stale_telemetry_ms / 1000.0).as_micros() as u64;
    let shared = Arc::new(Shared {
        stale_limit_us: AtomicU64::new(stale_us),
        plan_t_bits: AtomicU64::new(0),
        cfg,
        conn: Arc::new(conn),
        token: CancellationToken::new(),
        target: AtomicU8::new(0),
        vehicle: watch::Sender::new(VehicleView::default()),
        pos: watch::Sender::new(None),
        mode: watch::Sender::new(ControlMode::Off),
        events: events_tx,
        outgoing: out_tx,
        stats: Stats::default(),
        start: Instant::now(),
    });
    let tracker = TaskTracker::new();
    tracker.spawn(rx::run(shared.clone()));
    tracker.spawn(tx::run(shared.clone(), out_rx));
    tracker.spawn(tx::heartbeat(shared.clone()));
    tracker.spawn(watchdog::run(shared.clone()));
    let control = tokio::spawn(control_loop::run(shared.clone(), law, log_tx));
    tracker.close();

    let mut sup = supervisor::Supervisor::new(shared.clone(), events_rx);
    tokio::pin!(shutdown);
    let result = tokio::select! {
        r = sup.mission() => r.map(|()| Outcome::Completed),
        () = &mut shutdown => {
            let action = shared.cfg.mission.on_shutdown;
            tracing::warn!(?action, "shutdown requested");
            sup.on_shutdown(action).await.map(|()| Outcome::Interrupted(action))
        }
    };
    // Stop streaming, stop the tasks, finish the log.
    shared.set_mode(ControlMode::Off);
    shared.token.cancel();
    let metrics = match tokio::time::timeout(std::time::Duration::from_secs(3), control).await {
        Ok(Ok(m)) => m,
        _ => Metrics::default(),
    };
    if tokio::time::timeout(std::time::Duration::from_secs(3), tracker.wait())
        .await
        .is_err()
    {
        tracing::warn!("some tasks did not stop within 3 s");
    }
    let log_rows = match log {
        Some(l) => tokio::task::spawn_blocking(move || l.finish())
            .await
            .context("joining the flight-log writer")??,
        None => 0,
    };
    let view = *shared.vehicle.borrow();
    let outcome = result?;
    Ok(Summary {
        metrics,
        timeline: sup.timeline.clone(),
        log_rows,
        link: shared.stats.snapshot(),
        outcome,
        armed_at_end: view.armed,
        landed_at_end: view.landed,
    })
}
