//! The in-flight stability guard: the diagnosis `adp-bridge report` makes of a flight afterwards
//! ([`crate::offline::diagnose`], on the same pieces, [`super::oscillation`]), made online over
//! a sliding window of the steps flown, with a reaction ladder. Sans-IO: stepped with each
//! step's row data and `dt` (vehicle time).
//!
//! What it measures over the last [`GuardConfig::window_s`]: the time at the tilt limit (and the
//! run of it in a row), the thrust-limited share, the horizontal command's fluctuation about its
//! 1 s average with the dominant tone's frequency, amplitude and share, and the growth of the
//! position error (the window's second half against its first).
//!
//! It acts ([`Trigger`]) when
//! - the tilt limit took [`GuardConfig::tilt_limited_s`] of the window: a stable law tracking a
//!   plan within the vehicle's limits touches it only in short transients (engagement, a gust),
//!   which end well within the outer loop's slowest time constant `1/K_p` (1 s with the flight
//!   gains); a limit cycle banging between the limits (issue 10's: 91 % of the steps)
//!   accumulates it at once. (The thrust limit is not a trigger: a rough but stable flight — a
//!   100 ± 50 ms link, compensated — touched it on 11 % of the steps of a 3 s window);
//! - the tilt limit was entered [`GuardConfig::tilt_entries`] separate times in the window (an
//!   exit shorter than [`DEBOUNCE_S`] does not count): a damped loop recovering from a transient
//!   overshoots into it once at most; a loop that keeps swinging into it oscillates;
//! - the tilt limit held [`GuardConfig::max_run_s`] in a row (HOLD, whatever the rung);
//! - a limit cycle: fluctuation above [`GuardConfig::fluctuation`] with one tone carrying
//!   [`GuardConfig::tone_share`] of it (what `report` calls a limit cycle), or above
//!   [`GuardConfig::max_fluctuation`] whatever its spectrum (a growing swing smears its tone
//!   over the short window);
//! - the position error grew [`GuardConfig::error_growth`]× across the window and is above
//!   [`GuardConfig::error_floor_m`] (divergence, not noise).
//!
//! Where it judges: the command it sees is the command less the plan's feed-forward (a planned
//! manoeuvre is not a swing); nothing counts while the vehicle is reported on the ground nor
//! for [`GuardConfig::settle_s`] after it leaves it; the entries, the limit cycle and the
//! error's growth count only while the trajectory is tracked ([`GuardSample::tracking`]). A
//! take-off through a 100 ± 50 ms link swings the command by ≈ 1.3 m/s² and touches the tilt
//! limit a few times in its first two seconds on a law that then tracks within 0.2 m; the time
//! at the tilt limit and its run in a row count in every phase, so a law unstable from the
//! start is still caught in the climb.
//!
//! The ladder ([`GuardAction`]): the first trigger **degrades** to a safer law ([`safer_law`]:
//! `u_e` off, no prediction over the link, and the observer's bandwidth as the margin rule
//! allows for the lag it misses, the link's round trip as measured included); triggers count again only
//! [`GuardConfig::settle_s`] later and only on the steps flown since; the next one **holds**
//! (the daemon stops streaming and commands HOLD, then the end action). Nothing is ever
//! un-degraded in flight, and the switch keeps what the law has integrated (the observer's
//! estimates, the commands in flight, the lags identified: `FlightLaw::switch_to`).

use std::collections::VecDeque;

use serde::{Deserialize, Serialize};

use super::flight::{FlightLawConfig, OBSERVER_MARGIN};
use super::inner_loop::max_observer_bandwidth;
use super::oscillation::{
    LIMIT_CYCLE_FLUCT, detrend_kept, dominant_tone, moving_average_into, rms,
};
use super::{ControlError, ControllerKind};

/// How often the spectral and error-growth tests run (s of vehicle time).
pub const EVAL_PERIOD_S: f64 = 0.25;
/// The moving average the fluctuation is taken about (s), as in `report`.
pub const DETREND_S: f64 = 1.0;
/// An exit from the tilt limit shorter than this (s) is not a new entry
/// ([`GuardConfig::tilt_entries`]): one step of a 10 Hz loop.
pub const DEBOUNCE_S: f64 = 0.1;
/// The tone scan (Hz): from, to, step.
pub const SCAN_HZ: (f64, f64, f64) = (0.2, 5.0, 0.05);

/// The guard's thresholds (`[guard]` of the daemon's configuration). See the module docs for
/// where the defaults come from.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GuardConfig {
    /// Watch and act (false: nothing is measured, nothing done).
    pub enabled: bool,
    /// Sliding window (s): 3 s leaves 2 s after the 1 s detrend, ≈ 1.7 periods of the slowest
    /// limit cycle the loop has shown (0.85 Hz, issue 10).
    pub window_s: f64,
    /// Time at the tilt limit within the window that acts (s). It counts in every phase, the
    /// climb included, so it is what catches a law unstable from the take-off: the roughest
    /// stable flights measured (a take-off through a 100 ± 50 ms link, on every adp-sim model)
    /// spend ≤ 0.14 s of a 3 s window there; 0.3 s is twice that, and well under the outer
    /// loop's slowest time constant `1/K_p` (1 s).
    pub tilt_limited_s: f64,
    /// Separate entries into the tilt limit within the window that act.
    pub tilt_entries: u32,
    /// Time at the tilt limit in a row that holds, whatever the rung (s): issue 18's bound is
    /// 3 s; this leaves 1 s for the stream to stop and HOLD to engage.
    pub max_run_s: f64,
    /// After a degradation, the new law's grace before the triggers count again (s): the outer
    /// loop's slowest time constant `1/K_p`.
    pub settle_s: f64,
    /// Fluctuation of the horizontal command about its 1 s average (m/s² RMS) that, with one
    /// tone, is a limit cycle (`report`'s threshold).
    pub fluctuation: f64,
    /// Share of the fluctuation's power in the dominant tone for it to be a cycle.
    pub tone_share: f64,
    /// Fluctuation (m/s² RMS) that acts whatever its spectrum: twice [`Self::fluctuation`],
    /// ≈ 12° of tilt swinging.
    pub max_fluctuation: f64,
    /// Growth of the RMS position error from the window's first half to its second that acts.
    pub error_growth: f64,
    /// … when that error is above this (m): ten times the RMS of a nominal PX4 SITL flight.
    pub error_floor_m: f64,
}

impl Default for GuardConfig {
    fn default() -> Self {
        GuardConfig {
            enabled: true,
            window_s: 3.0,
            tilt_limited_s: 0.3,
            tilt_entries: 3,
            max_run_s: 2.0,
            settle_s: 1.0,
            fluctuation: LIMIT_CYCLE_FLUCT,
            tone_share: 0.5,
            max_fluctuation: 2.0 * LIMIT_CYCLE_FLUCT,
            error_growth: 2.0,
            error_floor_m: 2.0,
        }
    }
}

impl GuardConfig {
    /// Check every field; errors name it.
    pub fn validate(&self) -> Result<(), ControlError> {
        let check = |name: &'static str, value: f64, ok: bool, reason: &'static str| {
            if ok && value.is_finite() {
                Ok(())
            } else {
                Err(ControlError::OutOfRange {
                    name,
                    value,
                    reason,
                })
            }
        };
        let c = self;
        check(
            "guard.window_s",
            c.window_s,
            (2.0 * DETREND_S..=60.0).contains(&c.window_s),
            "must be in [2, 60] s (the 1 s detrend needs 2)",
        )?;
        check(
            "guard.tilt_limited_s",
            c.tilt_limited_s,
            c.tilt_limited_s > 0.0 && c.tilt_limited_s <= c.window_s,
            "must be > 0 and ≤ guard.window_s",
        )?;
        check(
            "guard.tilt_entries",
            c.tilt_entries as f64,
            c.tilt_entries >= 2,
            "must be ≥ 2 (a transient enters the limit once)",
        )?;
        check(
            "guard.max_run_s",
            c.max_run_s,
            c.max_run_s > c.tilt_limited_s,
            "must be > guard.tilt_limited_s",
        )?;
        check(
            "guard.settle_s",
            c.settle_s,
            c.settle_s >= 0.0,
            "must be ≥ 0",
        )?;
        check(
            "guard.fluctuation",
            c.fluctuation,
            c.fluctuation > 0.0,
            "must be > 0",
        )?;
        check(
            "guard.tone_share",
            c.tone_share,
            (0.0..=1.0).contains(&c.tone_share),
            "must be in [0, 1]",
        )?;
        check(
            "guard.max_fluctuation",
            c.max_fluctuation,
            c.max_fluctuation >= c.fluctuation,
            "must be ≥ guard.fluctuation",
        )?;
        check(
            "guard.error_growth",
            c.error_growth,
            c.error_growth > 1.0,
            "must be > 1",
        )?;
        check(
            "guard.error_floor_m",
            c.error_floor_m,
            c.error_floor_m > 0.0,
            "must be > 0",
        )
    }
}

/// One step as the guard sees it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GuardSample {
    /// The step (s, vehicle time).
    pub dt: f64,
    /// The horizontal command less the plan's feed-forward (the reference's acceleration and
    /// the lead on its jerk; m/s², ENU x and y), before the limits: what the feedback and the
    /// disturbance rejection ask for, not the plan's own manoeuvre.
    pub u_xy: [f64; 2],
    /// The allocation hit the tilt limit.
    pub tilt_limited: bool,
    /// The allocation hit a thrust limit.
    pub thrust_limited: bool,
    /// |position − reference| (m).
    pub error_m: f64,
    /// The vehicle is not reported on the ground. On the ground, and for
    /// [`GuardConfig::settle_s`] after it leaves it, the window's triggers do not count: a
    /// vehicle that cannot move yet makes the observer and the command swing through
    /// take-off, on every law (only the tilt limit's run in a row, `max_run_s`, counts there).
    pub airborne: bool,
    /// The step tracks the trajectory (not the climb to it, nor the end hover). The command's
    /// swing, the error's growth and the entries into the tilt limit are judged only there: a
    /// take-off through a long round trip swings and touches the limit for a second or two on
    /// a law that then tracks well, while an unstable law piles up time at the limit, which
    /// counts in every phase ([`GuardConfig::tilt_limited_s`], [`GuardConfig::max_run_s`]).
    pub tracking: bool,
}

/// Where the guard is on its ladder.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum GuardState {
    /// The configured law flies.
    #[default]
    Nominal,
    /// The safer law flies.
    Degraded,
    /// The guard asked for HOLD (the daemon stops streaming).
    Hold,
}

impl GuardState {
    /// The flight log's `guard` column: 0 nominal, 1 degraded, 2 hold.
    pub fn code(self) -> u8 {
        match self {
            GuardState::Nominal => 0,
            GuardState::Degraded => 1,
            GuardState::Hold => 2,
        }
    }
}

/// What the guard asks for.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum GuardAction {
    /// Fly the safer law ([`safer_law`]).
    Degrade,
    /// Stop streaming, HOLD, then the end action.
    Hold,
}

/// Which test fired.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Trigger {
    /// [`GuardConfig::tilt_limited_s`] of the window at the tilt limit.
    TiltLimited,
    /// [`GuardConfig::tilt_entries`] entries into the tilt limit in the window.
    TiltEntries,
    /// [`GuardConfig::max_run_s`] at the tilt limit in a row.
    TiltLimitedRun,
    /// A limit cycle without (much) saturation.
    LimitCycle,
    /// The position error grows.
    ErrorGrowth,
}

/// The window's figures when the guard acted.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Figures {
    /// Span analysed (s): the window, or what was flown since the last rung's grace.
    pub span_s: f64,
    /// Time at the tilt limit in it (s).
    pub tilt_limited_s: f64,
    /// Separate entries into the tilt limit in it.
    pub tilt_entries: u32,
    /// The run at the tilt limit in a row, up to now (s).
    pub run_s: f64,
    /// Share of the steps at a thrust limit.
    pub thrust_limited_share: f64,
    /// RMS of the horizontal command about its 1 s average (m/s²), NaN if the span is short.
    pub fluctuation: f64,
    /// The dominant tone (Hz), NaN if the span is short.
    pub dominant_hz: f64,
    /// Its peak amplitude in the command (m/s²).
    pub amplitude: f64,
    /// Its share of the fluctuation's power (0..1).
    pub tone_share: f64,
    /// RMS position error over the span's second half (m).
    pub error_m: f64,
    /// … over its first half's.
    pub error_growth: f64,
}

impl Default for Figures {
    fn default() -> Self {
        let nan = f64::NAN;
        Figures {
            span_s: 0.0,
            tilt_limited_s: 0.0,
            tilt_entries: 0,
            run_s: 0.0,
            thrust_limited_share: nan,
            fluctuation: nan,
            dominant_hz: nan,
            amplitude: nan,
            tone_share: nan,
            error_m: nan,
            error_growth: nan,
        }
    }
}

/// One rung of the ladder taken.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Decision {
    /// What to do.
    pub action: GuardAction,
    /// Why.
    pub trigger: Trigger,
    /// The guard's clock (s of steps fed since [`Guard::reset`]).
    pub t: f64,
    /// The window then.
    pub figures: Figures,
}

impl std::fmt::Display for Decision {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let g = &self.figures;
        let why = match self.trigger {
            Trigger::TiltLimited => "tilt-limited too long",
            Trigger::TiltEntries => "swinging into the tilt limit",
            Trigger::TiltLimitedRun => "tilt-limited too long in a row",
            Trigger::LimitCycle => "limit cycle",
            Trigger::ErrorGrowth => "position error growing",
        };
        write!(
            f,
            "{why}: {:.2} s of the last {:.1} s at the tilt limit ({} entries, {:.2} s in a row), \
             thrust-limited {:.0} % of the steps",
            g.tilt_limited_s,
            g.span_s,
            g.tilt_entries,
            g.run_s,
            100.0 * g.thrust_limited_share
        )?;
        if g.fluctuation.is_finite() {
            write!(
                f,
                "; command {:.2} m/s² RMS about its 1 s mean, tone {:.2} Hz of {:.1} m/s² \
                 ({:.0} %)",
                g.fluctuation,
                g.dominant_hz,
                g.amplitude,
                100.0 * g.tone_share
            )?;
        }
        if g.error_m.is_finite() {
            write!(
                f,
                "; error {:.2} m, ×{:.1} across the window",
                g.error_m, g.error_growth
            )?;
        }
        Ok(())
    }
}

#[derive(Clone, Copy, Debug)]
struct Sample {
    t: f64,
    dt: f64,
    u: [f64; 2],
    tilt: bool,
    thrust: bool,
    e: f64,
}

/// The guard. See the module docs.
#[derive(Clone, Debug)]
pub struct Guard {
    cfg: GuardConfig,
    state: GuardState,
    t: f64,
    run_s: f64,
    /// Steps before this time (guard clock) no longer count (the last rung's grace).
    gate: f64,
    next_eval: f64,
    window: VecDeque<Sample>,
    // Scratch for the spectral test (kept: no allocation once warm).
    ts: Vec<f64>,
    ux: Vec<f64>,
    uy: Vec<f64>,
    mx: Vec<f64>,
    my: Vec<f64>,
}

impl Guard {
    /// A guard with thresholds `cfg` (checked by [`GuardConfig::validate`]).
    pub fn new(cfg: &GuardConfig) -> Self {
        Guard {
            cfg: cfg.clone(),
            state: GuardState::Nominal,
            t: 0.0,
            run_s: 0.0,
            gate: f64::NEG_INFINITY,
            next_eval: 0.0,
            window: VecDeque::with_capacity(1024),
            ts: Vec::with_capacity(1024),
            ux: Vec::with_capacity(1024),
            uy: Vec::with_capacity(1024),
            mx: Vec::with_capacity(1024),
            my: Vec::with_capacity(1024),
        }
    }

    /// Forget the window (a new leg: its steps do not continue the last ones); the rung stays.
    pub fn restart_window(&mut self) {
        self.window.clear();
        self.run_s = 0.0;
        self.gate = self.gate.max(self.t);
    }

    /// Where the guard is.
    pub fn state(&self) -> GuardState {
        self.state
    }

    /// The thresholds.
    pub fn config(&self) -> &GuardConfig {
        &self.cfg
    }

    /// The guard's clock (s of steps fed).
    pub fn time(&self) -> f64 {
        self.t
    }

    /// Go straight to HOLD (the loop had no safer law to fly): the decision, re-issued.
    pub fn hold_instead(&mut self, d: &Decision) -> Decision {
        self.state = GuardState::Hold;
        Decision {
            action: GuardAction::Hold,
            ..*d
        }
    }

    /// Feed one step; a rung taken, if one is. Steps with a non-finite or non-positive `dt`
    /// are ignored; once at HOLD, or disabled, nothing more happens.
    pub fn step(&mut self, s: &GuardSample) -> Option<Decision> {
        if !self.cfg.enabled || self.state == GuardState::Hold || !(s.dt.is_finite() && s.dt > 0.0)
        {
            return None;
        }
        self.t += s.dt;
        let t = self.t;
        if !s.airborne {
            self.gate = self.gate.max(t + self.cfg.settle_s);
            self.next_eval = self.next_eval.max(self.gate);
        }
        let u = if s.u_xy.iter().all(|x| x.is_finite()) {
            s.u_xy
        } else {
            [0.0; 2]
        };
        self.window.push_back(Sample {
            t,
            dt: s.dt,
            u,
            tilt: s.tilt_limited,
            thrust: s.thrust_limited,
            e: if s.error_m.is_finite() {
                s.error_m
            } else {
                0.0
            },
        });
        let from = t - self.cfg.window_s;
        while self.window.front().is_some_and(|x| x.t <= from) {
            self.window.pop_front();
        }
        self.run_s = if s.tilt_limited {
            self.run_s + s.dt
        } else {
            0.0
        };
        let counting = t >= self.gate;
        let mut trigger = None;
        if self.run_s >= self.cfg.max_run_s {
            trigger = Some(Trigger::TiltLimitedRun);
        } else if counting && self.tilt_time() >= self.cfg.tilt_limited_s {
            trigger = Some(Trigger::TiltLimited);
        } else if counting
            && s.tracking
            && s.tilt_limited
            && self.tilt_entries() >= self.cfg.tilt_entries
        {
            trigger = Some(Trigger::TiltEntries);
        } else if counting && s.tracking && t >= self.next_eval {
            self.next_eval = t + EVAL_PERIOD_S;
            let g = self.figures();
            if g.span_s >= 2.0 * DETREND_S {
                let cycle =
                    g.fluctuation > self.cfg.fluctuation && g.tone_share >= self.cfg.tone_share;
                if cycle || g.fluctuation > self.cfg.max_fluctuation {
                    trigger = Some(Trigger::LimitCycle);
                } else if g.error_m > self.cfg.error_floor_m
                    && g.error_growth >= self.cfg.error_growth
                {
                    trigger = Some(Trigger::ErrorGrowth);
                }
            }
        }
        let trigger = trigger?;
        let action = match (self.state, trigger) {
            (GuardState::Nominal, t) if t != Trigger::TiltLimitedRun => GuardAction::Degrade,
            _ => GuardAction::Hold,
        };
        let figures = self.figures();
        match action {
            GuardAction::Degrade => {
                self.state = GuardState::Degraded;
                self.gate = t + self.cfg.settle_s;
                self.next_eval = self.gate;
            }
            GuardAction::Hold => self.state = GuardState::Hold,
        }
        Some(Decision {
            action,
            trigger,
            t,
            figures,
        })
    }

    /// The steps that count now: within the window and after the gate.
    fn counted(&self) -> impl Iterator<Item = &Sample> {
        let gate = self.gate;
        self.window.iter().filter(move |x| x.t >= gate)
    }

    /// Separate entries into the tilt limit among the steps that count (debounced).
    fn tilt_entries(&self) -> u32 {
        let (mut n, mut last_tilt) = (0u32, f64::NEG_INFINITY);
        for x in self.counted().filter(|x| x.tilt) {
            if x.t - x.dt - last_tilt > DEBOUNCE_S {
                n += 1;
            }
            last_tilt = x.t;
        }
        n
    }

    fn tilt_time(&self) -> f64 {
        self.counted().filter(|x| x.tilt).map(|x| x.dt).sum()
    }

    /// The window's figures now (the steps that count).
    pub fn figures(&mut self) -> Figures {
        let mut g = Figures {
            run_s: self.run_s,
            ..Figures::default()
        };
        let (mut n, mut thrust, mut span, mut tilt) = (0usize, 0usize, 0.0, 0.0);
        self.ts.clear();
        self.ux.clear();
        self.uy.clear();
        let gate = self.gate;
        for x in self.window.iter().filter(|x| x.t >= gate) {
            n += 1;
            thrust += x.thrust as usize;
            span += x.dt;
            if x.tilt {
                tilt += x.dt;
            }

            self.ts.push(x.t);
            self.ux.push(x.u[0]);
            self.uy.push(x.u[1]);
        }
        g.span_s = span;
        g.tilt_limited_s = tilt;
        g.tilt_entries = self.tilt_entries();
        if n == 0 {
            return g;
        }
        g.thrust_limited_share = thrust as f64 / n as f64;
        // Error growth: the RMS of |e| over the span's second half against its first.
        let (t0, t1) = (self.ts[0], self.ts[n - 1]);
        let mid = 0.5 * (t0 + t1);
        let counted = || self.window.iter().filter(|x| x.t >= gate);
        let early = rms(counted().filter(|x| x.t < mid).map(|x| x.e));
        let late = rms(counted().filter(|x| x.t >= mid).map(|x| x.e));
        g.error_m = late;
        g.error_growth = late / early.max(1e-3);
        if t1 - t0 < 2.0 * DETREND_S || n < 10 {
            return g;
        }
        // Fluctuation about the centred 1 s average, the half-window at each end left out.
        moving_average_into(&self.ts, &self.ux, DETREND_S, &mut self.mx);
        moving_average_into(&self.ts, &self.uy, DETREND_S, &mut self.my);
        let mut k = 0;
        for i in 0..n {
            if self.ts[i] - t0 >= DETREND_S / 2.0 && t1 - self.ts[i] >= DETREND_S / 2.0 {
                self.ts[k] = self.ts[i];
                self.ux[k] = self.ux[i] - self.mx[i];
                self.uy[k] = self.uy[i] - self.my[i];
                k += 1;
            }
        }
        let (ts, fx, fy) = (&self.ts[..k], &self.ux[..k], &self.uy[..k]);
        g.fluctuation = rms(fx.iter().zip(fy).map(|(a, b)| (a * a + b * b).sqrt()));
        let (f, a) = dominant_tone(ts, fx, fy, SCAN_HZ, |_, _| {});
        g.dominant_hz = f;
        g.amplitude = a / detrend_kept(f, DETREND_S);
        // A tone of (quadrature) amplitude a carries a²/2 of the power; the fluctuation's
        // power is its mean square (1 for one pure tone, at any window length).
        g.tone_share = if g.fluctuation > 0.0 {
            (a * a / 2.0 / (g.fluctuation * g.fluctuation)).min(1.0)
        } else {
            0.0
        };
        g
    }
}

/// The first rung's law ([`safer_law`]): the flight law, and whether it still predicts over
/// the link.
#[derive(Clone, Debug, PartialEq)]
pub struct SaferLaw {
    /// `u_e` off, the observer's bandwidth capped.
    pub law: FlightLawConfig,
    /// Predict over the link's round trip (`control.compensate_delay`): never, once degraded.
    pub compensate_delay: bool,
    /// What changed, in words (empty: nothing to take away).
    pub changed: Vec<String>,
}

/// The first rung's law: `cfg` with `u_e` off (the DR law on the configured gains, whose
/// margin `control::inner_loop` analyses), no prediction over the link, and the observer's
/// bandwidth capped by the margin rule ([`max_observer_bandwidth`], [`OBSERVER_MARGIN`]) for
/// the lag its input misses plus the link's round trip `round_trip_s` as measured (s; `None`
/// or not finite: none measured).
///
/// The delay compensation goes (when `compensated`) because it rests on models: of the link
/// (the round trip, the jitter it corrects per sample), and of the inner loop it predicts
/// through. A loop gone bad with it on is a loop whose models did not hold, so the safer law
/// relies on neither and takes the margin for the whole round trip instead. Measured on PX4
/// SITL through a 100 ± 50 ms FIFO link (docs/faults.md): keeping the prediction and capping
/// w0 for the round trip flew 0.71–0.83 m; dropping it, 0.58–0.60 m.
pub fn safer_law(cfg: &FlightLawConfig, round_trip_s: Option<f64>, compensated: bool) -> SaferLaw {
    let mut law = cfg.clone();
    let mut changed = Vec::new();
    if law.controller.kind != ControllerKind::Dr {
        law.controller.kind = ControllerKind::Dr;
        changed.push("u_e off".to_string());
    }
    let rt = round_trip_s
        .filter(|r| r.is_finite())
        .map_or(0.0, |r| r.max(0.0));
    if compensated {
        changed.push(format!(
            "delay compensation off (round trip {:.0} ms)",
            rt * 1e3
        ));
    }
    let lag = cfg.residual_lag_s() + rt;
    let flown = cfg.bandwidth().flown();
    let cap = max_observer_bandwidth(lag, OBSERVER_MARGIN);
    if cap < flown * 0.99 {
        law.controller.w0 = cap;
        changed.push(format!(
            "observer w0 {flown:.1} → {cap:.1} rad/s (margin rule for {:.0} ms of lag)",
            lag * 1e3
        ));
    }
    SaferLaw {
        law,
        compensate_delay: false,
        changed,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample(dt: f64, u: [f64; 2], tilt: bool, e: f64) -> GuardSample {
        GuardSample {
            dt,
            u_xy: u,
            tilt_limited: tilt,
            thrust_limited: false,
            error_m: e,
            airborne: true,
            tracking: true,
        }
    }

    #[test]
    fn defaults_are_valid_and_bad_values_are_named() {
        GuardConfig::default().validate().unwrap();
        let c = GuardConfig {
            max_run_s: 0.1,
            ..GuardConfig::default()
        };
        assert!(format!("{}", c.validate().unwrap_err()).contains("guard.max_run_s"));
        let c = GuardConfig {
            window_s: f64::NAN,
            ..GuardConfig::default()
        };
        assert!(format!("{}", c.validate().unwrap_err()).contains("guard.window_s"));
    }

    #[test]
    fn a_smooth_manoeuvre_with_short_saturations_never_triggers() {
        let mut g = Guard::new(&GuardConfig::default());
        let dt = 0.01;
        for k in 0..6000 {
            let t = k as f64 * dt;
            // 0.2 s at the limit every 5 s (transients), a slow manoeuvre, small noise
            let tilt = (t % 5.0) < 0.2;
            let u = [2.0 * (0.3 * t).sin() + 0.05 * (37.0 * t).sin(), 0.0];
            assert_eq!(g.step(&sample(dt, u, tilt, 0.2)), None, "t = {t}");
        }
        assert_eq!(g.state(), GuardState::Nominal);
    }

    #[test]
    fn a_bang_bang_cycle_degrades_within_a_second_then_holds() {
        let mut g = Guard::new(&GuardConfig::default());
        let dt = 0.01;
        let mut taken = Vec::new();
        let mut first_tilt = None;
        for k in 0..1000 {
            let t = k as f64 * dt;
            let w = 2.0 * std::f64::consts::PI * 0.85 * t;
            let u = [8.0 * w.sin(), 0.0];
            // at the limit while |u| > 5 (≈ 60 % of the time)
            let tilt = u[0].abs() > 5.0 && t > 2.0;
            if tilt && first_tilt.is_none() {
                first_tilt = Some(t);
            }
            if let Some(d) = g.step(&sample(dt, if t > 2.0 { u } else { [0.0; 2] }, tilt, 0.5)) {
                taken.push(d);
            }
        }
        assert_eq!(taken.len(), 2, "{taken:?}");
        let t0 = first_tilt.unwrap();
        assert_eq!(taken[0].action, GuardAction::Degrade);
        assert_eq!(taken[0].trigger, Trigger::TiltLimited);
        assert!(taken[0].t - t0 < 1.5, "{} vs {t0}", taken[0].t);
        assert_eq!(taken[1].action, GuardAction::Hold);
        assert!(taken[1].t - taken[0].t < 2.5, "{taken:?}");
        assert_eq!(g.state(), GuardState::Hold);
        // at HOLD nothing more happens
        assert_eq!(g.step(&sample(dt, [9.0, 0.0], true, 5.0)), None);
        assert!(format!("{}", taken[0]).contains("at the tilt limit"));
    }

    #[test]
    fn an_unsaturated_tone_is_a_limit_cycle_and_growth_is_divergence() {
        let mut g = Guard::new(&GuardConfig::default());
        let dt = 0.01;
        let mut d = None;
        for k in 0..600 {
            let t = k as f64 * dt;
            let w = 2.0 * std::f64::consts::PI * 1.2 * t;
            d = d.or(g.step(&sample(dt, [3.0 * w.sin(), 3.0 * w.cos()], false, 0.3)));
        }
        let d = d.expect("a limit cycle");
        assert_eq!(d.trigger, Trigger::LimitCycle, "{d}");
        assert!((d.figures.dominant_hz - 1.2).abs() < 0.1, "{d}");
        assert!((d.figures.amplitude - 3.0 * 2f64.sqrt()).abs() < 0.6, "{d}");
        assert!(d.figures.tone_share > 0.8, "{d}");

        let mut g = Guard::new(&GuardConfig::default());
        let mut d = None;
        for k in 0..1000 {
            let t = k as f64 * dt;
            d = d.or(g.step(&sample(dt, [0.0; 2], false, 0.1 * (0.8 * t).exp())));
        }
        let d = d.expect("divergence");
        assert_eq!(d.trigger, Trigger::ErrorGrowth, "{d}");
        assert!(d.figures.error_m > 2.0);
    }

    #[test]
    fn the_swing_of_a_take_off_counts_only_once_airborne_and_settled() {
        // The same 1.2 Hz swing as above, on the ground for its first 3 s: nothing counts
        // there; once airborne, it is judged after settle_s and a full window's span.
        let cfg = GuardConfig::default();
        let mut g = Guard::new(&cfg);
        let dt = 0.01;
        let mut d = None;
        for k in 0..900 {
            let t = k as f64 * dt;
            let w = 2.0 * std::f64::consts::PI * 1.2 * t;
            let mut s = sample(dt, [3.0 * w.sin(), 3.0 * w.cos()], false, 0.3);
            s.airborne = t >= 3.0;
            if let Some(x) = g.step(&s) {
                d = d.or(Some((t, x)));
            }
        }
        let (t, d) = d.expect("judged once airborne");
        assert_eq!(d.trigger, Trigger::LimitCycle, "{d}");
        let earliest = 3.0 + cfg.settle_s + 2.0 * DETREND_S;
        assert!(
            t >= earliest - 1e-6 && t < earliest + 0.5,
            "judged at {t:.2} s"
        );
        // A run at the tilt limit counts on the ground too.
        let mut g = Guard::new(&cfg);
        let mut held = None;
        for _ in 0..400 {
            let mut s = sample(dt, [0.0; 2], true, 0.3);
            s.airborne = false;
            held = held.or(g.step(&s));
        }
        assert_eq!(held.expect("held").trigger, Trigger::TiltLimitedRun);
    }

    #[test]
    fn three_swings_into_the_limit_act_and_a_flicker_is_one_entry() {
        let mut g = Guard::new(&GuardConfig::default());
        let dt = 0.01;
        let mut d = None;
        // 50 ms at the limit every 0.5 s (too little time for tilt_limited_s)
        for k in 0..300 {
            let t = k as f64 * dt;
            d = d.or(g.step(&sample(dt, [0.0; 2], (t % 0.5) < 0.05, 0.1)));
        }
        let d = d.expect("swings");
        assert_eq!(d.trigger, Trigger::TiltEntries, "{d}");
        assert!((d.t - 1.01).abs() < 0.02, "{}", d.t);
        // one step off the limit now and then is the same entry (0.22 s at the limit: under
        // tilt_limited_s)
        let mut g = Guard::new(&GuardConfig::default());
        for k in 0..30 {
            assert!(g.step(&sample(dt, [0.0; 2], k % 4 != 0, 0.1)).is_none());
        }
        assert_eq!(g.figures().tilt_entries, 1);
    }

    #[test]
    fn a_run_at_the_limit_holds_even_within_the_grace_and_disabled_does_nothing() {
        let cfg = GuardConfig {
            settle_s: 10.0,
            ..GuardConfig::default()
        };
        let mut g = Guard::new(&cfg);
        let mut taken = Vec::new();
        for _ in 0..300 {
            taken.extend(g.step(&sample(0.01, [9.0, 0.0], true, 1.0)));
        }
        assert_eq!(taken.len(), 2);
        assert_eq!(taken[1].trigger, Trigger::TiltLimitedRun);
        assert!((taken[1].t - 2.0).abs() < 0.011, "{}", taken[1].t);
        let mut off = Guard::new(&GuardConfig {
            enabled: false,
            ..GuardConfig::default()
        });
        for _ in 0..300 {
            assert!(off.step(&sample(0.01, [9.0, 0.0], true, 1.0)).is_none());
        }
        // bad dt is ignored
        let mut g = Guard::new(&GuardConfig::default());
        assert!(g.step(&sample(f64::NAN, [9.0, 0.0], true, 1.0)).is_none());
        assert_eq!(g.time(), 0.0);
    }

    #[test]
    fn the_safer_law_drops_u_e_and_caps_the_bandwidth_for_the_lag_measured() {
        let cfg = FlightLawConfig::daemon_defaults();
        let safe = safer_law(&cfg, None, false);
        assert_eq!(safe.law.controller.kind, ControllerKind::Dr);
        assert_eq!(safe.changed, vec!["u_e off".to_string()]);
        assert!(!safe.compensate_delay);
        // a 200 ms round trip the law misses caps w0 below the configured 10
        let safe = safer_law(&cfg, Some(0.2), false);
        assert!(safe.law.controller.w0 < 5.0, "{}", safe.law.controller.w0);
        assert_eq!(safe.changed.len(), 2, "{:?}", safe.changed);
        let again = safer_law(&safe.law, Some(0.2), false);
        assert!(again.changed.is_empty(), "{:?}", again.changed);
        assert_eq!(again.law, safe.law);
        assert!(super::super::FlightLaw::new(&safe.law).is_ok());
        // not a number measured: no lag added
        assert_eq!(safer_law(&cfg, Some(f64::NAN), false).changed.len(), 1);
    }

    #[test]
    fn a_compensated_law_degrades_to_no_prediction_and_the_margin_for_the_round_trip() {
        let cfg = FlightLawConfig::daemon_defaults();
        // The same 200 ms round trip, predicted over before: the prediction goes, and the
        // observer gets the margin the uncompensated law gets.
        let safe = safer_law(&cfg, Some(0.2), true);
        assert!(!safe.compensate_delay);
        assert_eq!(safe.law, safer_law(&cfg, Some(0.2), false).law);
        assert!(
            safe.changed
                .iter()
                .any(|c| c == "delay compensation off (round trip 200 ms)"),
            "{:?}",
            safe.changed
        );
        // Compensated but nothing measured yet: the prediction still goes.
        let safe = safer_law(&cfg, None, true);
        assert!(
            safe.changed
                .iter()
                .any(|c| c.starts_with("delay compensation off"))
        );
    }
}
