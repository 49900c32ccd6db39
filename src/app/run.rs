//! Start the daemon's tasks on a connection, run the mission, stop everything, finish the log.

use std::future::Future;
use std::sync::Arc;
use tokio::time::Instant;

use anyhow::{Context, Result};
use tokio::sync::mpsc;
use tokio_util::task::TaskTracker;

use super::state::{ControlMode, Shared};
use super::summary::{Metrics, Outcome, Summary};
use super::{Config, control_loop, critic_file, rx, supervisor, tx, watchdog};
use crate::offline::flightlog::{FlightLog, LogSender};
use crate::transport::Conn;

/// Run the daemon until the mission ends or `shutdown` resolves. `Err` = the flight failed
/// (clear message; the caller exits non-zero).
pub async fn run(cfg: Config, shutdown: impl Future<Output = ()>) -> Result<Summary> {
    tokio::pin!(shutdown);
    let conn = tokio::select! {
        c = connect(&cfg) => c?,
        () = &mut shutdown => anyhow::bail!("interrupted before the link was open"),
    };
    run_on(cfg, conn, shutdown).await
}

/// Open the link; with `link.reconnect`, retry with backoff (0.5 s doubling to 8 s) for up to
/// `link.connect_timeout_s` (an autopilot still booting).
async fn connect(cfg: &Config) -> Result<Conn> {
    let deadline = Instant::now() + cfg.wall(cfg.link.connect_timeout_s);
    let mut wait = std::time::Duration::from_millis(500);
    loop {
        match crate::transport::connect(&cfg.connect).await {
            Ok(c) => return Ok(c),
            Err(e) if cfg.link.reconnect && Instant::now() + wait < deadline => {
                tracing::warn!(
                    "{e}; retrying in {:.1} s (link.reconnect)",
                    wait.as_secs_f64()
                );
                tokio::time::sleep(wait).await;
                wait = (wait * 2).min(std::time::Duration::from_secs(8));
            }
            Err(e) => return Err(e.into()),
        }
    }
}

/// [`run`] on an already open connection (tests and the demo bind their socket first).
/// A failed flight's error is a [`FlightFailed`], which carries the flight's summary.
pub async fn run_on(
    cfg: Config,
    conn: Conn,
    shutdown: impl Future<Output = ()>,
) -> Result<Summary> {
    run_on_with(cfg, conn, shutdown, control_loop::run).await
}

/// [`run_on`] with the control task `control` in place of [`control_loop::run`]: the tests of
/// its supervision give it one that fails.
#[doc(hidden)]
pub async fn run_on_with<C, F>(
    cfg: Config,
    mut conn: Conn,
    shutdown: impl Future<Output = ()>,
    control: C,
) -> Result<Summary>
where
    C: FnOnce(Arc<Shared>, crate::control::FlightLaw, Option<LogSender>) -> F,
    F: Future<Output = Metrics> + Send + 'static,
{
    setup_signing(&cfg, &mut conn);
    run_shared(cfg, Arc::new(conn), None, shutdown, control).await
}

/// MAVLink 2 signing on `conn` if the config has a key (before the link is shared).
pub(crate) fn setup_signing(cfg: &Config, conn: &mut Conn) {
    if let Some(key) = &cfg.signing_key {
        conn.setup_signing(Some(key), cfg.link.require_signing);
        tracing::info!(require = cfg.link.require_signing, "MAVLink 2 signing on");
    }
}

/// One mission on a shared connection whose signing is set up (`adp-bridge serve` keeps it
/// open between missions); commands addressed to the bridge go to `own_commands`.
pub(crate) async fn run_shared<C, F>(
    cfg: Config,
    conn: Arc<Conn>,
    own_commands: Option<mpsc::Sender<super::state::OwnCommand>>,
    shutdown: impl Future<Output = ()>,
    control: C,
) -> Result<Summary>
where
    C: FnOnce(Arc<Shared>, crate::control::FlightLaw, Option<LogSender>) -> F,
    F: Future<Output = Metrics> + Send + 'static,
{
    // The plan against the geofence, before anything is sent (the CLI checked it already; a
    // library caller may not have).
    super::mission::check_config_plan(&cfg)?;
    // The link budget, before anything is sent: rates that fit, or a refusal naming them.
    let mut cfg = cfg;
    let budget = cfg.link_plan()?;
    tracing::info!("{}", budget.line());
    cfg.link.telemetry_rate_hz = budget.rate_hz;
    // The controller, built once (its configuration was checked with the rest).
    let law = crate::control::FlightLaw::new(&control_loop::flight_law_config(&cfg))
        .context("building the controller")?;
    let log = open_log(&cfg, &law).await?;
    let log_tx: Option<LogSender> = log.as_ref().map(|l| l.sender());
    let (events_tx, events_rx) = mpsc::channel(super::state::EVENTS_CAP);
    let (out_tx, out_rx) = mpsc::channel(super::state::OUTGOING_CAP);
    let mut shared = Shared::new(cfg, budget, conn, events_tx, out_tx);
    shared.own_commands = own_commands;
    let shared = Arc::new(shared);
    let tracker = spawn_link_tasks(&shared, out_rx);
    // Supervised: if it ends before the mission does (a panic, an error), the failsafe path.
    let mut control = tokio::spawn(control(shared.clone(), law, log_tx));
    tracker.close();

    let mut sup = supervisor::Supervisor::new(shared.clone(), events_rx);
    tokio::pin!(shutdown);
    let mut ended: Option<Metrics> = None;
    let result = tokio::select! {
        r = sup.mission() => r,
        () = &mut shutdown => {
            let action = shared.cfg.mission.on_shutdown;
            tracing::warn!(?action, "shutdown requested");
            sup.on_shutdown(action).await.map(|()| Outcome::Interrupted(action))
        }
        j = &mut control => {
            let why = match j {
                Ok(m) => {
                    ended = Some(m);
                    "the control task stopped".to_string()
                }
                Err(e) if e.is_panic() => {
                    ended = Some(Metrics::default()); // its state went with it
                    format!("the control task panicked: {}", panic_text(e.into_panic()))
                }
                Err(e) => {
                    ended = Some(Metrics::default());
                    format!("the control task failed: {e}")
                }
            };
            Err(sup.control_lost(&why).await)
        }
    };
    let mut metrics = stop_tasks(&shared, control, ended, &tracker).await;
    // The critic before the log: a failed write of either loses neither.
    let critic = save_critic(&shared.cfg, &mut metrics).await;
    let log_rows = match log {
        Some(l) => tokio::task::spawn_blocking(move || l.finish())
            .await
            .context("joining the flight-log writer")??,
        None => 0,
    };
    let judged = Outcome::judged(result.as_ref().ok().cloned(), &sup.timeline, &metrics);
    let summary = summarize(&shared, &sup, judged, metrics, log_rows, critic);
    conclude(result, summary)
}

/// `--critic-out` at the end of the flight, whatever its outcome, if the controller flew
/// ([`critic_file::finish`]); the critic the control task handed back moves into the report.
async fn save_critic(cfg: &Config, metrics: &mut Metrics) -> critic_file::Report {
    let at_end = std::mem::take(&mut metrics.critic);
    let report = critic_file::finish(cfg.critic_in.clone(), cfg.critic_out.clone(), at_end).await;
    match (&report.out, &report.save) {
        (Some(p), critic_file::Save::Written) => {
            tracing::info!(file = %p.display(), "critic snapshot saved");
        }
        (Some(p), critic_file::Save::Skipped(why)) => {
            tracing::warn!("critic snapshot not saved to {}: {why}", p.display());
        }
        // A failed write is the run's error, or logged beside the flight's own (`conclude`).
        _ => {}
    }
    report
}

/// The run's result: the flight's own error, else a failed `--critic-out` write (as the flight
/// log's own write failure is an error), each with the summary.
fn conclude(result: Result<Outcome, anyhow::Error>, summary: Summary) -> Result<Summary> {
    let error = match (result, summary.critic.write_error()) {
        (Ok(_), None) => return Ok(summary),
        (Ok(_), Some(write)) => write,
        (Err(error), write) => {
            if let Some(w) = write {
                tracing::error!("{w:#}");
            }
            error
        }
    };
    Err(FlightFailed {
        error,
        summary: Box::new(summary),
    }
    .into())
}

/// The flight log, if one is configured, opened with room for the law's weights. Opening the
/// file is a blocking call: not on the runtime's threads.
async fn open_log(cfg: &Config, law: &crate::control::FlightLaw) -> Result<Option<FlightLog>> {
    let Some(p) = cfg.log.clone() else {
        return Ok(None);
    };
    let n = crate::offline::flightlog::MAX_WEIGHTS.min(law.controller().weights().len());
    let log = tokio::task::spawn_blocking(move || FlightLog::create(&p, n))
        .await
        .context("opening the flight log")?
        .context("opening the flight log")?;
    Ok(Some(log))
}

/// The link's tasks (receive, send, heartbeat, TIMESYNC, watchdog), tracked so the end of the
/// run can wait for them.
fn spawn_link_tasks(
    shared: &Arc<Shared>,
    out_rx: mpsc::Receiver<mavlink::dialects::common::MavMessage>,
) -> TaskTracker {
    let tracker = TaskTracker::new();
    tracker.spawn(rx::run(shared.clone()));
    tracker.spawn(tx::run(shared.clone(), out_rx));
    tracker.spawn(tx::heartbeat(shared.clone()));
    tracker.spawn(tx::timesync(shared.clone()));
    tracker.spawn(watchdog::run(shared.clone()));
    tracker
}

/// Stop streaming and the tasks (3 s each at most); the control task's metrics (`ended` if it
/// already stopped, the default if it never says).
async fn stop_tasks(
    shared: &Shared,
    control: tokio::task::JoinHandle<Metrics>,
    ended: Option<Metrics>,
    tracker: &TaskTracker,
) -> Metrics {
    shared.set_mode(ControlMode::Off);
    shared.token.cancel();
    let metrics = match ended {
        Some(m) => m,
        None => match tokio::time::timeout(std::time::Duration::from_secs(3), control).await {
            Ok(Ok(m)) => m,
            _ => Metrics::default(),
        },
    };
    if tokio::time::timeout(std::time::Duration::from_secs(3), tracker.wait())
        .await
        .is_err()
    {
        tracing::warn!("some tasks did not stop within 3 s");
    }
    metrics
}

/// A failed flight: its error (printed once, by the caller) and its summary (printed too).
#[derive(Debug)]
pub struct FlightFailed {
    /// Why it failed.
    pub error: anyhow::Error,
    /// What was flown.
    pub summary: Box<Summary>,
}

impl std::fmt::Display for FlightFailed {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{:#}", self.error)
    }
}

impl std::error::Error for FlightFailed {}

impl FlightFailed {
    /// The summary of the flight `e` ended, if `e` is a failed flight.
    pub fn summary_of(e: &anyhow::Error) -> Option<&Summary> {
        e.downcast_ref::<FlightFailed>().map(|f| &*f.summary)
    }
}

fn panic_text(p: Box<dyn std::any::Any + Send>) -> String {
    match p.downcast::<String>() {
        Ok(s) => *s,
        Err(p) => match p.downcast::<&'static str>() {
            Ok(s) => (*s).to_string(),
            Err(_) => "(no message)".to_string(),
        },
    }
}

/// The flight's summary: what the tasks counted and the supervisor saw, at the end.
fn summarize(
    shared: &Shared,
    sup: &supervisor::Supervisor,
    outcome: Outcome,
    metrics: Metrics,
    log_rows: u64,
    critic: critic_file::Report,
) -> Summary {
    let view = *shared.vehicle.borrow();
    let link = shared.stats.snapshot();
    let mut telemetry = sup.telemetry.clone();
    telemetry.in_flight.reasserts = link.tx_reasserts;
    Summary {
        outcome,
        metrics,
        timeline: sup.timeline.clone(),
        log_rows,
        link,
        link_delay: shared
            .delay
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .summary(),
        compensation: shared.cfg.compensation(),
        cost: shared.cfg.controller.critic.cost_text(),
        armed_at_end: view.armed,
        landed_at_end: view.landed,
        landed_source: view.health.landed_source,
        answers: sup.answers,
        telemetry,
        budget: shared.budget.clone(),
        critic,
    }
}
