//! What the daemon's tasks share: the vehicle as seen, the latest position, the control mode,
//! events for the supervisor, link counters, and the run's metrics, timeline and summary.

use std::sync::Arc;
use std::sync::atomic::{AtomicU8, AtomicU64, Ordering};
use tokio::time::Instant;

use tokio::sync::{mpsc, watch};
use tokio_util::sync::CancellationToken;

use super::config::Config;
use super::mission;

use crate::control::MeasuredState;
use crate::link::health::Health;
use crate::link::messages;
use crate::link::messages::{Attitude, Landed};
use crate::offline::flightlog::Phase;
use crate::transport::Conn;
use mavlink::dialects::common::{MavAutopilot, MavMessage, MavParamType};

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
    /// the autopilot is heard again; in flight, the telemetry gap that follows is ridden through.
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
    /// The autopilot's answers to another client (a GCS's COMMAND_ACKs behind a router),
    /// ignored: they must not answer the bridge's own commands.
    pub rx_for_others: AtomicU64,
    /// Positions older than the newest (reordered by the link), dropped.
    pub rx_late: AtomicU64,
    /// Times the flight's streams were asked for again in flight ([`Shared::reassert_rates`]).
    pub tx_reasserts: AtomicU64,
    /// SET_ATTITUDE_TARGETs sent.
    pub tx_setpoints: AtomicU64,
    /// Other messages sent.
    pub tx_other: AtomicU64,
    /// Events dropped because the supervisor's queue was full (ACKs and parameters first).
    pub events_dropped: AtomicU64,
    /// Outgoing messages dropped because the send queue was full.
    pub tx_dropped: AtomicU64,
    /// Sends the transport refused (a dead link being reopened fails every one).
    pub tx_failed: AtomicU64,
    /// The last send failed ([`Shared::note_send`]: a failure is said once per streak).
    pub tx_failing: std::sync::atomic::AtomicBool,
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
    /// Configuration (`link.telemetry_rate_hz` as the link budget chose it).
    pub cfg: Config,
    /// The link budget: the rates chosen to fit the link (`link::budget`).
    pub budget: crate::link::budget::Plan,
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
    /// What asks for the flight's streams again (set once they are measured before OFFBOARD;
    /// empty before): sent by the supervisor on a rate drop and by the watchdog on an overdue
    /// position ([`Shared::reassert_rates`]).
    pub reassert: std::sync::Mutex<Vec<mavlink::dialects::common::MavMessage>>,
    /// The position period measured before OFFBOARD (µs of vehicle time; 0: not yet).
    pub position_period_us: AtomicU64,
    /// Where COMMAND_LONGs addressed to the bridge itself go (`adp-bridge serve`: its
    /// triggers, `app::service`); `None` (`fly`): they are ignored like any other system's.
    pub own_commands: Option<mpsc::Sender<OwnCommand>>,
}

/// A COMMAND_LONG addressed to the bridge itself (our sysid and compid 191, exactly: a
/// broadcast is the autopilot's business), and who sent it.
#[derive(Clone, Debug)]
pub struct OwnCommand {
    /// The sender's system id.
    pub from_sysid: u8,
    /// The sender's component id.
    pub from_compid: u8,
    /// The command.
    pub cmd: mavlink::dialects::common::COMMAND_LONG_DATA,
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
            rx_for_others: l(&self.rx_for_others),
            rx_late: l(&self.rx_late),
            tx_reasserts: l(&self.tx_reasserts),
            tx_setpoints: l(&self.tx_setpoints),
            tx_other: l(&self.tx_other),
            events_dropped: l(&self.events_dropped),
            tx_dropped: l(&self.tx_dropped),
            tx_failed: l(&self.tx_failed),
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
    /// See [`Stats::rx_for_others`].
    pub rx_for_others: u64,
    /// See [`Stats::rx_late`].
    pub rx_late: u64,
    /// See [`Stats::tx_reasserts`].
    pub tx_reasserts: u64,
    /// SET_ATTITUDE_TARGETs sent.
    pub tx_setpoints: u64,
    /// Other messages sent.
    pub tx_other: u64,
    /// See [`Stats::events_dropped`].
    pub events_dropped: u64,
    /// See [`Stats::tx_dropped`].
    pub tx_dropped: u64,
    /// See [`Stats::tx_failed`].
    pub tx_failed: u64,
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
    /// What the tasks share, fresh: the vehicle unheard, the stream off, the stale-telemetry
    /// limit the configured one.
    pub fn new(
        cfg: Config,
        budget: crate::link::budget::Plan,
        conn: impl Into<Arc<Conn>>,
        events: mpsc::Sender<Event>,
        outgoing: mpsc::Sender<mavlink::dialects::common::MavMessage>,
    ) -> Self {
        let stale_us = cfg.wall(cfg.link.stale_telemetry_ms / 1000.0).as_micros() as u64;
        Shared {
            stale_limit_us: AtomicU64::new(stale_us),
            plan_t_bits: AtomicU64::new(0),
            delay: std::sync::Mutex::new(crate::link::latency::LinkDelay::new(cfg.time_scale)),
            reassert: std::sync::Mutex::new(Vec::new()),
            position_period_us: AtomicU64::new(0),
            cfg,
            budget,
            conn: conn.into(),
            own_commands: None,
            token: CancellationToken::new(),
            target: AtomicU8::new(0),
            vehicle: watch::Sender::new(VehicleView::default()),
            pos: watch::Sender::new(None),
            mode: watch::Sender::new(ControlMode::Off),
            events,
            outgoing,
            stats: Stats::default(),
            start: Instant::now(),
        }
    }

    /// Target sysid, if locked.
    pub fn target(&self) -> Option<u8> {
        match self.target.load(Ordering::Relaxed) {
            0 => None,
            t => Some(t),
        }
    }
    /// Our header.
    pub fn header(&self) -> mavlink::MavHeader {
        messages::header(self.our_sysid())
    }
    /// Ask for the flight's streams again ([`Shared::reassert`]), counted; `false` if there is
    /// nothing to ask yet.
    pub fn reassert_rates(&self) -> bool {
        let msgs = self
            .reassert
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .clone();
        if msgs.is_empty() {
            return false;
        }
        for m in msgs {
            self.send(m);
        }
        self.stats.tx_reasserts.fetch_add(1, Ordering::Relaxed);
        true
    }

    /// The system id the bridge speaks as: `link.our_sysid`, else the autopilot's own.
    pub fn our_sysid(&self) -> u8 {
        self.cfg.link.our_sysid.or(self.target()).unwrap_or(1)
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
    /// A send's outcome (`what`: the message). Failures are counted; the first of a streak is
    /// said, and so is its end: a dead link being reopened (`link.reconnect`) fails every send
    /// until it is back, which would otherwise be a warning per heartbeat and TIMESYNC.
    pub fn note_send<T>(&self, what: &str, r: &std::io::Result<T>) {
        let failing = &self.stats.tx_failing;
        match r {
            Ok(_) if failing.swap(false, Ordering::Relaxed) => {
                tracing::info!(
                    "sending again ({} failed sends so far)",
                    self.stats.tx_failed.load(Ordering::Relaxed)
                );
            }
            Ok(_) => {}
            Err(e) => {
                self.stats.tx_failed.fetch_add(1, Ordering::Relaxed);
                if !failing.swap(true, Ordering::Relaxed) {
                    tracing::warn!(
                        "{what} send failed: {e} (the failures that follow are counted, and \
                         logged at debug, until a send succeeds)"
                    );
                } else {
                    tracing::debug!("{what} send failed: {e}");
                }
            }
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
    /// Hand a COMMAND_LONG addressed to the bridge itself to [`Shared::own_commands`], if it is
    /// one and someone listens (counted as `rx_ignored`: the flight does not act on it).
    /// `false`: not taken, the receive task goes on with it.
    pub fn take_own_command(&self, header: &mavlink::MavHeader, msg: &MavMessage) -> bool {
        let (Some(tap), MavMessage::COMMAND_LONG(c)) = (&self.own_commands, msg) else {
            return false;
        };
        let us = self.header();
        if u32::from(c.target_system) != us.system_id || c.target_component != us.component_id {
            return false;
        }
        self.stats.rx_ignored.fetch_add(1, Ordering::Relaxed);
        let own = OwnCommand {
            from_sysid: u8::try_from(header.system_id).unwrap_or(0),
            from_compid: header.component_id,
            cmd: c.clone(),
        };
        if tap.try_send(own).is_err() {
            tracing::warn!("a command addressed to the bridge was dropped (queue full)");
        }
        true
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

#[cfg(test)]
mod tests {
    use super::*;

    #[tokio::test]
    async fn a_flood_of_acks_cannot_crowd_out_the_daemons_own_events() {
        let cfg = Config::try_from(super::super::RawConfig::default()).unwrap();
        let sock = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
        let conn = crate::transport::connect_udp_socket(sock).await.unwrap();
        let (events, mut rx) = mpsc::channel(EVENTS_CAP);
        let (outgoing, _out_rx) = mpsc::channel(OUTGOING_CAP);
        let budget = cfg.link_plan().unwrap();
        let shared = Shared::new(cfg, budget, conn, events, outgoing);
        shared.target.store(1, Ordering::Relaxed);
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
