//! The offboard daemon (tokio): `app::run(cfg, shutdown)`.
//!
//! Tasks, one per concern, under a `CancellationToken` + `TaskTracker`:
//! - [`rx`]: the only `recv()` caller; filters to the target autopilot, decodes telemetry
//!   into `watch` channels (vehicle view, latest position) and events (ACKs, params);
//! - [`control_loop`]: one controller step per fresh LOCAL_POSITION_NED (dt from the
//!   vehicle's `time_boot_ms`, clamped), allocation, frames, SET_ATTITUDE_TARGET sent
//!   directly (the hot path), one flight-log row per step;
//! - [`tx`]: every other outgoing message (commands, params) and the 1 Hz HEARTBEAT;
//! - [`watchdog`]: stale telemetry and heartbeat loss (rust-mavlink's UDP never reports
//!   link loss);
//! - [`supervisor`]: the mission state machine, run in the caller's task, raced against the
//!   shutdown future.
//!
//! Time: mission time and dt come from the vehicle's clock. Wall-clock timeouts are the
//! configured (vehicle-time) durations divided by `time_scale` (explicit; the demo passes its
//! `--speed`), see [`config`].

pub mod cli;
pub mod config;
pub mod control_loop;
pub mod demo;
pub mod mission;
pub mod rx;
pub mod supervisor;
pub mod tx;
pub mod watchdog;

use std::future::Future;
use std::sync::Arc;
use std::sync::atomic::{AtomicU8, AtomicU64, Ordering};
use std::time::Instant;

use anyhow::{Context, Result};
use tokio::sync::{mpsc, watch};
use tokio_util::sync::CancellationToken;
use tokio_util::task::TaskTracker;

pub use config::{Config, EndAction, RawConfig};

use crate::flightlog::{FlightLog, LogSender, Phase};
use crate::link::frames::V3;
use crate::link::messages::Landed;
use crate::link::{Conn, messages};

/// The latest LOCAL_POSITION_NED of the target vehicle.
#[derive(Clone, Copy, Debug)]
pub struct PosSample {
    /// Vehicle boot time, ms.
    pub time_boot_ms: u32,
    /// NED position, m.
    pub p_ned: V3,
    /// NED velocity, m/s.
    pub v_ned: V3,
    /// When it arrived (wall).
    pub received: Instant,
    /// Running count, to detect fresh samples.
    pub seq: u64,
}

/// What the bridge knows about the vehicle (from HEARTBEAT, ATTITUDE_QUATERNION,
/// EXTENDED_SYS_STATE).
#[derive(Clone, Copy, Debug)]
pub struct VehicleView {
    /// Arrival of the last autopilot HEARTBEAT.
    pub last_heartbeat: Option<Instant>,
    /// HEARTBEAT count.
    pub heartbeats: u64,
    /// HEARTBEAT.custom_mode.
    pub custom_mode: u32,
    /// Armed flag.
    pub armed: bool,
    /// MAV_AUTOPILOT of the target.
    pub autopilot: u8,
    /// Landed state (Undefined until EXTENDED_SYS_STATE arrives).
    pub landed: Landed,
    /// Attitude body FRD → NED `[w, x, y, z]`.
    pub q_ned_frd: Option<[f32; 4]>,
    /// When it arrived (wall).
    pub q_received: Option<Instant>,
}

impl Default for VehicleView {
    fn default() -> Self {
        VehicleView {
            last_heartbeat: None,
            heartbeats: 0,
            custom_mode: 0,
            armed: false,
            autopilot: 0,
            landed: Landed::Undefined,
            q_ned_frd: None,
            q_received: None,
        }
    }
}

/// Why the controller was stopped by a safety rule.
#[derive(Clone, Debug, PartialEq)]
pub enum SafetyTrip {
    /// The position left the geofence box (ENU).
    Geofence([f64; 3]),
    /// Non-finite state, reference or controller output.
    NonFinite(&'static str),
    /// No fresh position for this long (ms, wall × time_scale).
    StaleTelemetry(f64),
    /// The vehicle clock went backwards (reboot): never fly on old state.
    VehicleReboot {
        /// Previous timestamp (ms).
        was_ms: u32,
        /// New one.
        now_ms: u32,
    },
}

impl std::fmt::Display for SafetyTrip {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            SafetyTrip::Geofence(p) => write!(
                f,
                "geofence breach at ENU ({:.2}, {:.2}, {:.2}) m",
                p[0], p[1], p[2]
            ),
            SafetyTrip::NonFinite(what) => write!(f, "non-finite {what}"),
            SafetyTrip::StaleTelemetry(ms) => {
                write!(f, "stale telemetry: no fresh position for {ms:.0} ms")
            }
            SafetyTrip::VehicleReboot { was_ms, now_ms } => write!(
                f,
                "vehicle clock went backwards ({was_ms} ms → {now_ms} ms): vehicle rebooted"
            ),
        }
    }
}

/// Events for the supervisor.
#[derive(Clone, Debug)]
pub enum Event {
    /// COMMAND_ACK from the target.
    Ack {
        /// The command answered.
        command: mavlink::dialects::common::MavCmd,
        /// The answer.
        result: mavlink::dialects::common::MavResult,
    },
    /// PARAM_VALUE from the target.
    Param {
        /// Name.
        name: String,
        /// Value.
        value: f32,
        /// MAV_PARAM_TYPE.
        param_type: u8,
    },
    /// A safety rule stopped the controller.
    Safety(SafetyTrip),
    /// Trajectory and end hover flown.
    MissionDone,
    /// The autopilot HEARTBEAT stopped / came back.
    HeartbeatLost,
    /// HEARTBEAT is back after a loss.
    HeartbeatBack,
    /// The transport failed (fatal).
    LinkFailed(String),
}

/// What the control loop does on each fresh position.
#[derive(Clone)]
pub enum ControlMode {
    /// Send nothing.
    Off,
    /// Proof-of-life stream: level attitude at the current heading, zero thrust.
    Idle,
    /// Fly the plan (climb → track → hold) on the composite controller.
    Fly(Arc<mission::FlyPlan>),
    /// The autopilot has control (land / hold): log rows, send nothing.
    Observe(Phase),
}

impl ControlMode {
    /// Short name.
    pub fn name(&self) -> &'static str {
        match self {
            ControlMode::Off => "off",
            ControlMode::Idle => "idle",
            ControlMode::Fly(_) => "fly",
            ControlMode::Observe(_) => "observe",
        }
    }
}

/// Link counters: every received frame ends in exactly one of the `rx_*` counters.
#[derive(Debug, Default)]
pub struct Stats {
    /// Messages accepted from the target.
    pub rx_msgs: AtomicU64,
    /// Malformed frames (junk, bad CRC, truncated, undecodable payload).
    pub rx_errors: AtomicU64,
    /// Frames of a message id the dialect lacks.
    pub rx_unknown: AtomicU64,
    /// Unsigned frames while signing is required.
    pub rx_unsigned: AtomicU64,
    /// Wrongly signed or replayed frames.
    pub rx_bad_signature: AtomicU64,
    /// Datagrams from an address other than the pinned autopilot (UDP).
    pub rx_foreign_addr: AtomicU64,
    /// Valid messages from other systems or components, ignored.
    pub rx_ignored: AtomicU64,
    /// Positions older than the newest (reordered by the link), dropped.
    pub rx_late: AtomicU64,
    /// SET_ATTITUDE_TARGETs sent.
    pub tx_setpoints: AtomicU64,
    /// Other messages sent.
    pub tx_other: AtomicU64,
}

/// State shared by the tasks (handles only; no locks held across `.await`).
pub struct Shared {
    /// Configuration.
    pub cfg: Config,
    /// The connection.
    pub conn: Arc<Conn>,
    /// Stops every task.
    pub token: CancellationToken,
    /// Target sysid once locked (0 = none yet).
    pub target: AtomicU8,
    /// Vehicle view.
    pub vehicle: watch::Sender<VehicleView>,
    /// Latest position.
    pub pos: watch::Sender<Option<PosSample>>,
    /// Control mode.
    pub mode: watch::Sender<ControlMode>,
    /// Supervisor events.
    pub events: mpsc::UnboundedSender<Event>,
    /// Non-setpoint outgoing messages (to the tx task).
    pub outgoing: mpsc::UnboundedSender<mavlink::dialects::common::MavMessage>,
    /// Counters.
    pub stats: Stats,
    /// Daemon start.
    pub start: Instant,
}

impl Stats {
    /// A snapshot.
    pub fn snapshot(&self) -> LinkCounts {
        let l = |a: &AtomicU64| a.load(Ordering::Relaxed);
        LinkCounts {
            rx_msgs: l(&self.rx_msgs),
            rx_errors: l(&self.rx_errors),
            rx_unknown: l(&self.rx_unknown),
            rx_unsigned: l(&self.rx_unsigned),
            rx_bad_signature: l(&self.rx_bad_signature),
            rx_foreign_addr: l(&self.rx_foreign_addr),
            rx_ignored: l(&self.rx_ignored),
            rx_late: l(&self.rx_late),
            tx_setpoints: l(&self.tx_setpoints),
            tx_other: l(&self.tx_other),
        }
    }
}

/// The link counters at one moment (see [`Stats`]).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct LinkCounts {
    /// See [`Stats::rx_msgs`].
    pub rx_msgs: u64,
    /// See [`Stats::rx_errors`].
    pub rx_errors: u64,
    /// See [`Stats::rx_unknown`].
    pub rx_unknown: u64,
    /// See [`Stats::rx_unsigned`].
    pub rx_unsigned: u64,
    /// See [`Stats::rx_bad_signature`].
    pub rx_bad_signature: u64,
    /// See [`Stats::rx_foreign_addr`].
    pub rx_foreign_addr: u64,
    /// See [`Stats::rx_ignored`].
    pub rx_ignored: u64,
    /// See [`Stats::rx_late`].
    pub rx_late: u64,
    /// SET_ATTITUDE_TARGETs sent.
    pub tx_setpoints: u64,
    /// Other messages sent.
    pub tx_other: u64,
}

impl LinkCounts {
    /// Malformed + unknown-id frames (the log's `rx_errors`).
    pub fn errors(&self) -> u64 {
        self.rx_errors + self.rx_unknown
    }
    /// Frames refused by signing or the pinned address (the log's `rx_rejected`).
    pub fn rejected(&self) -> u64 {
        self.rx_unsigned + self.rx_bad_signature + self.rx_foreign_addr
    }
}

impl Shared {
    /// Target sysid, if locked.
    pub fn target(&self) -> Option<u8> {
        match self.target.load(Ordering::Relaxed) {
            0 => None,
            t => Some(t),
        }
    }
    /// Our header.
    pub fn header(&self) -> mavlink::MavHeader {
        let sysid = self.cfg.link.our_sysid.or(self.target()).unwrap_or(1);
        messages::header(sysid)
    }
    /// Seconds since start (wall).
    pub fn elapsed(&self) -> f64 {
        self.start.elapsed().as_secs_f64()
    }
    /// Queue a non-setpoint message.
    pub fn send(&self, msg: mavlink::dialects::common::MavMessage) {
        self.outgoing.send(msg).ok();
    }
    /// Set the control mode.
    pub fn set_mode(&self, m: ControlMode) {
        self.mode.send_replace(m);
    }
}

/// Tracking metrics over the `track` phase.
#[derive(Clone, Debug, Default)]
pub struct Metrics {
    /// Control steps (all phases).
    pub steps: u64,
    /// Steps in `track`.
    pub track_steps: u64,
    /// Σ |e_p|² over `track`.
    pub sum_sq: f64,
    /// max |e_p| over `track` (m).
    pub max_err: f64,
    /// ∫ (eᵀQe + u_eᵀRu_e) dt over `track`.
    pub value_integral: f64,
    /// Largest critic weight norm ‖Ŵ‖ seen.
    pub max_weight_norm: f64,
    /// Steps where the controller clamped ‖Ŵ‖ to `critic.weight_bound`.
    pub weight_clamps: u64,
    /// Steps where the allocation hit the tilt limit.
    pub tilt_limited: u64,
    /// Steps where it hit a thrust limit.
    pub thrust_limited: u64,
    /// Steps held by the controller (non-OK status).
    pub held_steps: u64,
    /// Positions never stepped on because a newer one had arrived first (the loop always
    /// takes the latest sample).
    pub skipped_positions: u64,
    /// Steps where the observer had to be told the commanded acceleration because no fresh
    /// measured attitude was there (`control.observer_input = "measured"`).
    pub observer_fallback_steps: u64,
}

impl Metrics {
    /// RMS position error over `track` (m).
    pub fn rms(&self) -> f64 {
        if self.track_steps == 0 {
            f64::NAN
        } else {
            (self.sum_sq / self.track_steps as f64).sqrt()
        }
    }
}

/// Timeline of the flight (wall seconds since start).
#[derive(Clone, Debug, Default)]
pub struct Timeline {
    /// First autopilot HEARTBEAT.
    pub heartbeat: Option<f64>,
    /// Telemetry rates acknowledged.
    pub rates: Option<f64>,
    /// OFFBOARD confirmed.
    pub offboard: Option<f64>,
    /// Attempts needed for OFFBOARD.
    pub offboard_attempts: u32,
    /// Armed confirmed.
    pub armed: Option<f64>,
    /// Land / hold commanded.
    pub end_commanded: Option<f64>,
    /// Landed (on ground).
    pub landed: Option<f64>,
    /// Disarmed confirmed.
    pub disarmed: Option<f64>,
}

/// Result of a run.
#[derive(Debug)]
pub struct Summary {
    /// Metrics.
    pub metrics: Metrics,
    /// Timeline.
    pub timeline: Timeline,
    /// Flight-log rows written.
    pub log_rows: u64,
    /// Link counters at the end.
    pub link: LinkCounts,
    /// How the run ended.
    pub outcome: Outcome,
    /// Vehicle armed at the end (last HEARTBEAT).
    pub armed_at_end: bool,
    /// Landed state at the end.
    pub landed_at_end: Landed,
}

/// How a run ended.
#[derive(Debug, Clone, PartialEq)]
pub enum Outcome {
    /// Mission flown to the end.
    Completed,
    /// Ctrl-C / SIGTERM; the configured action was commanded.
    Interrupted(EndAction),
}

/// Run the daemon until the mission ends or `shutdown` resolves. `Err` = the flight failed
/// (clear message; the caller exits non-zero).
pub async fn run(cfg: Config, shutdown: impl Future<Output = ()>) -> Result<Summary> {
    let conn = crate::link::connect(&cfg.connect).await?;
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
            FlightLog::create(p, crate::flightlog::MAX_WEIGHTS.min(law.controller().weights().len()))
                .context("opening the flight log")?,
        ),
        None => None,
    };
    let log_tx: Option<LogSender> = log.as_ref().map(|l| l.sender());
    let (events_tx, events_rx) = mpsc::unbounded_channel();
    let (out_tx, out_rx) = mpsc::unbounded_channel();
    let shared = Arc::new(Shared {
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
