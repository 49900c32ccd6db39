//! `adp-bridge serve`: the bridge as a service, started at boot long before the autopilot is
//! ready (issue 22, item 4).
//!
//! - The link is opened with backoff (0.5 s doubling to 8 s) **without a deadline** (a USB
//!   adapter may enumerate late), then the autopilot is waited for without a timeout, saying so
//!   every 30 s. While idle the bridge heartbeats (1 Hz, compid 191) and asks for nothing: no
//!   rates, no setpoints, never a command to the autopilot.
//! - A heartbeat loss while idle (the autopilot rebooting) is waited out the same way; a link
//!   that dies is opened again.
//! - `mission.start = "on_command"` (default): the mission is flown only on a trigger —
//!   SIGUSR1, or COMMAND_LONG MAV_CMD_MISSION_START addressed to the bridge itself (its sysid,
//!   compid 191; a broadcast is the autopilot's business). The command is answered with
//!   COMMAND_ACK: ACCEPTED, TEMPORARILY_REJECTED (the autopilot not heard, the vehicle armed by
//!   someone else, a mission in flight: retrying later works) or DENIED (param1/param2, the
//!   first/last mission item, not 0: the bridge flies its one configured mission). `"at_boot"`:
//!   the mission is flown once, the first time the autopilot is heard, then as `on_command`.
//! - A mission is the flight path of `adp-bridge fly` ([`super::run`]) on the same connection;
//!   after it (completed, failed or handed over: logged with its summary) the service is idle
//!   again. With `critic_in` and `critic_out` naming one file, each mission's IRL critic starts
//!   from what the last one saved ([`super::critic_file`]).
//! - Stopping (SIGTERM, Ctrl-C) while idle ends it at once; in flight `mission.on_shutdown`
//!   is commanded first, as `fly` does.

use std::sync::Arc;
use std::time::Duration;

use anyhow::{Result, bail};
use mavlink::dialects::common::{COMMAND_ACK_DATA, MavCmd, MavMessage, MavResult};
use tokio::sync::mpsc;
use tokio::time::Instant;
use tokio_util::sync::CancellationToken;
use tokio_util::task::TaskTracker;

use super::config::{Config, StartMode};
use super::state::{Event, OwnCommand, Shared, VehicleView};
use super::summary::{Outcome, Summary};
use super::{control_loop, rx, tx, watchdog};
use crate::link::messages;
use crate::transport::Conn;

/// Where the config is read from when neither `--config` nor `$ADP_BRIDGE_CONFIG` says.
pub const DEFAULT_CONFIG: &str = "/etc/adp-bridge/bridge.toml";

/// The environment variable naming the config file (the systemd unit sets it).
pub const CONFIG_ENV: &str = "ADP_BRIDGE_CONFIG";

/// Exit status of `adp-bridge serve` for a config it cannot run on (the unit's
/// `RestartPreventExitStatus`: restarting would not help).
pub const EXIT_BAD_CONFIG: u8 = 2;

/// How often the idle service says it is still waiting for the autopilot (wall time: there is
/// no vehicle clock before the autopilot is heard).
const WAITING_EVERY: Duration = Duration::from_secs(30);

/// A config `serve` refuses (exit [`EXIT_BAD_CONFIG`]).
#[derive(Debug, thiserror::Error)]
#[error("{0:#}")]
pub struct BadConfig(pub anyhow::Error);

/// What started a mission.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Trigger {
    /// `mission.start = "at_boot"`: the autopilot was heard for the first time.
    Boot,
    /// SIGUSR1.
    Signal,
    /// COMMAND_LONG MAV_CMD_MISSION_START from this system / component.
    Command {
        /// Sender's system id.
        sysid: u8,
        /// Sender's component id.
        compid: u8,
    },
}

impl std::fmt::Display for Trigger {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Trigger::Boot => write!(f, "mission.start = at_boot"),
            Trigger::Signal => write!(f, "SIGUSR1"),
            Trigger::Command { sysid, compid } => {
                write!(f, "MAV_CMD_MISSION_START from {sysid}/{compid}")
            }
        }
    }
}

/// One mission the service flew.
#[derive(Clone, Debug)]
pub struct MissionRecord {
    /// What started it.
    pub trigger: Trigger,
    /// How it ended.
    pub outcome: Outcome,
    /// Why it failed, if it did.
    pub error: Option<String>,
    /// RMS position error over the tracked part (m); 0 when nothing was tracked.
    pub rms_m: f64,
    /// Steps at the tilt limit.
    pub tilt_limited: u64,
}

/// What the service did, when it stops.
#[derive(Clone, Debug, Default)]
pub struct ServeReport {
    /// The missions flown, in order.
    pub missions: Vec<MissionRecord>,
    /// COMMAND_ACKs sent to MAV_CMD_MISSION_START, by result (accepted, temporarily rejected,
    /// denied) and to other commands (unsupported).
    pub acks: AckCounts,
    /// Triggers (SIGUSR1 included) refused.
    pub refused: u32,
}

/// COMMAND_ACKs the service sent, by result.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct AckCounts {
    /// ACCEPTED.
    pub accepted: u32,
    /// TEMPORARILY_REJECTED.
    pub temporarily_rejected: u32,
    /// DENIED.
    pub denied: u32,
    /// UNSUPPORTED (a command other than MISSION_START).
    pub unsupported: u32,
}

impl AckCounts {
    fn count(&mut self, r: MavResult) {
        match r {
            MavResult::MAV_RESULT_ACCEPTED => self.accepted += 1,
            MavResult::MAV_RESULT_TEMPORARILY_REJECTED => self.temporarily_rejected += 1,
            MavResult::MAV_RESULT_DENIED => self.denied += 1,
            _ => self.unsupported += 1,
        }
    }
}

/// How an idle spell ended.
enum IdleEnd {
    Stopped,
    LinkDied(String),
    Trigger(Trigger),
}

/// How serving one connection ended.
enum ConnEnd {
    Stopped,
    LinkDied(String),
}

/// The service: a checked config, the SIGUSR1 triggers (one `()` each) and the stop token.
pub struct Service {
    cfg: Config,
    signals: mpsc::Receiver<()>,
    stop: CancellationToken,
    /// `at_boot` and not flown yet.
    boot_pending: bool,
    report: ServeReport,
}

impl Service {
    /// A service on `cfg` (its link budget must fit: else [`BadConfig`]).
    pub fn new(cfg: Config, signals: mpsc::Receiver<()>, stop: CancellationToken) -> Result<Self> {
        if let Err(e) = cfg.link_plan() {
            return Err(BadConfig(anyhow::Error::new(e)).into());
        }
        Ok(Service {
            boot_pending: cfg.mission.start == StartMode::AtBoot,
            cfg,
            signals,
            stop,
            report: ServeReport::default(),
        })
    }

    /// Serve until stopped: open the link (no deadline), serve it, open it again when it dies.
    pub async fn run(mut self) -> Result<ServeReport> {
        loop {
            let Some(mut conn) = self.open().await else {
                return Ok(self.report);
            };
            super::run::setup_signing(&self.cfg, &mut conn);
            match self.serve_conn(Arc::new(conn)).await? {
                ConnEnd::Stopped => return Ok(self.report),
                ConnEnd::LinkDied(e) => tracing::warn!("link died: {e}; opening it again"),
            }
        }
    }

    /// Serve on `conn` until stopped (tests and callers that bind their socket first); a link
    /// that dies ends it with an error.
    pub async fn run_on(mut self, mut conn: Conn) -> Result<ServeReport> {
        super::run::setup_signing(&self.cfg, &mut conn);
        match self.serve_conn(Arc::new(conn)).await? {
            ConnEnd::Stopped => Ok(self.report),
            ConnEnd::LinkDied(e) => bail!("link died: {e}"),
        }
    }

    /// Open the link, retrying with backoff until it opens or the service is stopped (`None`).
    async fn open(&self) -> Option<Conn> {
        let mut wait = Duration::from_millis(500);
        loop {
            tokio::select! {
                () = self.stop.cancelled() => return None,
                r = crate::transport::connect(&self.cfg.connect) => match r {
                    Ok(c) => {
                        tracing::info!(connect = %self.cfg.connect, "link open");
                        return Some(c);
                    }
                    Err(e) => tracing::warn!(
                        "{e}; retrying in {:.1} s (serve: no timeout)",
                        wait.as_secs_f64()
                    ),
                },
            }
            tokio::select! {
                () = self.stop.cancelled() => return None,
                () = tokio::time::sleep(wait) => {}
            }
            wait = (wait * 2).min(Duration::from_secs(8));
        }
    }

    /// Idle, fly on a trigger, idle again, until stopped or the link dies.
    async fn serve_conn(&mut self, conn: Arc<Conn>) -> Result<ConnEnd> {
        loop {
            match self.idle(&conn).await? {
                IdleEnd::Stopped => return Ok(ConnEnd::Stopped),
                IdleEnd::LinkDied(e) => return Ok(ConnEnd::LinkDied(e)),
                IdleEnd::Trigger(t) => self.mission(&conn, t).await,
            }
            if self.stop.is_cancelled() {
                return Ok(ConnEnd::Stopped);
            }
        }
    }

    /// The idle link's tasks (receive, send, heartbeat, watchdog: no rates asked, no
    /// setpoints, no TIMESYNC) until a trigger, a stop or a dead link.
    async fn idle(&mut self, conn: &Arc<Conn>) -> Result<IdleEnd> {
        let (events_tx, mut events) = mpsc::channel(super::state::EVENTS_CAP);
        let (out_tx, out_rx) = mpsc::channel(super::state::OUTGOING_CAP);
        let (cmd_tx, mut cmds) = mpsc::channel(16);
        let budget = self.cfg.link_plan()?;
        let mut shared = Shared::new(self.cfg.clone(), budget, conn.clone(), events_tx, out_tx);
        shared.own_commands = Some(cmd_tx);
        let shared = Arc::new(shared);
        let tracker = TaskTracker::new();
        tracker.spawn(rx::run(shared.clone()));
        tracker.spawn(tx::run(shared.clone(), out_rx));
        tracker.spawn(tx::heartbeat(shared.clone()));
        tracker.spawn(watchdog::run(shared.clone()));
        tracker.close();
        let end = self.idle_loop(&shared, &mut events, &mut cmds).await;
        shared.token.cancel();
        if tokio::time::timeout(Duration::from_secs(3), tracker.wait())
            .await
            .is_err()
        {
            tracing::warn!("some idle tasks did not stop within 3 s");
        }
        end
    }

    async fn idle_loop(
        &mut self,
        shared: &Arc<Shared>,
        events: &mut mpsc::Receiver<Event>,
        cmds: &mut mpsc::Receiver<OwnCommand>,
    ) -> Result<IdleEnd> {
        let mut vehicle = shared.vehicle.subscribe();
        let mut waiting = Waiting::new(&self.cfg);
        loop {
            tokio::select! {
                () = self.stop.cancelled() => return Ok(IdleEnd::Stopped),
                () = tokio::time::sleep_until(waiting.next_report) => waiting.report(&self.cfg),
                r = vehicle.changed() => {
                    if r.is_err() {
                        return Ok(IdleEnd::LinkDied("vehicle channel closed".into()));
                    }
                    let v = *vehicle.borrow_and_update();
                    if !waiting.heard && heard(&self.cfg, shared, &v) {
                        waiting.heard = true;
                        if let Some(t) = self.on_heard(&v) {
                            return Ok(IdleEnd::Trigger(t));
                        }
                    }
                }
                ev = events.recv() => match ev {
                    None => return Ok(IdleEnd::LinkDied("event channel closed".into())),
                    Some(Event::LinkFailed(e)) => return Ok(IdleEnd::LinkDied(e)),
                    Some(Event::Ambiguous(all)) => bail!(
                        "several autopilots on the link: {}; set target_sysid to the one to fly",
                        all.iter().map(|h| h.to_string()).collect::<Vec<_>>().join(", ")
                    ),
                    Some(Event::HeartbeatLost) => waiting.lost(&self.cfg, "autopilot gone (rebooting?)"),
                    Some(Event::LinkDown(e)) => waiting.lost(&self.cfg, &format!("link lost ({e})")),
                    Some(_) => {}
                },
                Some(c) = cmds.recv() => {
                    let refusal = self.refusal(shared, waiting.heard);
                    if let Some(t) = self.on_command(&shared.conn, &c, refusal).await {
                        return Ok(IdleEnd::Trigger(t));
                    }
                }
                Some(()) = self.signals.recv() => match self.refusal(shared, waiting.heard) {
                    None => return Ok(IdleEnd::Trigger(Trigger::Signal)),
                    Some((_, why)) => {
                        self.report.refused += 1;
                        tracing::warn!("SIGUSR1: not starting the mission: {why}");
                    }
                },
            }
        }
    }

    /// The autopilot was heard (first time, or back): start at boot, or say the service idles.
    fn on_heard(&mut self, v: &VehicleView) -> Option<Trigger> {
        tracing::info!(
            autopilot = ?v.autopilot,
            custom_mode = v.custom_mode,
            armed = v.armed,
            "autopilot heard"
        );
        if self.boot_pending {
            self.boot_pending = false;
            return Some(Trigger::Boot);
        }
        tracing::info!(
            "idle: waiting for the trigger (mission.start = on_command): SIGUSR1, or \
             MAV_CMD_MISSION_START to compid {}",
            messages::OUR_COMPID
        );
        None
    }

    /// Why a trigger cannot start a mission now (the ACK's result and the reason), if it
    /// cannot.
    fn refusal(&self, shared: &Shared, heard: bool) -> Option<(MavResult, String)> {
        let busy = MavResult::MAV_RESULT_TEMPORARILY_REJECTED;
        if !heard {
            return Some((
                busy,
                format!("the autopilot is not heard on {}", self.cfg.connect),
            ));
        }
        if shared.vehicle.borrow().armed && !self.cfg.mission.takeover_armed {
            return Some((
                busy,
                "the vehicle is armed (mission.takeover_armed = false)".into(),
            ));
        }
        None
    }

    /// Answer a command addressed to the bridge; `Some` if it starts a mission. `refusal`:
    /// why a mission cannot start now.
    async fn on_command(
        &mut self,
        conn: &Conn,
        c: &OwnCommand,
        refusal: Option<(MavResult, String)>,
    ) -> Option<Trigger> {
        let from = format!("{}/{}", c.from_sysid, c.from_compid);
        let (result, why) = if c.cmd.command != MavCmd::MAV_CMD_MISSION_START {
            (
                MavResult::MAV_RESULT_UNSUPPORTED,
                Some("the bridge answers only MAV_CMD_MISSION_START".to_string()),
            )
        } else if !item_unset(c.cmd.param1) || !item_unset(c.cmd.param2) {
            (
                MavResult::MAV_RESULT_DENIED,
                Some(format!(
                    "first/last item {}/{}: the bridge flies its one configured mission \
                     (mission.trajectory); send 0, 0",
                    c.cmd.param1, c.cmd.param2
                )),
            )
        } else {
            match refusal {
                Some((r, why)) => (r, Some(why)),
                None => (MavResult::MAV_RESULT_ACCEPTED, None),
            }
        };
        self.ack(conn, c, result).await;
        match why {
            None => {
                tracing::info!(?result, "{:?} from {from}", c.cmd.command);
                Some(Trigger::Command {
                    sysid: c.from_sysid,
                    compid: c.from_compid,
                })
            }
            Some(why) => {
                self.report.refused += 1;
                tracing::warn!(?result, "{:?} from {from}: {why}", c.cmd.command);
                None
            }
        }
    }

    /// COMMAND_ACK to the sender of `c`, from the bridge.
    async fn ack(&mut self, conn: &Conn, c: &OwnCommand, result: MavResult) {
        self.report.acks.count(result);
        let msg = MavMessage::COMMAND_ACK(COMMAND_ACK_DATA {
            command: c.cmd.command,
            result,
            progress: 0,
            result_param2: 0,
            target_system: c.from_sysid,
            target_component: c.from_compid,
        });
        if let Err(e) = conn
            .send(&messages::header(c.cmd.target_system), &msg)
            .await
        {
            tracing::warn!("sending the COMMAND_ACK: {e}");
        }
    }

    /// Fly the configured mission (the flight path of `fly`) on `conn`, answering triggers
    /// meanwhile (refused: a mission is in flight); logged with its summary.
    async fn mission(&mut self, conn: &Arc<Conn>, trigger: Trigger) {
        tracing::info!(%trigger, trajectory = %self.cfg.mission.trajectory, "mission starting");
        let (cmd_tx, mut cmds) = mpsc::channel(16);
        let stop = self.stop.clone();
        let run = super::run::run_shared(
            self.cfg.clone(),
            conn.clone(),
            Some(cmd_tx),
            async move { stop.cancelled().await },
            control_loop::run,
        );
        tokio::pin!(run);
        let busy = || {
            Some((
                MavResult::MAV_RESULT_TEMPORARILY_REJECTED,
                "a mission is in flight".to_string(),
            ))
        };
        let result = loop {
            tokio::select! {
                r = &mut run => break r,
                Some(c) = cmds.recv() => {
                    self.on_command(conn, &c, busy()).await;
                }
                Some(()) = self.signals.recv() => {
                    self.report.refused += 1;
                    tracing::warn!("SIGUSR1 ignored: a mission is in flight");
                }
            }
        };
        let record = |s: Option<&Summary>, error: Option<String>| MissionRecord {
            trigger,
            outcome: s.map_or(Outcome::Failed, |s| s.outcome.clone()),
            error,
            rms_m: s.map_or(0.0, |s| s.metrics.rms()),
            tilt_limited: s.map_or(0, |s| s.metrics.tilt_limited),
        };
        let record = match result {
            Ok(summary) => {
                summary.print();
                self.carry_critic(&summary).await;
                record(Some(&summary), None)
            }
            Err(e) => {
                let s = super::FlightFailed::summary_of(&e);
                if let Some(s) = s {
                    s.print();
                    self.carry_critic(s).await;
                }
                record(s, Some(format!("{e:#}")))
            }
        };
        // One event with the figures, for the journal (the summary above is text).
        let (outcome, rms_m, tilt) = (&record.outcome, record.rms_m, record.tilt_limited);
        match &record.error {
            None => tracing::info!(
                %outcome, rms_m, tilt_limited = tilt, %trigger,
                "mission ended; idle again"
            ),
            Some(e) => tracing::error!(
                %outcome, rms_m, tilt_limited = tilt, %trigger,
                "mission failed: {e}; idle again"
            ),
        }
        self.report.missions.push(record);
    }

    /// `critic_in` and `critic_out` naming one file, and the mission `s` saved its critic
    /// there: the next mission starts from it (read back and checked as at start), as a second
    /// `adp-bridge fly` would. Else every mission loads what was read at start.
    async fn carry_critic(&mut self, s: &Summary) {
        let (Some(out), Some(loaded)) = (&self.cfg.critic_out, &self.cfg.critic_in) else {
            return;
        };
        let same = |a: &std::path::Path, b: &std::path::Path| {
            a == b
                || matches!(
                    (std::fs::canonicalize(a), std::fs::canonicalize(b)),
                    (Ok(x), Ok(y)) if x == y
                )
        };
        if s.critic.save != super::critic_file::Save::Written || !same(out, &loaded.path) {
            return;
        }
        let (path, controller) = (out.clone(), self.cfg.controller.clone());
        let read =
            tokio::task::spawn_blocking(move || super::critic_file::read(&path, &controller)).await;
        match read {
            Ok(Ok(l)) => {
                tracing::info!(file = %l.path.display(), "the next mission starts the critic from this one's");
                self.cfg.critic_in = Some(l);
            }
            Ok(Err(e)) => tracing::warn!(
                "{e:#}: the next mission starts the critic from the snapshot read at start"
            ),
            Err(e) => tracing::warn!(
                "reading the critic snapshot back failed ({e}): the next mission starts the \
                 critic from the snapshot read at start"
            ),
        }
    }
}

/// MISSION_START's first/last item left to the receiver (0, or NaN from senders that fill
/// unused parameters with it).
fn item_unset(p: f32) -> bool {
    p == 0.0 || p.is_nan()
}

/// The target autopilot is locked onto and its heartbeat fresh.
fn heard(cfg: &Config, shared: &Shared, v: &VehicleView) -> bool {
    let hb_timeout = cfg.wall(cfg.link.heartbeat_timeout_ms / 1000.0);
    shared.target().is_some() && v.last_heartbeat.is_some_and(|h| h.elapsed() < hb_timeout)
}

/// The idle service's wait for the autopilot: heard or not, since when, the next progress
/// line.
struct Waiting {
    heard: bool,
    since: Instant,
    next_report: Instant,
}

impl Waiting {
    fn new(cfg: &Config) -> Self {
        tracing::info!(
            "waiting for the autopilot on {} (no timeout; heartbeating as compid {})",
            cfg.connect,
            messages::OUR_COMPID
        );
        let now = Instant::now();
        Waiting {
            heard: false,
            since: now,
            next_report: now + WAITING_EVERY,
        }
    }

    /// Heard no more: wait again.
    fn lost(&mut self, cfg: &Config, what: &str) {
        tracing::warn!(
            "{what}: waiting for the autopilot on {} again (no timeout)",
            cfg.connect
        );
        self.heard = false;
        self.since = Instant::now();
        self.next_report = self.since + WAITING_EVERY;
    }

    /// The progress line, while not heard.
    fn report(&mut self, cfg: &Config) {
        self.next_report = Instant::now() + WAITING_EVERY;
        if !self.heard {
            let secs = self.since.elapsed().as_secs_f64();
            tracing::info!(
                "waiting for the autopilot on {} (no timeout): {secs:.0} s",
                cfg.connect
            );
        }
    }
}
