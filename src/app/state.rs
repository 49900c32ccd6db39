//! What the daemon's tasks share: the vehicle as seen, the latest position, the control mode,
//! events for the supervisor, link counters, and the run's metrics, timeline and summary.

use std::sync::Arc;
use std::sync::atomic::{AtomicU8, AtomicU64, Ordering};
use tokio::time::Instant;

use tokio::sync::{mpsc, watch};
use tokio_util::sync::CancellationToken;

use super::config::{Config, EndAction};
use super::mission;

use crate::control::MeasuredState;
use crate::link::health::Health;
use crate::link::messages;
use crate::link::messages::{Attitude, Landed};
use crate::offline::flightlog::Phase;
use crate::transport::Conn;
use mavlink::dialects::common::{MavAutopilot, MavParamType};

/// The latest position of the target vehicle (LOCAL_POSITION_NED, in ENU).
#[derive(Clone, Copy, Debug)]
pub struct PosSample {
    /// Vehicle boot time, ms.
    pub time_boot_ms: u32,
    /// Which boot of the vehicle it belongs to (`link::clock::VehicleClock::boot`): a change
    /// is a reboot.
    pub boot: u32,
    /// Position and velocity, ENU, re-anchored across the estimator's resets (what the
    /// bridge flies on: `control::reset`); as reported: `state.p + reset.offset`.
    pub state: MeasuredState,
    /// The estimator resets found so far and the re-anchoring offset.
    pub reset: ResetState,
    /// When it arrived (wall).
    pub received: Instant,
    /// Running count, to detect fresh samples.
    pub seq: u64,
}

/// The estimator resets found by the receive task (`control::reset`).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ResetState {
    /// How many so far.
    pub count: u32,
    /// The sum of their deltas (m, ENU): reported position − flown position.
    pub offset: crate::control::Vec3,
    /// The latest.
    pub last: Option<crate::control::Reset>,
}

/// One estimator reset in flight (the summary's timeline).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ResetEntry {
    /// Wall seconds since the start.
    pub at: f64,
    /// Plan time (s), if flying.
    pub plan_t: Option<f64>,
    /// The reset.
    pub reset: crate::control::Reset,
}

impl std::fmt::Display for ResetEntry {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let r = &self.reset;
        if r.delta == crate::control::Vec3::zeros() {
            return write!(
                f,
                "at {:.2} s (plan {}, vehicle {:.2} s): the autopilot's reset_counter changed, no \
                 position step with it (a velocity, heading or sub-5 cm reset): nothing re-anchored",
                self.at,
                self.plan_t.map_or("-".into(), |t| format!("{t:.2} s")),
                r.t_s
            );
        }
        write!(
            f,
            "at {:.2} s (plan {}, vehicle {:.2} s): estimate jumped by [{:.2}, {:.2}, {:.2}] m ENU ({:.2} m, {}); plan and state re-anchored, offset now [{:.2}, {:.2}, {:.2}] m",
            self.at,
            self.plan_t.map_or("-".into(), |t| format!("{t:.2} s")),
            r.t_s,
            r.delta.x,
            r.delta.y,
            r.delta.z,
            r.delta.norm(),
            r.source.as_str(),
            r.offset.x,
            r.offset.y,
            r.offset.z
        )
    }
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
    /// Which autopilot the target is.
    pub autopilot: MavAutopilot,
    /// Landed state (Undefined until EXTENDED_SYS_STATE arrives).
    pub landed: Landed,
    /// The latest measured attitude (ENU; and MAVLink's, for the log).
    pub attitude: Option<Attitude>,
    /// When it arrived (wall).
    pub q_received: Option<Instant>,
    /// What it reports about its readiness (SYS_STATUS, EKF_STATUS_REPORT, system status),
    /// where the landed state and the attitude come from.
    pub health: Health,
}

impl Default for VehicleView {
    fn default() -> Self {
        VehicleView {
            last_heartbeat: None,
            heartbeats: 0,
            custom_mode: 0,
            armed: false,
            autopilot: MavAutopilot::MAV_AUTOPILOT_INVALID,
            landed: Landed::Undefined,
            attitude: None,
            q_received: None,
            health: Health::default(),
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
    /// The stability guard's last rung (`control::guard`): why.
    Unstable(String),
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
            SafetyTrip::Unstable(why) => write!(f, "stability guard: {why}"),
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
        param_type: MavParamType,
    },
    /// A safety rule stopped the controller.
    Safety(SafetyTrip),
    /// Trajectory and end hover flown.
    MissionDone,
    /// The stability guard took a rung of its ladder (for the timeline).
    Guard(GuardEvent),
    /// The autopilot HEARTBEAT stopped / came back.
    HeartbeatLost,
    /// HEARTBEAT is back after a loss.
    HeartbeatBack,
    /// The transport failed (fatal).
    LinkFailed(String),
    /// The transport died and is being reopened (`link.reconnect`): a heartbeat loss until
    /// the autopilot is heard again.
    LinkDown(String),
    /// STATUSTEXT from the target (also logged by the receive task).
    StatusText {
        /// Severity.
        severity: mavlink::dialects::common::MavSeverity,
        /// Text.
        text: String,
    },
    /// Discovery heard several autopilots and no `target_sysid` is set (fatal).
    Ambiguous(Vec<crate::link::Heard>),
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
    /// Fly the rest of the plan after a telemetry gap: rejoin from where the vehicle holds.
    Rejoin(Arc<mission::Leg>),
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
            ControlMode::Rejoin(_) => "rejoin",
            ControlMode::Observe(_) => "observe",
        }
    }

    /// The controller flies (the stale-telemetry rule applies).
    pub fn is_flying(&self) -> bool {
        matches!(self, ControlMode::Fly(_) | ControlMode::Rejoin(_))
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
    /// Events dropped because the supervisor's queue was full (ACKs and parameters first).
    pub events_dropped: AtomicU64,
    /// Outgoing messages dropped because the send queue was full.
    pub tx_dropped: AtomicU64,
}

/// Capacity of the supervisor's event queue.
pub const EVENTS_CAP: usize = 1024;
/// Slots of it kept for the daemon's own events (safety trips, heartbeat loss, link failure,
/// mission done): a vehicle flooding COMMAND_ACK / PARAM_VALUE cannot crowd them out.
pub const EVENTS_RESERVED: usize = 64;
/// Capacity of the outgoing (non-setpoint) queue.
pub const OUTGOING_CAP: usize = 256;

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
    /// Supervisor events (bounded, [`EVENTS_CAP`]: see [`Shared::event`]).
    pub events: mpsc::Sender<Event>,
    /// Non-setpoint outgoing messages to the tx task (bounded, [`OUTGOING_CAP`]).
    pub outgoing: mpsc::Sender<mavlink::dialects::common::MavMessage>,
    /// Counters.
    pub stats: Stats,
    /// Daemon start.
    pub start: Instant,
    /// The stale-telemetry limit now (wall µs): `link.stale_telemetry_ms`, raised by the receive
    /// task to 5 measured position periods (`link::clock::stale_limit_ms`).
    pub stale_limit_us: AtomicU64,
    /// Plan time (s, f64 bits) of the last step the controller flew: where a resume rejoins.
    pub plan_t_bits: AtomicU64,
    /// The link's delay as measured (TIMESYNC, positions' timestamps): written by the receive
    /// task, read by the control loop (never held across an `.await`).
    pub delay: std::sync::Mutex<crate::link::latency::LinkDelay>,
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
            events_dropped: l(&self.events_dropped),
            tx_dropped: l(&self.tx_dropped),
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
    /// See [`Stats::events_dropped`].
    pub events_dropped: u64,
    /// See [`Stats::tx_dropped`].
    pub tx_dropped: u64,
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
    /// Queue a non-setpoint message (dropped and counted if the queue is full).
    pub fn send(&self, msg: mavlink::dialects::common::MavMessage) {
        if let Err(mpsc::error::TrySendError::Full(_)) = self.outgoing.try_send(msg)
            && self.stats.tx_dropped.fetch_add(1, Ordering::Relaxed) == 0
        {
            tracing::warn!("send queue full: dropping outgoing messages (counted)");
        }
    }
    /// Tell the supervisor. What the vehicle sends (COMMAND_ACK, PARAM_VALUE) is dropped, and
    /// counted, once the queue is down to its last [`EVENTS_RESERVED`] slots; the daemon's own
    /// events use those.
    pub fn event(&self, ev: Event) {
        let from_vehicle = matches!(
            ev,
            Event::Ack { .. } | Event::Param { .. } | Event::StatusText { .. }
        );
        let full = from_vehicle && self.events.capacity() <= EVENTS_RESERVED;
        let dropped = full
            || matches!(
                self.events.try_send(ev),
                Err(mpsc::error::TrySendError::Full(_))
            );
        if dropped && self.stats.events_dropped.fetch_add(1, Ordering::Relaxed) == 0 {
            tracing::warn!(
                "supervisor queue full: dropping the vehicle's ACKs, parameters and STATUSTEXTs (counted)"
            );
        }
    }
    /// Set the control mode.
    pub fn set_mode(&self, m: ControlMode) {
        self.mode.send_replace(m);
    }
    /// Plan time (s) of the last step flown.
    pub fn plan_t(&self) -> f64 {
        f64::from_bits(self.plan_t_bits.load(Ordering::Relaxed))
    }
    /// The stale-telemetry limit now (wall).
    pub fn stale_limit(&self) -> std::time::Duration {
        std::time::Duration::from_micros(self.stale_limit_us.load(Ordering::Relaxed))
    }
    /// The stale-telemetry limit now, vehicle ms.
    pub fn stale_limit_ms(&self) -> f64 {
        self.stale_limit().as_secs_f64() * 1000.0 * self.cfg.time_scale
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
    /// Steps that compensated a link delay (the law acted on the predicted state).
    pub compensated_steps: u64,
    /// Estimator resets seen by the control loop (re-anchored), in order.
    pub resets: Vec<ResetEntry>,
    /// Steps of `track` at the tilt limit.
    pub track_tilt_limited: u64,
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
    /// Telemetry gaps in flight, in order.
    pub gaps: Vec<Gap>,
    /// Flights resumed after a gap.
    pub resumes: u32,
    /// The stability guard's actions, in order.
    pub guard: Vec<GuardEvent>,
}

/// One rung of the stability guard's ladder (`control::guard`), as the timeline keeps it.
#[derive(Clone, Debug, PartialEq)]
pub struct GuardEvent {
    /// Wall seconds since the start.
    pub at: f64,
    /// Plan time (s) of the step it acted on.
    pub plan_t: f64,
    /// The flight log's time (s, vehicle clock since the climb started).
    pub log_t: f64,
    /// What it did.
    pub action: crate::control::guard::GuardAction,
    /// Why (the window's figures).
    pub why: String,
    /// The law flown from then on (degrade), in words.
    pub law: String,
}

impl std::fmt::Display for GuardEvent {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        use crate::control::guard::GuardAction;
        let what = match self.action {
            GuardAction::Degrade => "degraded",
            GuardAction::Hold => "HOLD",
        };
        write!(
            f,
            "{what} at plan {:.2} s (log {:.2} s, wall {:.2} s): {}",
            self.plan_t, self.log_t, self.at, self.why
        )?;
        if !self.law.is_empty() {
            write!(f, "; now flying: {}", self.law)?;
        }
        Ok(())
    }
}

/// How a telemetry gap in flight ended.
#[derive(Clone, Debug, PartialEq)]
pub enum GapOutcome {
    /// Still being ridden through (the run ended in it).
    Open,
    /// Telemetry came back in time: OFFBOARD re-entered, the plan rejoined.
    Resumed,
    /// Not back within `mission.resume_within_s`: the end action was commanded.
    EndAction(EndAction),
    /// Not resumed for another reason (the reason).
    Abandoned(String),
}

/// One telemetry gap in flight. Times are wall seconds since the start.
#[derive(Clone, Debug)]
pub struct Gap {
    /// The controller stopped (the watchdog's trip).
    pub at: f64,
    /// Plan time it stopped at (s).
    pub plan_t: f64,
    /// Age of the newest position then and the limit (vehicle ms).
    pub stale_ms: f64,
    /// The stale limit then (vehicle ms).
    pub limit_ms: f64,
    /// HOLD confirmed.
    pub hold_at: Option<f64>,
    /// Fresh telemetry back.
    pub back_at: Option<f64>,
    /// Length of the gap in the vehicle's clock: newest position before it → first after (s).
    pub vehicle_gap_s: Option<f64>,
    /// OFFBOARD re-entered.
    pub resumed_at: Option<f64>,
    /// How it ended.
    pub outcome: GapOutcome,
}

impl std::fmt::Display for Gap {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let rel = |t: Option<f64>| t.map_or("-".to_string(), |t| format!("+{:.2} s", t - self.at));
        write!(
            f,
            "at {:.2} s (plan {:.2} s): no fresh position for {:.0} ms (limit {:.0} ms); HOLD {}; telemetry back {} (vehicle gap {}); OFFBOARD again {}; {:?}",
            self.at,
            self.plan_t,
            self.stale_ms,
            self.limit_ms,
            rel(self.hold_at),
            rel(self.back_at),
            self.vehicle_gap_s
                .map_or("-".to_string(), |g| format!("{g:.2} s")),
            rel(self.resumed_at),
            self.outcome
        )
    }
}

/// The autopilot's final COMMAND_ACKs, counted by result (issue 14: nothing the bridge sends
/// may be DENIED or UNSUPPORTED).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct CommandAnswers {
    /// ACCEPTED.
    pub accepted: u64,
    /// TEMPORARILY_REJECTED.
    pub temporarily_rejected: u64,
    /// DENIED.
    pub denied: u64,
    /// UNSUPPORTED.
    pub unsupported: u64,
    /// FAILED.
    pub failed: u64,
    /// IN_PROGRESS (not final: the command goes on).
    pub in_progress: u64,
    /// CANCELLED and anything newer.
    pub other: u64,
}

impl CommandAnswers {
    /// Count `r`.
    pub fn count(&mut self, r: mavlink::dialects::common::MavResult) {
        use mavlink::dialects::common::MavResult as R;
        *match r {
            R::MAV_RESULT_ACCEPTED => &mut self.accepted,
            R::MAV_RESULT_TEMPORARILY_REJECTED => &mut self.temporarily_rejected,
            R::MAV_RESULT_DENIED => &mut self.denied,
            R::MAV_RESULT_UNSUPPORTED => &mut self.unsupported,
            R::MAV_RESULT_FAILED => &mut self.failed,
            R::MAV_RESULT_IN_PROGRESS => &mut self.in_progress,
            _ => &mut self.other,
        } += 1;
    }

    /// The summary line (`command answers: ACCEPTED n, …`).
    pub fn line(&self) -> String {
        format!(
            "command answers: ACCEPTED {}, TEMPORARILY_REJECTED {}, DENIED {}, UNSUPPORTED {}, FAILED {} (IN_PROGRESS {}, other {})",
            self.accepted,
            self.temporarily_rejected,
            self.denied,
            self.unsupported,
            self.failed,
            self.in_progress,
            self.other
        )
    }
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
    /// The link's delay over the flight (TIMESYNC), if the vehicle answered.
    pub link_delay: Option<crate::link::latency::DelaySummary>,
    /// How the delay was compensated (`control.compensate_delay`, `control.delay_ms`).
    pub compensation: String,
    /// Vehicle armed at the end (last HEARTBEAT).
    pub armed_at_end: bool,
    /// Landed state at the end.
    pub landed_at_end: Landed,
    /// Where it came from.
    pub landed_source: crate::link::health::LandedSource,
    /// The autopilot's answers to the bridge's commands.
    pub answers: CommandAnswers,
    /// How the telemetry was set up and what arrived.
    pub telemetry: super::supervisor::telemetry::TelemetryReport,
}

/// How a run ended.
#[derive(Debug, Clone, PartialEq)]
pub enum Outcome {
    /// Mission flown to the end.
    Completed,
    /// Flown to the end, but on the stability guard's safer law, or mostly at the tilt limit
    /// (what, in words).
    CompletedDegraded(String),
    /// The stability guard stopped the flight: HOLD, then the end action (why).
    Unstable(String),
    /// Ctrl-C / SIGTERM; the configured action was commanded.
    Interrupted(EndAction),
    /// The vehicle left the bridge's mode in flight (the autopilot's failsafe, a pilot, a
    /// ground station): the bridge stopped streaming at once, commanded nothing, and watched.
    /// Not a failure of the bridge: its own exit code ([`Outcome::exit_code`]).
    HandedOver(HandOver),
    /// The flight failed (the error says why; printed once, after the summary).
    Failed,
}

/// Exit status of `adp-bridge fly` when the flight was handed over to the autopilot
/// ([`Outcome::HandedOver`]); 0 is a completed (or interrupted) flight, 1 a failure, 2 a usage
/// error (clap), [`EXIT_UNSTABLE`] a flight the stability guard stopped.
pub const EXIT_HANDED_OVER: u8 = 3;

/// Exit status of `adp-bridge fly` when the stability guard held the vehicle and commanded
/// the end action ([`Outcome::Unstable`]): the bridge did what it should, but the flight is
/// not one to trust.
pub const EXIT_UNSTABLE: u8 = 4;

/// Share of `track` at the tilt limit above which a flight is not "Completed".
pub const MOSTLY_TILT_LIMITED: f64 = 0.5;

impl Outcome {
    /// The process exit status for this outcome.
    pub fn exit_code(&self) -> u8 {
        match self {
            Outcome::Completed | Outcome::CompletedDegraded(_) | Outcome::Interrupted(_) => 0,
            Outcome::HandedOver(_) => EXIT_HANDED_OVER,
            Outcome::Unstable(_) => EXIT_UNSTABLE,
            Outcome::Failed => 1,
        }
    }

    /// What the run's result (`flown`: `None` = failed) means given the guard's actions and the
    /// metrics: a guard HOLD is [`Outcome::Unstable`]; a completed flight on the safer law, or
    /// with more than [`MOSTLY_TILT_LIMITED`] of its track at the tilt limit, is
    /// [`Outcome::CompletedDegraded`].
    pub fn judged(flown: Option<Outcome>, tl: &Timeline, m: &Metrics) -> Outcome {
        use crate::control::guard::GuardAction;
        if let Some(h) = tl.guard.iter().find(|g| g.action == GuardAction::Hold) {
            return Outcome::Unstable(format!("at plan {:.2} s: {}", h.plan_t, h.why));
        }
        match flown {
            Some(Outcome::Completed) => {
                let mut why: Vec<String> = tl
                    .guard
                    .iter()
                    .map(|g| format!("{} from plan {:.2} s", g.law, g.plan_t))
                    .collect();
                let share = m.track_tilt_limited as f64 / m.track_steps.max(1) as f64;
                if share > MOSTLY_TILT_LIMITED {
                    why.push(format!(
                        "{:.0} % of the track at the tilt limit",
                        100.0 * share
                    ));
                }
                if why.is_empty() {
                    Outcome::Completed
                } else {
                    Outcome::CompletedDegraded(why.join("; "))
                }
            }
            Some(o) => o,
            None => Outcome::Failed,
        }
    }
}

/// A hand-over in flight: to which mode, why, and what the vehicle did after.
#[derive(Debug, Clone, PartialEq)]
pub struct HandOver {
    /// The mode the vehicle went to, as the autopilot names it ("AUTO_LOITER", "LAND").
    pub mode: String,
    /// The bridge's own mode it left ("OFFBOARD", "GUIDED_NOGPS").
    pub from: String,
    /// Armed at the hand-over.
    pub armed: bool,
    /// The autopilot's last relevant STATUSTEXT around the hand-over ("Battery Failsafe"),
    /// if it sent one.
    pub reason: Option<String>,
    /// Plan time of the hand-over (s).
    pub plan_t: f64,
    /// Wall seconds since the start.
    pub at: f64,
    /// The modes it went through while watched, after `mode`.
    pub then: Vec<String>,
    /// Disarmed while watched (wall s since the start), or `None`: still armed when the
    /// watch (`mission.handover_watch_s`) ended.
    pub disarmed_at: Option<f64>,
    /// The watch is over (`then` and `disarmed_at` are final).
    pub watched: bool,
}

impl std::fmt::Display for HandOver {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "the vehicle left {} for {} at plan time {:.1} s ({}armed)",
            self.from,
            self.mode,
            self.plan_t,
            if self.armed { "" } else { "dis" }
        )?;
        match &self.reason {
            Some(r) => write!(f, "; the autopilot said \"{r}\"")?,
            None => write!(
                f,
                "; the autopilot said nothing (a pilot's or GCS's mode change?)"
            )?,
        }
        for m in &self.then {
            write!(f, " → {m}")?;
        }
        match (self.watched, self.disarmed_at) {
            (false, _) => Ok(()),
            (true, Some(t)) => write!(f, "; disarmed at {t:.1} s"),
            (true, None) => write!(f, "; still armed when the watch ended"),
        }
    }
}

impl std::fmt::Display for Outcome {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Outcome::Completed => write!(f, "Completed"),
            Outcome::CompletedDegraded(w) => write!(f, "Completed (degraded: {w})"),
            Outcome::Unstable(w) => {
                write!(
                    f,
                    "Unstable (the stability guard held the vehicle {w}; exit {EXIT_UNSTABLE})"
                )
            }
            Outcome::Interrupted(a) => write!(f, "Interrupted({a:?})"),
            Outcome::HandedOver(h) => {
                write!(
                    f,
                    "HandedOver (to the autopilot, exit {EXIT_HANDED_OVER}): {h}"
                )
            }
            Outcome::Failed => write!(f, "Failed"),
        }
    }
}

/// Peak resident set size of this process (kB), from /proc/self/status VmHWM.
pub fn peak_rss_kb() -> Option<u64> {
    let s = std::fs::read_to_string("/proc/self/status").ok()?;
    s.lines()
        .find(|l| l.starts_with("VmHWM:"))?
        .split_whitespace()
        .nth(1)?
        .parse()
        .ok()
}

fn t(v: Option<f64>) -> String {
    v.map_or("-".into(), |s| format!("{s:.2} s"))
}

impl Summary {
    /// Print the flight summary (stdout).
    pub fn print(&self) {
        let s = self;
        let m = &s.metrics;
        let tl = &s.timeline;
        println!("== adp-bridge flight summary ==");
        println!("outcome: {}", s.outcome);
        if m.track_steps == 0 {
            println!("tracking (after the climb): no tracking step flown");
        } else {
            println!(
                "tracking (after the climb): RMS position error {:.3} m, max {:.3} m over {} steps",
                m.rms(),
                m.max_err,
                m.track_steps
            );
        }
        println!(
            "value integral ∫(eᵀQe + u_eᵀRu_e)dt: {:.3}",
            m.value_integral
        );
        println!(
            "steps: {} (tilt-limited {}, thrust-limited {}, held {}), max ‖Ŵ‖ {:.4} ({} clamps)",
            m.steps,
            m.tilt_limited,
            m.thrust_limited,
            m.held_steps,
            m.max_weight_norm,
            m.weight_clamps
        );
        println!(
            "timeline (wall): heartbeat {}, rates {}, offboard {} (attempts {}), armed {}, end commanded {}, landed {}, disarmed {}",
            t(tl.heartbeat),
            t(tl.rates),
            t(tl.offboard),
            tl.offboard_attempts,
            t(tl.armed),
            t(tl.end_commanded),
            t(tl.landed),
            t(tl.disarmed)
        );
        match &s.link_delay {
            Some(d) => println!(
                "link delay (TIMESYNC): round trip median {:.1} ms (min {:.1}, max {:.1}) over {} answers, one way ≈ {:.1} ms; delay compensation: {}",
                d.rtt_median_s * 1e3,
                d.rtt_min_s * 1e3,
                d.rtt_max_s * 1e3,
                d.samples,
                d.one_way_s() * 1e3,
                s.compensation
            ),
            None => println!(
                "link delay (TIMESYNC): no answer from the vehicle; delay compensation: {}",
                s.compensation
            ),
        }
        for (i, r) in m.resets.iter().enumerate() {
            println!("estimator reset {} (wall s since start): {r}", i + 1);
        }
        println!("estimator resets: {}", m.resets.len());
        for (i, g) in tl.gaps.iter().enumerate() {
            println!("telemetry gap {} (wall s since start): {g}", i + 1);
        }
        if !tl.gaps.is_empty() {
            println!("resumed flights: {}", tl.resumes);
        }
        for g in &tl.guard {
            println!("stability guard: {g}");
        }
        println!(
            "positions skipped (a newer one was already there): {}; queues full: {} events, {} outgoing messages dropped",
            m.skipped_positions, s.link.events_dropped, s.link.tx_dropped
        );
        println!("{}", s.telemetry.line());
        println!(
            "observer told the measured attitude on {} of {} steps (the command on {}: observer_fallback_steps)",
            m.steps.saturating_sub(m.observer_fallback_steps),
            m.steps,
            m.observer_fallback_steps
        );
        println!("{}", s.answers.line());
        let source = match s.landed_source {
            crate::link::health::LandedSource::None => "not reported",
            crate::link::health::LandedSource::ExtendedSysState => "EXTENDED_SYS_STATE",
            crate::link::health::LandedSource::Heartbeat => "HEARTBEAT.system_status",
        };
        println!(
            "at the end: armed {}, landed {:?} (from {source}); flight-log rows {}",
            s.armed_at_end, s.landed_at_end, s.log_rows
        );
        if let Some(kb) = peak_rss_kb() {
            println!("peak RSS (VmHWM): {:.1} MB", kb as f64 / 1024.0);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_outcome_has_its_exit_status_and_says_what_happened() {
        let guard_hold = Outcome::Unstable("at plan 2.00 s: 2.1 s at the tilt limit".into());
        assert_eq!(Outcome::Completed.exit_code(), 0);
        assert_eq!(Outcome::CompletedDegraded("u_e off".into()).exit_code(), 0);
        assert_eq!(Outcome::Interrupted(EndAction::Land).exit_code(), 0);
        assert_eq!(Outcome::Failed.exit_code(), 1);
        assert_eq!(guard_hold.exit_code(), EXIT_UNSTABLE);
        assert_ne!(EXIT_UNSTABLE, EXIT_HANDED_OVER);
        let shown = guard_hold.to_string();
        assert!(
            shown.starts_with("Unstable (the stability guard held"),
            "{shown}"
        );
        assert!(shown.ends_with("exit 4)"), "{shown}");
        assert_eq!(
            Outcome::CompletedDegraded("u_e off".into()).to_string(),
            "Completed (degraded: u_e off)"
        );
    }

    #[tokio::test]
    async fn a_flood_of_acks_cannot_crowd_out_the_daemons_own_events() {
        let cfg = Config::try_from(super::super::RawConfig::default()).unwrap();
        let sock = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
        let conn = crate::transport::connect_udp_socket(sock).await.unwrap();
        let (events, mut rx) = mpsc::channel(EVENTS_CAP);
        let (outgoing, _out_rx) = mpsc::channel(OUTGOING_CAP);
        let shared = Shared {
            stale_limit_us: AtomicU64::new(200_000),
            plan_t_bits: AtomicU64::new(0),
            delay: std::sync::Mutex::new(crate::link::latency::LinkDelay::new(1.0)),
            cfg,
            conn: Arc::new(conn),
            token: CancellationToken::new(),
            target: AtomicU8::new(1),
            vehicle: watch::Sender::new(VehicleView::default()),
            pos: watch::Sender::new(None),
            mode: watch::Sender::new(ControlMode::Off),
            events,
            outgoing,
            stats: Stats::default(),
            start: Instant::now(),
        };
        let ack = || Event::Ack {
            command: mavlink::dialects::common::MavCmd::MAV_CMD_NAV_LAND,
            result: mavlink::dialects::common::MavResult::MAV_RESULT_ACCEPTED,
        };
        for _ in 0..5000 {
            shared.event(ack());
        }
        shared.event(Event::HeartbeatLost);
        let dropped = shared.stats.events_dropped.load(Ordering::Relaxed);
        assert_eq!(dropped, 5000 - (EVENTS_CAP - EVENTS_RESERVED) as u64);
        let mut acks = 0;
        let mut lost = false;
        while let Ok(ev) = rx.try_recv() {
            match ev {
                Event::Ack { .. } => acks += 1,
                Event::HeartbeatLost => lost = true,
                e => panic!("{e:?}"),
            }
        }
        assert_eq!(acks, EVENTS_CAP - EVENTS_RESERVED);
        assert!(lost, "the daemon's own event got through");
        // The outgoing queue drops and counts too.
        for _ in 0..OUTGOING_CAP + 10 {
            shared.send(crate::link::messages::heartbeat());
        }
        assert_eq!(shared.stats.tx_dropped.load(Ordering::Relaxed), 10);
    }
}
