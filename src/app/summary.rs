//! The flight's record and its end: the control loop's metrics, the supervisor's timeline
//! (gaps, commands and their answers, the guard's rungs, hand-overs), and the summary printed
//! when the run ends, with its outcome and the process's exit status. What the tasks share
//! while flying lives in [`super::state`].

use super::config::EndAction;
use super::state::{GuardEvent, LinkCounts, ResetEntry};
use crate::link::messages::{DataStream, Landed};
use mavlink::dialects::common::MavResult;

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
    /// The IRL critic when the control task stopped (what `--critic-out` saves); the run moves
    /// it into [`Summary::critic`].
    pub critic: super::critic_file::AtEnd,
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
    /// The cost J's weights and whether the critic learned
    /// ([`crate::control::CriticConfig::cost_text`]).
    pub cost: String,
    /// Vehicle armed at the end (last HEARTBEAT).
    pub armed_at_end: bool,
    /// Landed state at the end.
    pub landed_at_end: Landed,
    /// Where it came from.
    pub landed_source: crate::link::health::LandedSource,
    /// The autopilot's answers to the bridge's commands.
    pub answers: CommandAnswers,
    /// How the telemetry was set up and what arrived.
    pub telemetry: TelemetryReport,
    /// The link budget: the rates chosen to fit the link ([`crate::link::budget::Plan`]).
    pub budget: crate::link::budget::Plan,
    /// The IRL critic: loaded (`--critic-in`), at the end, saved (`--critic-out`).
    pub critic: super::critic_file::Report,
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
            "J = ∫(eᵀQe + u_eᵀRu_e)dt over the track: {:.3} with {}",
            m.value_integral, s.cost
        );
        if let Some(l) = s.critic.line() {
            println!("{l}");
        }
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
        s.print_link();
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

impl Summary {
    /// The link's lines of [`Summary::print`]: what was skipped, dropped and ignored, the
    /// budget, the telemetry before OFFBOARD and in flight.
    fn print_link(&self) {
        let s = self;
        println!(
            "positions skipped (a newer one was already there): {}; queues full: {} events, {} outgoing messages dropped; {} sends failed (the link down)",
            s.metrics.skipped_positions, s.link.events_dropped, s.link.tx_dropped, s.link.tx_failed
        );
        println!(
            "ignored: {} messages of other systems or components, {} answers of the autopilot to \
             another client (COMMAND_ACKs addressed elsewhere)",
            s.link.rx_ignored, s.link.rx_for_others
        );
        println!("{}", s.budget.line());
        println!("{}", s.telemetry.line());
        if s.telemetry.measured.is_some() {
            println!("{}", s.telemetry.in_flight_line());
        }
    }
}

/// How one stream was asked for, and what came of it.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct StreamSetup {
    /// The rate asked (Hz).
    pub requested_hz: f64,
    /// Asked with SET_MESSAGE_INTERVAL (not with `link.rate_request = "stream_groups"`).
    pub interval_asked: bool,
    /// The autopilot's answer to SET_MESSAGE_INTERVAL (`None`: no answer).
    pub answer: Option<MavResult>,
    /// The stream group asked for instead (REQUEST_DATA_STREAM), if any.
    pub fallback: Option<DataStream>,
}

impl StreamSetup {
    /// How it was asked for and answered, in words.
    pub(crate) fn how(&self) -> String {
        if !self.interval_asked {
            return match self.fallback {
                Some(g) => format!(
                    "REQUEST_DATA_STREAM {g:?} {:.0} Hz, link.rate_request = stream_groups",
                    self.requested_hz
                ),
                None => "not asked".into(),
            };
        }
        let answer = match self.answer {
            Some(r) => format!("{r:?}")
                .trim_start_matches("MAV_RESULT_")
                .to_string(),
            None => "no answer".into(),
        };
        match self.fallback {
            Some(g) => format!(
                "SET_MESSAGE_INTERVAL {answer}, then REQUEST_DATA_STREAM {g:?} {:.0} Hz",
                self.requested_hz
            ),
            None => format!("SET_MESSAGE_INTERVAL {:.0} Hz {answer}", self.requested_hz),
        }
    }
}

/// The telemetry as set up and measured (for the summary).
#[derive(Clone, Debug, Default)]
pub struct TelemetryReport {
    /// LOCAL_POSITION_NED.
    pub position: StreamSetup,
    /// ATTITUDE_QUATERNION.
    pub attitude: StreamSetup,
    /// Measured over the warm-up (Hz): positions, ATTITUDE_QUATERNION, ATTITUDE (Euler).
    pub measured: Option<(f64, f64, f64)>,
    /// The position stream in flight (`link::ratewatch`).
    pub in_flight: InFlightRates,
}

/// The position stream in flight against its rate before OFFBOARD (`link::ratewatch`).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct InFlightRates {
    /// Times it dropped below `link::ratewatch::DROP_SHARE` of that rate.
    pub drops: u64,
    /// The lowest rate a window measured in a drop (Hz).
    pub lowest_hz: Option<f64>,
    /// Times the bridge asked for its rates again.
    pub reasserts: u64,
    /// Times it was back (`link::ratewatch::BACK_SHARE`).
    pub backs: u64,
}

impl TelemetryReport {
    /// Keep how stream `name` was set up, if the summary reports it (position, attitude).
    pub(crate) fn record(&mut self, name: &str, setup: StreamSetup) {
        match name {
            "LOCAL_POSITION_NED" => self.position = setup,
            "ATTITUDE_QUATERNION" => self.attitude = setup,
            _ => {}
        }
    }

    /// One line for the flight summary.
    pub fn line(&self) -> String {
        let Some((p, q, e)) = self.measured else {
            return "telemetry: not measured (the flight ended before the warm-up)".into();
        };
        let att = if q > 0.0 {
            format!("ATTITUDE_QUATERNION {q:.1} Hz ({})", self.attitude.how())
        } else if e > 0.0 {
            format!(
                "ATTITUDE (Euler) {e:.1} Hz — ATTITUDE_QUATERNION not streamed ({})",
                self.attitude.how()
            )
        } else {
            format!(
                "NONE — neither ATTITUDE_QUATERNION nor ATTITUDE streamed ({}): the observer \
                 was told the commanded attitude",
                self.attitude.how()
            )
        };
        format!(
            "telemetry (measured before OFFBOARD): LOCAL_POSITION_NED {p:.1} Hz ({}), attitude {att}",
            self.position.how()
        )
    }

    /// The in-flight line: the position stream's drops, re-asserts and returns.
    pub fn in_flight_line(&self) -> String {
        let f = &self.in_flight;
        if f.drops == 0 {
            let asked = match f.reasserts {
                0 => String::new(),
                n => format!("; asked for again {n} time(s) on an overdue position"),
            };
            return format!(
                "telemetry in flight: the position stream held its rate (no drop below 70 % of \
                 the rate before OFFBOARD){asked}"
            );
        }
        format!(
            "telemetry in flight: the position stream dropped {} time(s) (lowest {:.1} Hz); the \
             bridge asked for its rates again {} time(s); back {} time(s)",
            f.drops,
            f.lowest_hz.unwrap_or(0.0),
            f.reasserts,
            f.backs
        )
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
}
