//! Supervisor: the mission state machine.
//!
//! wait for the autopilot HEARTBEAT (discovery: [`crate::link::discovery`]) → telemetry rates
//! ([`telemetry`]: SET_MESSAGE_INTERVAL, ArduPilot's stream groups where refused) → parameters
//! ([`params`]: GUID_OPTIONS, hover thrust, tilt limit) → ready to arm ([`readiness`]: EKF,
//! position, pre-arm checks, with progress lines) → setpoint stream ≥ `setpoint_warmup_s`,
//! telemetry rates measured → DO_SET_MODE OFFBOARD, confirmed in HEARTBEAT → arm, confirmed (a
//! refusal quotes the autopilot's reason) → climb + trajectory + end hover → land (wait for
//! touchdown and disarm) or hold. Every refusal or timeout is retried `command_retries` times
//! ([`retry`]: the one retry loop of commands and parameter reads and writes),
//! then the flight ends with an error. In flight ([`inflight`]): a telemetry gap is ridden
//! through (HOLD, then resumed if the telemetry comes back in time); every other way a flight
//! can fail commands the end action.

use std::collections::HashMap;
use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::time::Duration;

use anyhow::{Context, Result, anyhow, bail};
use mavlink::dialects::common::{MavParamType, MavResult};
use tokio::sync::mpsc;
use tokio::time::Instant;

mod params;
mod readiness;
mod retry;
pub mod telemetry;

use super::config::EndAction;
use super::mission::FlyPlan;
use super::state::{ControlMode, Event, PosSample, SafetyTrip, Shared, VehicleView};
use super::summary::{CommandAnswers, Outcome, TelemetryReport, Timeline};
use crate::control::Vec3;
use crate::link::messages::{Command, Landed};
use crate::link::{Mode, Profile};
use crate::offline::flightlog::Phase;

mod inflight;

/// Why a wait ended early: matched by the mission (`interrupt`), never searched for in text.
#[derive(Debug, thiserror::Error)]
pub enum Interrupt {
    /// A safety rule stopped the controller.
    #[error("{0}")]
    Safety(SafetyTrip),
    /// The autopilot's HEARTBEAT stopped.
    #[error("autopilot heartbeat lost")]
    HeartbeatLost,
    /// The transport died and is being reopened (`link.reconnect`): a heartbeat loss, except
    /// in flight, where it is the telemetry gap that follows (ridden through, then resumed).
    #[error("link lost ({0}); reopening it (link.reconnect)")]
    LinkDown(String),
    /// The transport failed.
    #[error("link failed: {0}")]
    LinkFailed(String),
    /// Several autopilots on the link and no `target_sysid`.
    #[error(
        "several autopilots on the link: {}; refusing to choose (set target_sysid to the one to fly)",
        .0.iter().map(|h| h.to_string()).collect::<Vec<_>>().join(", ")
    )]
    Ambiguous(Vec<crate::link::Heard>),
}

/// The [`Interrupt`] that ended `e`, if one did (anywhere in its chain of contexts).
pub fn interrupt(e: &anyhow::Error) -> Option<&Interrupt> {
    e.chain().find_map(|c| c.downcast_ref::<Interrupt>())
}

/// A command that the autopilot refused, or never confirmed, through all its retries.
#[derive(Debug, thiserror::Error)]
pub enum CommandFailed {
    /// Its last answer was a refusal.
    #[error("{what}: refused ({result:?}) after {attempts} attempts")]
    Refused {
        /// What was asked.
        what: String,
        /// The last COMMAND_ACK result.
        result: MavResult,
        /// Attempts made.
        attempts: u32,
    },
    /// Never confirmed (no answer, or no effect seen).
    #[error("{what}: not confirmed after {attempts} attempts")]
    Unconfirmed {
        /// What was asked.
        what: String,
        /// Attempts made.
        attempts: u32,
    },
}

/// The mission state machine (owned by `app::run`).
pub struct Supervisor {
    shared: Arc<Shared>,
    events: mpsc::Receiver<Event>,
    vehicle: tokio::sync::watch::Receiver<VehicleView>,
    /// Latest COMMAND_ACK per command id, and its arrival number.
    acks: HashMap<u32, (MavResult, u64)>,
    ack_seq: u64,
    params: HashMap<String, (f32, MavParamType)>,
    mission_done: bool,
    /// The flight's timeline.
    pub timeline: Timeline,
    armed_by_us: bool,
    /// The plan, built (and checked against the geofence) from the vehicle's position before
    /// OFFBOARD and arming; a taken-over vehicle flies it from before OFFBOARD.
    plan: Option<Arc<FlyPlan>>,
    /// While commanding a safe action, further safety trips are logged, not fatal.
    stopping: bool,
    /// The vehicle's own tilt limit (deg: PX4 MPC_TILTMAX_AIR, ArduPilot ANGLE_MAX), if read.
    vehicle_tilt_deg: Option<f64>,
    /// Full-scale collective thrust (N), from the hover thrust (parameter or config).
    full_scale_n: f64,
    /// The autopilot's recent STATUSTEXTs (quoted when it refuses).
    texts: readiness::StatusTexts,
    /// How the telemetry was asked for and what arrived.
    pub telemetry: TelemetryReport,
    /// Every final COMMAND_ACK from the autopilot, counted by result.
    pub answers: CommandAnswers,
    /// The position stream's rate in flight against the rate measured before OFFBOARD.
    rates: Option<crate::link::ratewatch::RateWatch>,
    /// When the bridge last asked for its rates again (wall).
    last_reassert: Option<Instant>,
}

/// How often the position stream's rate is looked at in flight (s of vehicle time).
const RATE_TICK_S: f64 = 0.5;

enum Wait {
    Met,
    Timeout,
}

impl Supervisor {
    /// New supervisor over `shared`, consuming its events.
    pub fn new(shared: Arc<Shared>, events: mpsc::Receiver<Event>) -> Self {
        let vehicle = shared.vehicle.subscribe();
        let v = &shared.cfg.vehicle;
        let full_scale_n = super::config::max_thrust_from_hover(v, v.hover_thrust);
        Supervisor {
            shared,
            events,
            vehicle,
            acks: HashMap::new(),
            ack_seq: 0,
            params: HashMap::new(),
            mission_done: false,
            timeline: Timeline::default(),
            armed_by_us: false,
            plan: None,
            stopping: false,
            vehicle_tilt_deg: None,
            full_scale_n,
            texts: readiness::StatusTexts::default(),
            telemetry: TelemetryReport::default(),
            answers: CommandAnswers::default(),
            rates: None,
            last_reassert: None,
        }
    }

    fn wall(&self, secs: f64) -> Duration {
        self.shared.cfg.wall(secs)
    }

    fn cmd_timeout(&self) -> Duration {
        self.wall(self.shared.cfg.link.command_timeout_ms / 1000.0)
    }

    fn target(&self) -> u8 {
        self.shared.target().unwrap_or(1)
    }

    fn profile(&self) -> Profile {
        self.shared.cfg.profile
    }

    /// Wait until `pred` holds (checked on every vehicle update and event), `timeout`, or an
    /// interrupting event (`allow` filters which interrupts are fatal here).
    async fn wait<F>(&mut self, timeout: Duration, mut pred: F) -> Result<Wait, Interrupt>
    where
        F: FnMut(&Supervisor) -> bool,
    {
        let deadline = Instant::now() + timeout;
        loop {
            if pred(self) {
                return Ok(Wait::Met);
            }
            tokio::select! {
                ev = self.events.recv() => match ev {
                    Some(ev) => self.handle(ev)?,
                    None => return Err(Interrupt::LinkFailed("event channel closed".into())),
                },
                r = self.vehicle.changed() => {
                    if r.is_err() {
                        return Err(Interrupt::LinkFailed("vehicle channel closed".into()));
                    }
                }
                () = tokio::time::sleep_until(deadline) => {
                    return Ok(if pred(self) { Wait::Met } else { Wait::Timeout });
                }
            }
        }
    }

    /// [`Supervisor::wait`] with a progress line (`what`: N s) every 5 s of vehicle time, so a
    /// long wait is visibly alive.
    async fn wait_reporting<F>(
        &mut self,
        timeout: Duration,
        what: &str,
        pred: F,
    ) -> Result<Wait, Interrupt>
    where
        F: FnMut(&Supervisor) -> bool,
    {
        self.wait_ticking(timeout, what, false, pred).await
    }

    /// [`Supervisor::wait_reporting`] in flight: also the position stream's rate, every
    /// [`RATE_TICK_S`] of vehicle time ([`Supervisor::watch_rates`]).
    async fn wait_flying<F>(
        &mut self,
        timeout: Duration,
        what: &str,
        pred: F,
    ) -> Result<Wait, Interrupt>
    where
        F: FnMut(&Supervisor) -> bool,
    {
        self.wait_ticking(timeout, what, true, pred).await
    }

    /// The loop of [`Self::wait_reporting`] and [`Self::wait_flying`]: the progress line every
    /// 5 s and, with `rates`, the rate watch every [`RATE_TICK_S`].
    async fn wait_ticking<F>(
        &mut self,
        timeout: Duration,
        what: &str,
        rates: bool,
        mut pred: F,
    ) -> Result<Wait, Interrupt>
    where
        F: FnMut(&Supervisor) -> bool,
    {
        let start = Instant::now();
        let deadline = start + timeout;
        let every = self.wall(5.0);
        let tick = if rates { self.wall(RATE_TICK_S) } else { every };
        let mut next_report = start + every;
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            match self.wait(left.min(tick), &mut pred).await? {
                Wait::Met => return Ok(Wait::Met),
                Wait::Timeout if left <= tick => return Ok(Wait::Timeout),
                Wait::Timeout => {
                    if rates {
                        self.watch_rates();
                    }
                    if Instant::now() >= next_report {
                        next_report += every;
                        let secs = start.elapsed().as_secs_f64() * self.shared.cfg.time_scale;
                        tracing::info!("{what}: {secs:.0} s");
                    }
                }
            }
        }
    }

    fn handle(&mut self, ev: Event) -> Result<(), Interrupt> {
        match ev {
            Event::Ack { command, result } => {
                self.ack_seq += 1;
                self.answers.count(result);
                tracing::debug!(?command, ?result, "COMMAND_ACK");
                self.acks.insert(command as u32, (result, self.ack_seq));
                Ok(())
            }
            Event::Param {
                name,
                value,
                param_type,
            } => {
                self.params.insert(name, (value, param_type));
                Ok(())
            }
            Event::Safety(t) if self.stopping => {
                tracing::warn!("while stopping: {t}");
                Ok(())
            }
            Event::Safety(t) => Err(Interrupt::Safety(t)),
            Event::HeartbeatLost => Err(Interrupt::HeartbeatLost),
            Event::HeartbeatBack => Ok(()),
            Event::LinkFailed(e) => Err(Interrupt::LinkFailed(e)),
            // Reconnecting (link.reconnect): the heartbeat-loss rules apply until it is back.
            Event::LinkDown(e) => {
                tracing::warn!("link lost: {e}");
                Err(Interrupt::LinkDown(e))
            }
            Event::Ambiguous(all) => Err(Interrupt::Ambiguous(all)),
            Event::MissionDone => {
                self.mission_done = true;
                Ok(())
            }
            Event::Guard(g) => {
                tracing::warn!("stability guard: {g}");
                self.timeline.guard.push(g);
                Ok(())
            }
            Event::StatusText { severity, text } => {
                self.texts.push(severity, text);
                Ok(())
            }
        }
    }

    fn view(&self) -> VehicleView {
        *self.vehicle.borrow()
    }

    fn in_mode(&self, m: Mode) -> bool {
        self.view().custom_mode == m.custom_mode(self.profile())
    }

    /// The autopilot's final answer (not IN_PROGRESS) to command `id` since ACK number `seq0`.
    fn ack_since(&self, id: u32, seq0: u64) -> Option<MavResult> {
        match self.acks.get(&id) {
            Some((r, seq)) if *seq > seq0 && *r != MavResult::MAV_RESULT_IN_PROGRESS => Some(*r),
            _ => None,
        }
    }

    /// Switch to `mode` and confirm it in HEARTBEAT.custom_mode (PX4 may ACK twice, so the
    /// ACK alone is not trusted); refusals are retried after a back-off. `Ok(attempts)`.
    async fn set_mode_confirmed(&mut self, mode: Mode, what: &str) -> Result<u32> {
        let patience = self.seen_in_heartbeat(true);
        self.command_until(
            what,
            Command::SetMode(mode),
            patience,
            |s, _| s.in_mode(mode),
            |r| r != MavResult::MAV_RESULT_ACCEPTED,
        )
        .await
    }

    /// Arm or disarm, confirmed in HEARTBEAT.base_mode.
    async fn arm_confirmed(&mut self, arm: bool) -> Result<()> {
        let what = if arm { "arming" } else { "disarming" };
        let patience = self.seen_in_heartbeat(true);
        self.command_until(
            what,
            Command::Arm(arm),
            patience,
            |s, _| s.view().armed == arm,
            |r| r != MavResult::MAV_RESULT_ACCEPTED,
        )
        .await
        .map(|_| ())
    }

    async fn wait_heartbeat(&mut self) -> Result<()> {
        let t = self.wall(self.shared.cfg.link.connect_timeout_s);
        let hb_timeout = self.wall(self.shared.cfg.link.heartbeat_timeout_ms / 1000.0);
        let what = format!("waiting for a heartbeat on {}", self.shared.cfg.connect);
        tracing::info!("{what}");
        match self
            .wait_reporting(t, &what, |s| {
                s.view()
                    .last_heartbeat
                    .is_some_and(|h| h.elapsed() < hb_timeout)
            })
            .await
        {
            Ok(Wait::Met) => Ok(()),
            Ok(Wait::Timeout) => bail!(
                "no autopilot HEARTBEAT on {} within {:.0} s",
                self.shared.cfg.connect,
                self.shared.cfg.link.connect_timeout_s
            ),
            Err(Interrupt::HeartbeatLost | Interrupt::LinkDown(_)) => Ok(()), // stale loss notice; checked again later
            Err(i) => bail!("waiting for the autopilot: {i}"),
        }
    }

    /// Everything up to an armed vehicle in OFFBOARD with the controller about to engage.
    async fn preflight(&mut self) -> Result<(), anyhow::Error> {
        let cfg = self.shared.cfg.clone();
        self.wait_heartbeat().await?;
        self.timeline.heartbeat.get_or_insert(self.shared.elapsed());
        let v = self.view();
        tracing::info!(
            sysid = self.target(),
            autopilot = ?v.autopilot,
            custom_mode = v.custom_mode,
            armed = v.armed,
            "autopilot found"
        );
        let takeover = v.armed;
        if takeover && !cfg.mission.takeover_armed {
            bail!(
                "the vehicle is already armed: refusing to take over a flying vehicle \
                 (mission.takeover_armed = true or --takeover to take it over)"
            );
        }
        if takeover {
            tracing::warn!("the vehicle is already armed: taking it over (mission.takeover_armed)");
        }
        // Telemetry rates (with ArduPilot's stream groups where refused).
        self.request_telemetry().await?;
        self.timeline.rates.get_or_insert(self.shared.elapsed());
        self.vehicle_params().await?;
        // Ready to arm: the EKF, a position, the pre-arm checks (visibly, bounded).
        self.wait_ready().await?;
        // Proof of life, then OFFBOARD. An armed vehicle must never get the zero-thrust idle
        // stream (it would apply it the moment OFFBOARD engages): it gets the controller's
        // own setpoints, flying the plan from where it is.
        let plan = Arc::new(self.plan()?);
        self.plan = Some(plan.clone());
        if takeover {
            self.shared.set_mode(ControlMode::Fly(plan));
        } else {
            self.shared.set_mode(ControlMode::Idle);
        }
        let sent0 = self.shared.stats.tx_setpoints.load(Ordering::Relaxed);
        self.warm_up_measuring().await?;
        let sent = self.shared.stats.tx_setpoints.load(Ordering::Relaxed) - sent0;
        // ≥ 10 Hz, within one sample (a 10 Hz position link streams 11 or 12 in 1.2 s).
        let need = ((cfg.link.setpoint_warmup_s * 10.0) as u64).saturating_sub(1);
        if sent < need {
            bail!(
                "setpoint stream too slow before OFFBOARD: {sent} in {:.1} s (need > 10 Hz)",
                cfg.link.setpoint_warmup_s
            );
        }
        let attempts = self
            .set_mode_confirmed(self.profile().offboard(), "OFFBOARD")
            .await?;
        self.timeline.offboard = Some(self.shared.elapsed());
        self.timeline.offboard_attempts = attempts;
        tracing::info!(attempts, "OFFBOARD confirmed");
        if takeover {
            if !self.view().armed {
                bail!("the vehicle disarmed during the takeover: not re-arming it");
            }
            tracing::info!("took over the armed vehicle");
            return Ok(());
        }
        self.arm_quoting_refusal().await?;
        self.armed_by_us = true;
        self.timeline.armed = Some(self.shared.elapsed());
        tracing::info!("armed");
        Ok(())
    }

    /// The setpoint warm-up, measuring the streams over it ([`Self::check_rates`]). A position
    /// stream too slow although the autopilot accepted its rate was lowered by someone else
    /// since it was asked for — a router's or GCS's stream-rate request during the readiness
    /// wait (MAVProxy re-asks ArduPilot for 4 Hz every 15 s by default): said, the streams are
    /// asked for again and measured once more before the bridge refuses.
    async fn warm_up_measuring(&mut self) -> Result<()> {
        let mut asked_again = false;
        loop {
            let p0 = *self.shared.pos.borrow();
            let h0 = self.view().health;
            let warm_start = Instant::now();
            let warm = self.wall(self.shared.cfg.link.setpoint_warmup_s);
            let _ = self
                .wait(warm, |_| false)
                .await
                .context("setpoint warm-up")?;
            let p1 = *self.shared.pos.borrow();
            self.check_clock_rate(p0, p1);
            let r = self.check_rates(
                p0,
                p1,
                (h0.attitude_quaternions, h0.attitude_eulers),
                warm_start.elapsed().as_secs_f64(),
            );
            let accepted = self.telemetry.position.answer == Some(MavResult::MAV_RESULT_ACCEPTED);
            match r {
                Err(e) if !asked_again && accepted => {
                    tracing::warn!(
                        "{e:#} — but the autopilot accepted that rate: another client lowered it \
                         since (a router's or GCS's stream-rate request, e.g. MAVProxy's 4 Hz \
                         every 15 s unless --streamrate -1); asking again and measuring once more"
                    );
                    self.request_telemetry().await?;
                    asked_again = true;
                }
                r => return r,
            }
        }
    }

    /// Compare the vehicle clock's rate with `time_scale` over the warm-up and warn when they
    /// disagree (wall-clock timeouts are scaled by `time_scale`, not by the measurement).
    fn check_clock_rate(&self, p0: Option<PosSample>, p1: Option<PosSample>) {
        let (Some(a), Some(b)) = (p0, p1) else { return };
        let wall = b
            .received
            .saturating_duration_since(a.received)
            .as_secs_f64();
        if wall < 0.1 || b.time_boot_ms <= a.time_boot_ms {
            return;
        }
        let rate = (b.time_boot_ms - a.time_boot_ms) as f64 / 1000.0 / wall;
        let scale = self.shared.cfg.time_scale;
        if (rate / scale - 1.0).abs() > 0.25 {
            tracing::warn!(
                "the vehicle clock runs at {rate:.2}× wall time but time_scale = {scale}: \
                 timeouts will be off by {:.2}× (set time_scale / --time-scale)",
                rate / scale
            );
        } else {
            tracing::debug!(rate, scale, "vehicle clock rate");
        }
    }

    /// The plan from where the vehicle is now, checked against the geofence (climb included).
    fn plan(&self) -> Result<FlyPlan> {
        let cfg = &self.shared.cfg;
        let pos = self
            .shared
            .pos
            .borrow()
            .ok_or_else(|| anyhow!("no position"))?;
        let start = pos.state.p;
        let yaw = match cfg.mission.yaw_enu {
            Some(y) => y,
            None => self
                .view()
                .attitude
                .map_or(std::f64::consts::FRAC_PI_2, |a| a.yaw_enu),
        };
        let mut limits =
            super::config::limits(&cfg.vehicle, self.full_scale_n).context("allocation limits")?;
        // The vehicle's own tilt limit, if tighter.
        if let Some(d) = self.vehicle_tilt_deg {
            limits.max_tilt_rad = limits.max_tilt_rad.min(d.to_radians());
        }
        let plan = FlyPlan::new(
            &cfg.mission,
            &cfg.trajectory,
            Vec3::new(start.x, start.y, start.z),
            yaw,
            limits,
            self.full_scale_n,
        )?;
        if cfg.geofence.enabled
            && let Some((t, p)) = plan.first_breach(&cfg.geofence, 0.0)
        {
            bail!(
                "the plan from ENU ({:.2}, {:.2}, {:.2}) m leaves the geofence at ({:.2}, {:.2}, {:.2}) m, {t:.1} s into the flight",
                start.x,
                start.y,
                start.z,
                p[0],
                p[1],
                p[2]
            );
        }
        Ok(plan)
    }

    /// The whole mission: how it ended ([`super::Outcome::Completed`] or
    /// [`super::Outcome::HandedOver`]); `Err` = failed (message says why).
    pub async fn mission(&mut self) -> Result<Outcome> {
        // Pre-flight, restarted if the heartbeat drops before we armed.
        let mut restarts = 0;
        loop {
            match self.preflight().await {
                Ok(()) => break,
                Err(e)
                    if !self.armed_by_us
                        && matches!(
                            interrupt(&e),
                            Some(Interrupt::HeartbeatLost | Interrupt::LinkDown(_))
                        )
                        && restarts < 3 =>
                {
                    restarts += 1;
                    tracing::warn!("{e:#}; waiting for the autopilot to come back");
                    self.shared.set_mode(ControlMode::Off);
                    self.wait_heartbeat_back().await?;
                }
                Err(e) => {
                    if self.armed_by_us || self.view().armed {
                        self.safe_stop(EndAction::Hold).await.ok();
                    } else {
                        self.shared.set_mode(ControlMode::Off);
                    }
                    return Err(e);
                }
            }
        }
        let plan = match self.plan.take() {
            Some(p) => p,
            None => Arc::new(self.plan()?),
        };
        tracing::info!(
            trajectory = %plan.traj.name,
            climb_s = plan.climb_s,
            duration_s = plan.traj.duration,
            "flying"
        );
        // In flight: `inflight` (legs, gaps ridden through and resumed, the end action).
        self.fly_plan(plan).await
    }

    async fn wait_heartbeat_back(&mut self) -> Result<()> {
        let t = self.wall(self.shared.cfg.link.connect_timeout_s);
        let hb_timeout = self.wall(self.shared.cfg.link.heartbeat_timeout_ms / 1000.0);
        let deadline = Instant::now() + t;
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            match self
                .wait(left, |s| {
                    s.view()
                        .last_heartbeat
                        .is_some_and(|h| h.elapsed() < hb_timeout / 2)
                })
                .await
            {
                Ok(Wait::Met) => return Ok(()),
                Ok(Wait::Timeout) => bail!("autopilot HEARTBEAT did not come back"),
                Err(Interrupt::HeartbeatLost | Interrupt::LinkDown(_)) => continue,
                Err(Interrupt::Safety(_)) => continue,
                Err(i) => bail!("{i}"),
            }
        }
    }

    /// Command `action` (hold or land) with retries, stop streaming once confirmed.
    async fn safe_stop(&mut self, action: EndAction) -> Result<()> {
        self.stopping = true;
        let r = match action {
            EndAction::Hold => {
                let r = self.set_mode_confirmed(self.profile().hold(), "HOLD").await;
                self.shared.set_mode(ControlMode::Off);
                r.map(|_| ())
            }
            EndAction::Land => self.command_land().await,
        };
        self.timeline.end_commanded = Some(self.shared.elapsed());
        r
    }

    /// Command the landing (PX4 NAV_LAND, ArduPilot LAND mode), confirmed by the land mode in
    /// HEARTBEAT; then the autopilot has control and the loop only observes.
    async fn command_land(&mut self) -> Result<()> {
        let land_mode = self.profile().land();
        let patience = self.seen_in_heartbeat(false);
        let r = self
            .command_until(
                "LAND",
                self.profile().land_command(),
                patience,
                |s, _| s.in_mode(land_mode),
                |_| false, // PX4 may ACK twice: only the mode counts
            )
            .await;
        self.shared.set_mode(match r {
            Ok(_) => ControlMode::Observe(Phase::Land),
            Err(_) => ControlMode::Off,
        });
        r.map(|_| ())
    }

    async fn finish(&mut self, end: EndAction) -> Result<()> {
        match end {
            EndAction::Hold => {
                self.safe_stop(EndAction::Hold).await?;
                tracing::info!("vehicle holding; mission complete");
                Ok(())
            }
            EndAction::Land => {
                self.safe_stop(EndAction::Land).await?;
                self.wait_landed_disarmed().await
            }
        }
    }

    async fn wait_landed_disarmed(&mut self) -> Result<()> {
        let cfg = self.shared.cfg.clone();
        let t = self.wall(cfg.mission.land_timeout_s);
        let deadline = Instant::now() + t;
        // Touchdown.
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            let r = self
                .wait_reporting(left, "landing", |s| {
                    s.view().landed == Landed::OnGround || !s.view().armed
                })
                .await;
            match r {
                Ok(Wait::Met) => break,
                Ok(Wait::Timeout) => bail!("not landed within {:.0} s", cfg.mission.land_timeout_s),
                Err(Interrupt::Safety(_)) => continue,
                Err(Interrupt::HeartbeatLost | Interrupt::LinkDown(_)) => continue,
                Err(i) => bail!("landing: {i}"),
            }
        }
        self.timeline.landed = Some(self.shared.elapsed());
        tracing::info!("landed");
        // Auto-disarm (PX4: 2 s after touchdown), else disarm ourselves.
        let r = self.wait(self.wall(4.0), |s| !s.view().armed).await;
        if !matches!(r, Ok(Wait::Met)) && self.view().armed {
            tracing::info!("no auto-disarm: disarming");
            self.arm_confirmed(false).await?;
        }
        self.timeline.disarmed = Some(self.shared.elapsed());
        self.shared.set_mode(ControlMode::Off);
        tracing::info!("disarmed; mission complete");
        Ok(())
    }

    /// Ctrl-C / SIGTERM: if the vehicle is armed, command `action` (keep streaming until the
    /// autopilot confirms), else just stop.
    pub async fn on_shutdown(&mut self, action: EndAction) -> Result<()> {
        self.stopping = true;
        if !self.view().armed {
            self.shared.set_mode(ControlMode::Off);
            return Ok(());
        }
        // Bounded: a couple of attempts, then give up (PX4's offboard-loss failsafe follows).
        let r = match action {
            EndAction::Hold => self
                .set_mode_confirmed(self.profile().hold(), "HOLD")
                .await
                .map(|_| ()),
            EndAction::Land => self.command_land().await,
        };
        self.timeline.end_commanded = Some(self.shared.elapsed());
        self.shared.set_mode(ControlMode::Off);
        if let Err(e) = &r {
            tracing::error!("shutdown action {action:?} not confirmed: {e:#}");
        } else {
            tracing::info!("shutdown: {action:?} confirmed");
        }
        Ok(())
    }
}
