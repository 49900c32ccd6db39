//! The flight, once pre-flight is done: the plan flown in legs, telemetry gaps ridden through,
//! and the end action whenever the flight cannot go on.
//!
//! - **Stale telemetry** (the watchdog stopped the controller: nothing is ever computed from
//!   stale state): command HOLD and keep commanding it until it is confirmed; if fresh
//!   telemetry (positions from the same boot, the newest younger than the stale limit, and a
//!   live HEARTBEAT) is back within `mission.resume_within_s`, and the vehicle holds (ours), or
//!   is still in OFFBOARD or in PX4's offboard-loss failsafe (POSCTL) on its way there:
//!   **resume** — stream the controller's setpoints from where the vehicle holds
//!   ([`Leg::rejoin`]: a smooth transfer back onto the plan, whose clock stood still), re-enter
//!   OFFBOARD, fly the rest. Otherwise the **end action** (`mission.end`, land by default) as
//!   soon as the link allows. A vehicle found disarmed, rebooted, or in a mode someone else chose
//!   is not resumed (and not commanded: it is not ours any more).
//! - **Heartbeat lost** with positions still flowing: stop streaming, then the end action when
//!   the link allows (never OFFBOARD again: the link itself is in doubt).
//! - **Any other safety trip** (geofence, non-finite, reboot) or a flight that stalls: HOLD at
//!   once, then the end action.
//! - The vehicle leaving OFFBOARD (GUIDED_NOGPS on ArduPilot) or disarming by itself (a
//!   pilot, a ground station, the autopilot's failsafe): a **hand-over**. Stop streaming at
//!   once, command nothing, name the mode it went to and the autopilot's reason (its last
//!   failsafe or warning STATUSTEXT), and keep watching until it disarms (at most
//!   `mission.handover_watch_s`), so that the summary's last line is its real final state. The
//!   outcome is [`Outcome::HandedOver`], with its own exit code: not a failure of the bridge.
//!
//! "As soon as the link allows": while no HEARTBEAT comes the bridge waits (a progress line
//! every 5 s) and commands the end action once the vehicle is heard again; it never exits with
//! the vehicle armed in the air without having commanded it (unless `mission.end = "hold"`,
//! whose end action is the HOLD), short of a Ctrl-C, which commands `mission.on_shutdown`.

use std::sync::Arc;
use std::time::Duration;

use anyhow::{Context, Result, anyhow, bail};
use tokio::sync::watch;
use tokio::time::Instant;

use super::{CommandFailed, Interrupt, Supervisor, Wait, interrupt};
use crate::app::config::EndAction;
use crate::app::mission::{FlyPlan, Leg};
use crate::app::state::{ControlMode, PosSample, SafetyTrip};
use crate::app::summary::{Gap, GapOutcome, HandOver, Outcome};
use crate::link::messages::Command;
use crate::link::{Mode, Profile, px4};
use crate::offline::flightlog::Phase;

/// Positions after a gap before the telemetry counts as back.
const RESUME_SAMPLES: u64 = 10;
/// Rounds of the end action's command (each `command_retries` attempts) while the link is up.
const END_ROUNDS: u32 = 3;
/// How far back a STATUSTEXT can explain a hand-over (vehicle s), and how long a failsafe text
/// is awaited after it when none came before (ArduPilot may send it after the mode change).
const HANDOVER_REASON_BEFORE_S: f64 = 10.0;
const HANDOVER_REASON_AFTER_S: f64 = 1.0;

/// How a stretch of flight ended.
enum Flown {
    /// The plan is flown (its end hover included).
    Done,
    /// The watchdog stopped the controller: no fresh position for this long (vehicle ms).
    Stale(f64),
    /// The vehicle left the bridge's mode, or disarmed: not ours any more.
    HandedOver(HandOver),
}

/// How a gap ended.
enum Ride {
    /// Fresh telemetry back and the vehicle holding: resume.
    Back,
    /// Not back within `mission.resume_within_s`.
    Expired,
    /// Not resumable, and not ours to command (why).
    Lost(String),
}

/// What a ride-through ([`Supervisor::ride_through`]) keeps between its rounds: fixed at its
/// start, or updated as it goes (HOLD resends, progress lines, the telemetry's state).
struct RideWatch {
    /// When the ride-through began.
    start: Instant,
    /// `mission.resume_within_s` after the start: then the ride expires.
    deadline: Instant,
    /// The mode commanded during the gap.
    hold: Mode,
    /// The bridge's own flight mode.
    offboard: Mode,
    /// PX4's offboard-loss failsafe (POSCTL), on the vehicle's way to HOLD; none on ArduPilot.
    failsafe: Option<Mode>,
    /// The last position before the gap: its count, its boot, its time (vehicle ms).
    seq0: u64,
    boot0: u32,
    t0_ms: Option<u32>,
    /// How long HOLD waits before it is sent again.
    resend: Duration,
    /// When HOLD was last sent (`None`: send it now).
    hold_sent: Option<Instant>,
    /// Whether the telemetry was back at the last round.
    was_back: bool,
    /// Progress lines: one every `every`, the next one at `report`.
    every: Duration,
    report: Instant,
}

/// How a resume ended.
enum Resumed {
    /// OFFBOARD again, flying the rejoin leg.
    Flying,
    /// Stale again before OFFBOARD was re-entered.
    Stale(f64),
}

impl Supervisor {
    /// Fly `plan` (pre-flight done: armed in OFFBOARD) to its end and the end action.
    pub(super) async fn fly_plan(&mut self, plan: Arc<FlyPlan>) -> Result<Outcome> {
        self.shared.set_mode(ControlMode::Fly(plan.clone()));
        let mut flown = self.watch_flight(&plan).await?;
        loop {
            match flown {
                Flown::Done => break,
                Flown::Stale(ms) => flown = self.gap(&plan, ms).await?,
                Flown::HandedOver(h) => {
                    return Ok(Outcome::HandedOver(self.watch_handed_over(h).await));
                }
            }
        }
        let end = self.shared.cfg.mission.end;
        tracing::info!(?end, "trajectory done");
        self.finish(end).await.map(|()| Outcome::Completed)
    }

    /// The vehicle left the bridge's mode (the stream is stopped): what it went to and why.
    async fn handed_over(&mut self) -> HandOver {
        let now = Instant::now();
        let before = now
            .checked_sub(self.wall(HANDOVER_REASON_BEFORE_S))
            .unwrap_or(now);
        // ArduPilot says "Battery 1 is low …" first and "Battery Failsafe" with the mode
        // change: give a failsafe text a moment to arrive.
        if self.texts.failsafe_since(before).is_none() {
            let after = self.wall(HANDOVER_REASON_AFTER_S);
            let _ = self
                .wait(after, |s| s.texts.failsafe_since(before).is_some())
                .await;
        }
        let v = self.view();
        HandOver {
            mode: crate::link::mode_name(self.profile(), v.custom_mode),
            from: self.profile().offboard_name(),
            armed: v.armed,
            reason: self.texts.handover_reason(before),
            plan_t: self.shared.plan_t(),
            at: self.shared.elapsed(),
            then: Vec::new(),
            disarmed_at: None,
            watched: false,
        }
    }

    /// Watch a handed-over vehicle, commanding nothing, until it disarms or
    /// `mission.handover_watch_s`: the modes it goes through and when it disarmed.
    async fn watch_handed_over(&mut self, h: HandOver) -> HandOver {
        let mut h = self.watch_until_disarmed(h).await;
        h.watched = true;
        h
    }

    /// [`Self::watch_handed_over`]'s loop: `h` with the modes seen and the disarm time.
    async fn watch_until_disarmed(&mut self, mut h: HandOver) -> HandOver {
        let limit = self.shared.cfg.mission.handover_watch_s;
        tracing::warn!(
            "handed over to the autopilot: {h}; the bridge commands nothing and watches until it \
             disarms (mission.handover_watch_s = {limit:.0} s)"
        );
        let start = Instant::now();
        let deadline = start + self.wall(limit);
        let every = self.wall(5.0);
        let mut mode = self.view().custom_mode;
        let mut report = start + every;
        loop {
            let v = self.view();
            if v.custom_mode != mode {
                mode = v.custom_mode;
                let name = crate::link::mode_name(self.profile(), mode);
                tracing::info!("handed over: the vehicle is now in {name}");
                h.then.push(name);
            }
            if !v.armed && self.heartbeat_fresh() {
                h.disarmed_at = Some(self.shared.elapsed());
                self.timeline.disarmed = h.disarmed_at;
                tracing::info!("handed over: the vehicle disarmed (landed {:?})", v.landed);
                return h;
            }
            let now = Instant::now();
            if now >= deadline {
                tracing::warn!(
                    "handed over: still armed after {limit:.0} s (mission.handover_watch_s); no \
                     longer watching"
                );
                return h;
            }
            if now >= report {
                report = now + every;
                let secs = start.elapsed().as_secs_f64() * self.shared.cfg.time_scale;
                tracing::info!(
                    "handed over ({secs:.0} s): {}, armed {}, landed {:?}",
                    crate::link::mode_name(self.profile(), v.custom_mode),
                    v.armed,
                    v.landed
                );
            }
            let step = deadline.min(report).saturating_duration_since(now);
            match self
                .wait(step.max(Duration::from_millis(1)), |s| {
                    let v = s.view();
                    v.custom_mode != mode || !v.armed
                })
                .await
            {
                Ok(_) => {}
                // Nothing is commanded: a lost heartbeat or a safety trip changes nothing here.
                Err(Interrupt::HeartbeatLost | Interrupt::LinkDown(_) | Interrupt::Safety(_)) => {}
                Err(i) => {
                    tracing::warn!("handed over: no longer watching: {i}");
                    return h;
                }
            }
        }
    }

    fn offboard_mode(&self) -> Mode {
        self.profile().offboard()
    }

    fn heartbeat_fresh(&self) -> bool {
        let hb_timeout = self.wall(self.shared.cfg.link.heartbeat_timeout_ms / 1000.0);
        self.view()
            .last_heartbeat
            .is_some_and(|h| h.elapsed() < hb_timeout)
    }

    /// Watch the controller fly until the plan is done or something stops it.
    async fn watch_flight(&mut self, plan: &FlyPlan) -> Result<Flown> {
        let offboard = self.offboard_mode();
        let what = format!("flying ({:.0} s in all)", plan.end_time());
        let r = loop {
            let left = (plan.end_time() - self.shared.plan_t()).max(0.0);
            let budget = self.wall(left + 30.0);
            match self
                .wait_flying(budget, &what, |s| {
                    s.mission_done || !s.view().armed || !s.in_mode(offboard)
                })
                .await
            {
                // A dead link being reopened (an unplugged serial cable, a dropped TCP
                // connection; `link.reconnect`): nothing arrives, so the stale-telemetry trip
                // follows within one stale limit and the gap is ridden through as any other.
                Err(Interrupt::LinkDown(_)) => continue,
                r => break r,
            }
        };
        match r {
            Ok(Wait::Met) if self.mission_done => Ok(Flown::Done),
            Ok(Wait::Met) => {
                // Someone else took over (pilot mode switch, failsafe, disarm): stop at once.
                self.shared.set_mode(ControlMode::Off);
                Ok(Flown::HandedOver(self.handed_over().await))
            }
            Ok(Wait::Timeout) => {
                let why = "mission did not finish in time (no telemetry progress?)";
                Err(self.hold_then_end_action(why).await)
            }
            Err(Interrupt::Safety(SafetyTrip::StaleTelemetry(ms))) => Ok(Flown::Stale(ms)),
            Err(Interrupt::Safety(t)) => {
                // The control loop already stopped the stream.
                Err(self
                    .hold_then_end_action(&format!("{t}: controller stopped"))
                    .await)
            }
            Err(Interrupt::HeartbeatLost) => {
                self.shared.set_mode(ControlMode::Off);
                tracing::warn!(
                    "autopilot HEARTBEAT lost in flight: controller stopped, waiting to re-acquire"
                );
                if !self.view().armed {
                    bail!("heartbeat lost in flight; the vehicle was disarmed");
                }
                let done = self.end_action_when_link_allows().await?;
                bail!(
                    "heartbeat lost in flight; re-acquired, vehicle {done}; not resuming offboard"
                );
            }
            Err(i) => {
                self.shared.set_mode(ControlMode::Off);
                bail!("{i}");
            }
        }
    }

    /// The control task ended before the mission (`why`: a panic, an error): nothing streams
    /// any more; if the vehicle is armed, HOLD then the end action. The flight's error.
    pub async fn control_lost(&mut self, why: &str) -> anyhow::Error {
        self.shared.set_mode(ControlMode::Off);
        if self.view().armed {
            self.hold_then_end_action(why).await
        } else {
            anyhow!("{why}")
        }
    }

    /// HOLD now (best effort), then the end action: the flight's error (`why` and what was done).
    async fn hold_then_end_action(&mut self, why: &str) -> anyhow::Error {
        if let Err(e) = self.safe_stop(EndAction::Hold).await {
            tracing::warn!("{why}; HOLD not confirmed: {e:#}");
        }
        let done = match self.shared.cfg.mission.end {
            EndAction::Hold => Ok("commanded to HOLD (mission.end = hold)".to_string()),
            EndAction::Land => self.end_action_when_link_allows().await,
        };
        match done {
            Ok(done) => anyhow!("{why}; vehicle {done}"),
            Err(e) => e.context(why.to_string()),
        }
    }

    /// A telemetry gap: ride it through, then resume or end. `Ok` = flying again.
    async fn gap(&mut self, plan: &Arc<FlyPlan>, stale_ms: f64) -> Result<Flown> {
        let trip = SafetyTrip::StaleTelemetry(stale_ms);
        let g = self.timeline.gaps.len();
        self.timeline.gaps.push(Gap {
            at: self.shared.elapsed(),
            plan_t: self.shared.plan_t(),
            stale_ms,
            limit_ms: self.shared.stale_limit_ms(),
            hold_at: None,
            back_at: None,
            vehicle_gap_s: None,
            resumed_at: None,
            outcome: GapOutcome::Open,
        });
        let cfg = self.shared.cfg.clone();
        tracing::warn!(
            "{trip}: controller stopped, commanding HOLD; resuming if telemetry is back within {:.0} s",
            cfg.mission.resume_within_s
        );
        loop {
            let ride = self.ride_through(g).await?;
            let why = match ride {
                Ride::Back if self.timeline.resumes >= cfg.mission.max_resumes => format!(
                    "{trip}: not resuming, {} resumes already (mission.max_resumes)",
                    self.timeline.resumes
                ),
                Ride::Back => match self.resume(plan, g).await? {
                    Resumed::Flying => return self.watch_flight(plan).await,
                    Resumed::Stale(ms) => {
                        // Stale again before OFFBOARD: the same gap goes on.
                        tracing::warn!("{}: again while resuming", SafetyTrip::StaleTelemetry(ms));
                        self.shared.set_mode(ControlMode::Off);
                        continue;
                    }
                },
                Ride::Expired => format!(
                    "{trip}: telemetry not back within mission.resume_within_s = {:.0} s",
                    cfg.mission.resume_within_s
                ),
                Ride::Lost(reason) => {
                    self.timeline.gaps[g].outcome = GapOutcome::Abandoned(reason.clone());
                    self.shared.set_mode(ControlMode::Off);
                    bail!("{trip}: {reason}: not resuming");
                }
            };
            let end = cfg.mission.end;
            self.timeline.gaps[g].outcome = GapOutcome::EndAction(end);
            tracing::warn!("{why}: commanding {end:?}");
            let done = self.end_action_when_link_allows().await?;
            bail!("{why}; vehicle {done}");
        }
    }

    /// HOLD until confirmed, and wait for fresh telemetry (see the module docs): each round
    /// notes what changed, ends the ride when its outcome is known, keeps HOLD commanded and
    /// the log alive, then sleeps until the next news.
    async fn ride_through(&mut self, g: usize) -> Result<Ride> {
        self.stopping = true;
        let mut w = self.ride_watch();
        let mut pos_rx = self.shared.pos.subscribe();
        loop {
            let now = Instant::now();
            self.note_hold_confirmed(g, w.hold);
            let hb = self.heartbeat_fresh();
            if let Some(ride) = self.ride_verdict(&mut w, g, hb, now) {
                return Ok(ride);
            }
            self.resend_hold(&mut w, now);
            self.report_gap(&mut w, now, hb);
            self.await_gap_news(&w, g, now, &mut pos_rx).await?;
        }
    }

    /// The ride-through's starting point: its deadline (`mission.resume_within_s`), the modes
    /// that are still ours, and the last position before the gap (what "fresh" and "rebooted"
    /// are measured against).
    fn ride_watch(&self) -> RideWatch {
        let start = Instant::now();
        let every = self.wall(5.0);
        let gap_pos = *self.shared.pos.borrow();
        let (seq0, boot0, t0_ms) =
            gap_pos.map_or((0, 0, None), |p| (p.seq, p.boot, Some(p.time_boot_ms)));
        RideWatch {
            start,
            deadline: start + self.wall(self.shared.cfg.mission.resume_within_s),
            hold: self.profile().hold(),
            offboard: self.offboard_mode(),
            failsafe: match self.profile() {
                Profile::Px4 => Some(px4::POSCTL),
                Profile::Ardupilot => None, // GUIDED_NOGPS levels and stays in its mode
            },
            seq0,
            boot0,
            t0_ms,
            resend: self.seen_in_heartbeat(false).per_attempt,
            hold_sent: None,
            was_back: false,
            every,
            report: start + every,
        }
    }

    /// The first time the vehicle is seen in `hold`: the gap's HOLD time, and the controller
    /// observes the hold.
    fn note_hold_confirmed(&mut self, g: usize, hold: Mode) {
        if self.in_mode(hold) && self.timeline.gaps[g].hold_at.is_none() {
            self.timeline.gaps[g].hold_at = Some(self.shared.elapsed());
            self.shared.set_mode(ControlMode::Observe(Phase::Hold));
            tracing::info!("HOLD confirmed");
        }
    }

    /// How the ride ends this round, if it does: lost (disarmed, rebooted, someone else's
    /// mode), back (fresh telemetry, heartbeat `hb` alive, the vehicle holding) or expired.
    fn ride_verdict(
        &mut self,
        w: &mut RideWatch,
        g: usize,
        hb: bool,
        now: Instant,
    ) -> Option<Ride> {
        if hb && !self.view().armed {
            return Some(Ride::Lost("the vehicle disarmed during the gap".into()));
        }
        let pos = *self.shared.pos.borrow();
        if pos.is_some_and(|p| p.boot != w.boot0) {
            return Some(Ride::Lost("the vehicle rebooted during the gap".into()));
        }
        let back = self.positions_fresh(w, pos) && hb;
        self.note_back(w, g, back);
        if back && let Some(ride) = self.back_verdict(w) {
            return Some(ride);
        }
        (now >= w.deadline).then_some(Ride::Expired)
    }

    /// Whether the positions are flowing again: [`RESUME_SAMPLES`] since the gap, the newest
    /// younger than the stale limit, and finite.
    fn positions_fresh(&self, w: &RideWatch, pos: Option<PosSample>) -> bool {
        pos.is_some_and(|p| {
            p.seq >= w.seq0 + RESUME_SAMPLES
                && p.received.elapsed() <= self.shared.stale_limit()
                && p.state.is_finite()
        })
    }

    /// Telemetry coming `back` (or going again): when it comes back, the gap's back time and
    /// HOLD resent at once.
    fn note_back(&mut self, w: &mut RideWatch, g: usize, back: bool) {
        if back && !w.was_back {
            w.was_back = true;
            w.hold_sent = None; // (re)send HOLD at once
            self.timeline.gaps[g].back_at = Some(self.shared.elapsed());
            tracing::info!("telemetry back");
        } else if !back && w.was_back {
            w.was_back = false;
        }
    }

    /// With the telemetry back: [`Ride::Back`] once the vehicle holds, [`Ride::Lost`] if it is
    /// in a mode that is not ours (hold, offboard, the offboard-loss failsafe on its way to
    /// hold), else `None` (not holding yet).
    fn back_verdict(&self, w: &RideWatch) -> Option<Ride> {
        if self.in_mode(w.hold) {
            return Some(Ride::Back);
        }
        let ours = self.in_mode(w.offboard) || w.failsafe.is_some_and(|m| self.in_mode(m));
        if ours {
            return None;
        }
        Some(Ride::Lost(format!(
            "the vehicle is in {} (not {}, {} or the offboard-loss failsafe): someone \
             else has control",
            crate::link::mode_name(self.profile(), self.view().custom_mode),
            crate::link::mode_name(self.profile(), w.hold.custom_mode(self.profile())),
            self.profile().offboard_name(),
        )))
    }

    /// Command HOLD while it is not confirmed, once per `resend` (HEARTBEAT shows it).
    fn resend_hold(&mut self, w: &mut RideWatch, now: Instant) {
        if !self.in_mode(w.hold) && w.hold_sent.is_none_or(|t| now - t >= w.resend) {
            self.shared
                .send(Command::SetMode(w.hold).message(self.target()));
            w.hold_sent = Some(now);
        }
    }

    /// A progress line every 5 s of vehicle time, so a long gap is visibly alive.
    fn report_gap(&self, w: &mut RideWatch, now: Instant, hb: bool) {
        if now < w.report {
            return;
        }
        w.report = now + w.every;
        let secs = (now - w.start).as_secs_f64() * self.shared.cfg.time_scale;
        tracing::info!(
            "telemetry gap: {secs:.0} s (HOLD {}, heartbeat {})",
            if self.in_mode(w.hold) {
                "confirmed"
            } else {
                "commanded"
            },
            if hb { "alive" } else { "lost" }
        );
    }

    /// Sleep until something may have changed: an event (only those that end a ride-through
    /// are fatal here: a lost heartbeat or a safety trip is what it rides through), a vehicle
    /// update, a position, the deadline, the next progress line, or 0.1 s.
    async fn await_gap_news(
        &mut self,
        w: &RideWatch,
        g: usize,
        now: Instant,
        pos_rx: &mut watch::Receiver<Option<PosSample>>,
    ) -> Result<()> {
        let wake = w.deadline.min(w.report).min(now + self.wall(0.1));
        tokio::select! {
            ev = self.events.recv() => match ev {
                Some(ev) => match self.handle(ev) {
                    Ok(())
                    | Err(Interrupt::HeartbeatLost | Interrupt::LinkDown(_) | Interrupt::Safety(_)) => {}
                    Err(i) => return Err(anyhow!(i)),
                },
                None => bail!("event channel closed"),
            },
            r = self.vehicle.changed() => if r.is_err() { bail!("vehicle channel closed") },
            r = pos_rx.changed() => {
                if r.is_err() { bail!("position channel closed") }
                let p = *pos_rx.borrow_and_update();
                self.note_vehicle_gap(w, g, p);
            }
            () = tokio::time::sleep_until(wake) => {}
        }
        Ok(())
    }

    /// The first position after the gap: the gap's length in the vehicle's clock.
    fn note_vehicle_gap(&mut self, w: &RideWatch, g: usize, p: Option<PosSample>) {
        if let (Some(p), Some(t0)) = (p, w.t0_ms)
            && p.seq == w.seq0 + 1
            && p.boot == w.boot0
        {
            let gap = p.time_boot_ms.saturating_sub(t0) as f64 / 1000.0;
            self.timeline.gaps[g].vehicle_gap_s = Some(gap);
        }
    }

    /// Back onto the plan from where the vehicle holds: stream the rejoin leg, re-enter OFFBOARD.
    async fn resume(&mut self, plan: &Arc<FlyPlan>, g: usize) -> Result<Resumed> {
        let cfg = self.shared.cfg.clone();
        let p0 = self
            .shared
            .pos
            .borrow()
            .map(|p| p.state.p)
            .ok_or_else(|| anyhow!("no position to resume from"))?;
        let n = self.timeline.resumes + 1;
        let from_t = self.timeline.gaps[g].plan_t;
        let leg = Leg::rejoin(plan.clone(), from_t, p0, cfg.mission.rejoin_s, n)?;
        if cfg.geofence.enabled
            && let Some((tau, p)) = leg.first_breach(&cfg.geofence)
        {
            let why = format!(
                "the rejoin from ENU ({:.2}, {:.2}, {:.2}) m would leave the geofence at \
                 ({:.2}, {:.2}, {:.2}) m, {tau:.1} s into it",
                p0.x, p0.y, p0.z, p[0], p[1], p[2]
            );
            self.timeline.gaps[g].outcome = GapOutcome::Abandoned(why.clone());
            let done = self.end_action_when_link_allows().await?;
            bail!("{why}; vehicle {done}");
        }
        tracing::info!(
            resume = n,
            plan_t = format!("{from_t:.2}"),
            "resuming: streaming the rejoin from ENU ({:.2}, {:.2}, {:.2}) m, then OFFBOARD",
            p0.x,
            p0.y,
            p0.z
        );
        self.stopping = false;
        self.mission_done = false;
        self.shared.set_mode(ControlMode::Rejoin(Arc::new(leg)));
        let warm = self.wall(cfg.link.setpoint_warmup_s);
        let r = match self.wait(warm, |_| false).await {
            Err(Interrupt::Safety(SafetyTrip::StaleTelemetry(ms))) => {
                return Ok(Resumed::Stale(ms));
            }
            Err(Interrupt::HeartbeatLost | Interrupt::LinkDown(_)) => {
                return Ok(Resumed::Stale(self.shared.stale_limit_ms()));
            }
            Err(Interrupt::Safety(t)) => {
                let why = format!("{t}: controller stopped while resuming");
                return Err(self.hold_then_end_action(&why).await);
            }
            Err(i) => Err(anyhow!(i)),
            Ok(_) => {
                self.set_mode_confirmed(self.offboard_mode(), "OFFBOARD (resume)")
                    .await
            }
        };
        match r {
            Ok(attempts) => {
                let gap = &mut self.timeline.gaps[g];
                gap.resumed_at = Some(self.shared.elapsed());
                gap.outcome = GapOutcome::Resumed;
                self.timeline.resumes = n;
                tracing::info!(resume = n, attempts, "resumed: OFFBOARD again");
                Ok(Resumed::Flying)
            }
            Err(e) => match interrupt(&e) {
                Some(Interrupt::Safety(SafetyTrip::StaleTelemetry(ms))) => Ok(Resumed::Stale(*ms)),
                Some(Interrupt::HeartbeatLost | Interrupt::LinkDown(_)) => {
                    Ok(Resumed::Stale(self.shared.stale_limit_ms()))
                }
                _ => {
                    self.timeline.gaps[g].outcome =
                        GapOutcome::Abandoned(format!("OFFBOARD not re-entered: {e:#}"));
                    self.shared.set_mode(ControlMode::Off);
                    let done = self.end_action_when_link_allows().await?;
                    bail!("resuming after a telemetry gap: {e:#}; vehicle {done}")
                }
            },
        }
    }

    /// Command `mission.end` as soon as the link allows and see it through (land: touchdown and
    /// disarm). Returns what was done, for the flight's error.
    pub(super) async fn end_action_when_link_allows(&mut self) -> Result<String> {
        self.stopping = true;
        let end = self.shared.cfg.mission.end;
        let mut rounds = 0;
        loop {
            if self.heartbeat_fresh() && !self.view().armed {
                self.shared.set_mode(ControlMode::Off);
                return Ok("disarmed".into());
            }
            if !self.heartbeat_fresh() {
                self.wait_link(&format!(
                    "no HEARTBEAT: waiting for the link to command {end:?}"
                ))
                .await?;
                continue;
            }
            let r = match end {
                EndAction::Land => self.command_land().await,
                EndAction::Hold => self
                    .set_mode_confirmed(self.profile().hold(), "HOLD")
                    .await
                    .map(|_| ()),
            };
            match r {
                Ok(()) => break,
                Err(e)
                    if matches!(
                        interrupt(&e),
                        Some(Interrupt::HeartbeatLost | Interrupt::LinkDown(_))
                    ) || e.downcast_ref::<CommandFailed>().is_some() =>
                {
                    rounds += 1;
                    if rounds >= END_ROUNDS && self.heartbeat_fresh() {
                        return Err(e).context(format!("commanding {end:?}"));
                    }
                    tracing::warn!("{end:?} not confirmed ({e:#}); trying again");
                }
                Err(e) => return Err(e),
            }
        }
        self.timeline.end_commanded = Some(self.shared.elapsed());
        match end {
            EndAction::Hold => {
                self.shared.set_mode(ControlMode::Off);
                Ok("commanded to HOLD (mission.end = hold)".into())
            }
            EndAction::Land => {
                self.wait_landed_disarmed().await?;
                Ok("commanded to LAND; landed and disarmed".into())
            }
        }
    }

    /// Wait, without limit, for the autopilot's HEARTBEAT (a progress line every 5 s); only a
    /// failed transport (or Ctrl-C, outside) ends it.
    async fn wait_link(&mut self, what: &str) -> Result<()> {
        tracing::warn!("{what}");
        loop {
            match self
                .wait_reporting(Duration::from_secs(3600), what, |s| s.heartbeat_fresh())
                .await
            {
                Ok(Wait::Met) => return Ok(()),
                Ok(Wait::Timeout) => continue,
                Err(Interrupt::HeartbeatLost | Interrupt::LinkDown(_) | Interrupt::Safety(_)) => {
                    continue;
                }
                Err(i) => bail!("{i}"),
            }
        }
    }
}
