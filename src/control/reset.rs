//! Estimator resets: when the vehicle's position *estimate* jumps while the vehicle does not
//! (an EKF reset to GPS, a lane switch, a glitch rejected and then accepted), and the
//! re-anchoring that keeps the flown path continuous. Sans-IO, stepped with the vehicle's
//! timestamps.
//!
//! A reset is a step of the reported position that the reported velocity does not explain:
//! between two samples `dt` apart the position moves by the trapezoid of the two velocities,
//! `p_k − p_{k−1} = ½ (v_{k−1} + v_k) dt`, exact for constant acceleration and within
//! `J dt³ / 12` for a jerk bounded by `J`. The unexplained part `d` is noise of a few cm on a
//! continuous estimate; a reset adds its whole delta in one sample. A step is taken as a reset
//! when `|d|` exceeds [`ResetConfig::min_step_m`] and `k` times the noise measured on the
//! samples before (plus the jerk term), or a smaller floor
//! ([`ResetConfig::hinted_min_step_m`]) within [`ResetConfig::hint_window_s`] of the autopilot
//! saying so: ODOMETRY's `reset_counter` changed, or a hint (ArduPilot's "EKF3 lane switch",
//! EKF_STATUS_REPORT's GPS-glitch flag rising). A counter change with no step above the floor
//! is still counted (a reset smaller than the noise), with no shift.
//!
//! Re-anchoring: the law flies on `x − offset`, `offset` the sum of the deltas. That is the
//! same as shifting the plan by every delta, and with it everything the law has integrated in
//! absolute position (the observer's estimate, the lead filter, the delay predictor's
//! history): none of them sees the jump, so the command does not jump and the vehicle's true
//! path stays on the plan. What the detector cannot see is a glitch the estimator fuses
//! slowly (a drift of the estimate over seconds, explained by its velocity): that is followed.

use super::{MeasuredState, Vec3};

/// Tuning of [`ResetDetector`]; [`Default`] is what the daemon uses.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ResetConfig {
    /// Smallest unexplained step taken as a reset without a word from the autopilot (m).
    pub min_step_m: f64,
    /// Smallest one with the autopilot's word (m).
    pub hinted_min_step_m: f64,
    /// Multiple of the measured noise (RMS of the unexplained step) a step must exceed.
    pub noise_k: f64,
    /// The jerk a real vehicle's estimate may have between two samples (m/s³).
    pub max_jerk: f64,
    /// How long after (or before) the autopilot's word a step is taken as its reset (s).
    pub hint_window_s: f64,
    /// Longest gap between samples across which steps are judged (s); longer gaps restart.
    pub max_gap_s: f64,
}

impl Default for ResetConfig {
    fn default() -> Self {
        ResetConfig {
            min_step_m: 0.5,
            hinted_min_step_m: 0.05,
            noise_k: 8.0,
            max_jerk: 100.0,
            hint_window_s: 1.0,
            max_gap_s: 1.0,
        }
    }
}

/// What said there was a reset.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ResetSource {
    /// ODOMETRY's `reset_counter` changed (PX4).
    Counter,
    /// The autopilot hinted at it (ArduPilot: lane switch, GPS-glitch flag) and the step came.
    Hint,
    /// Only the step: a position jump the velocity does not explain.
    Step,
}

impl ResetSource {
    /// Lower-case name (log, summary).
    pub fn as_str(self) -> &'static str {
        match self {
            ResetSource::Counter => "reset_counter",
            ResetSource::Hint => "autopilot hint",
            ResetSource::Step => "position step",
        }
    }
}

/// One estimator reset.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Reset {
    /// Vehicle time of the first sample after it (s).
    pub t_s: f64,
    /// The jump of the estimate (m, ENU): the offset grew by this much.
    pub delta: Vec3,
    /// What said so.
    pub source: ResetSource,
    /// The offset after it (m, ENU).
    pub offset: Vec3,
}

/// Finds resets in a stream of position estimates and keeps the re-anchoring offset.
#[derive(Clone, Debug)]
pub struct ResetDetector {
    cfg: ResetConfig,
    prev: Option<(f64, MeasuredState)>,
    /// Mean square of the unexplained step on continuous samples (m²).
    noise_sq: f64,
    noise_n: u32,
    counter: Option<u8>,
    /// The autopilot's word: until when it is in force, and which.
    pending: Option<(f64, ResetSource)>,
    /// When the last reset was found (for attributing a late counter to it).
    last_reset_t: Option<f64>,
    offset: Vec3,
    count: u32,
    last: Option<Reset>,
}

impl ResetDetector {
    /// A detector with `cfg`, no offset.
    pub fn new(cfg: ResetConfig) -> Self {
        Self {
            cfg,
            prev: None,
            noise_sq: 0.0,
            noise_n: 0,
            counter: None,
            pending: None,
            last_reset_t: None,
            offset: Vec3::zeros(),
            count: 0,
            last: None,
        }
    }

    /// The re-anchoring offset (m, ENU): subtract it from the reported position.
    pub fn offset(&self) -> Vec3 {
        self.offset
    }

    /// Resets found so far.
    pub fn count(&self) -> u32 {
        self.count
    }

    /// The latest reset (its source upgraded to [`ResetSource::Counter`] when the counter
    /// came just after the step).
    pub fn last(&self) -> Option<Reset> {
        self.last
    }

    /// The RMS of the unexplained step on continuous samples (m).
    pub fn noise_m(&self) -> f64 {
        self.noise_sq.sqrt()
    }

    /// `x` re-anchored: its position less the offset.
    pub fn anchored(&self, x: &MeasuredState) -> MeasuredState {
        MeasuredState {
            p: x.p - self.offset,
            v: x.v,
        }
    }

    /// The autopilot said something that comes with a reset (a lane switch, a GPS-glitch flag
    /// rising) at vehicle time `t_s`.
    pub fn hint(&mut self, t_s: f64) {
        if self.recent_reset(t_s) {
            return;
        }
        if !matches!(self.pending, Some((_, ResetSource::Counter))) {
            self.pending = Some((t_s + self.cfg.hint_window_s, ResetSource::Hint));
        }
    }

    fn recent_reset(&self, t_s: f64) -> bool {
        self.last_reset_t
            .is_some_and(|t| (t_s - t).abs() <= self.cfg.hint_window_s)
    }

    /// The reset counter the autopilot reports (ODOMETRY) at vehicle time `t_s`. A change
    /// just after a step already taken as a reset is that reset (its source becomes
    /// [`ResetSource::Counter`]: the two streams need not arrive in order); otherwise a step
    /// is awaited over the window ([`Self::observe`]).
    pub fn counter(&mut self, t_s: f64, counter: u8) {
        let changed = self.counter.is_some_and(|c| c != counter);
        self.counter = Some(counter);
        if !changed {
            return;
        }
        if self.recent_reset(t_s) {
            if let Some(l) = &mut self.last {
                l.source = ResetSource::Counter;
            }
        } else {
            self.pending = Some((t_s + self.cfg.hint_window_s, ResetSource::Counter));
        }
    }

    /// A fresh estimate `x` (ENU, as reported) at vehicle time `t_s`: the reset it shows, if
    /// any (the offset is updated before returning). Non-finite input is ignored.
    pub fn observe(&mut self, t_s: f64, x: &MeasuredState) -> Option<Reset> {
        if !x.is_finite() || !t_s.is_finite() {
            return None;
        }
        let expired = self.expire(t_s);
        let Some((t0, x0)) = self.prev else {
            self.prev = Some((t_s, *x));
            return expired;
        };
        let dt = t_s - t0;
        if dt <= 0.0 {
            return expired;
        }
        self.prev = Some((t_s, *x));
        if dt > self.cfg.max_gap_s {
            return expired;
        }
        let d = x.p - x0.p - (x0.v + x.v) * (0.5 * dt);
        let floor = match self.pending {
            Some(_) => self.cfg.hinted_min_step_m,
            None => self.cfg.min_step_m,
        };
        let threshold =
            floor.max(self.cfg.noise_k * self.noise_m() + self.cfg.max_jerk * dt.powi(3) / 12.0);
        let n = d.norm();
        if n > threshold {
            let source = self.pending.take().map_or(ResetSource::Step, |(_, s)| s);
            return Some(self.found(t_s, d, source));
        }
        // Noise: a running mean square, forgetting over about 200 samples.
        self.noise_n = (self.noise_n + 1).min(200);
        self.noise_sq += (n * n - self.noise_sq) / self.noise_n as f64;
        expired
    }

    fn found(&mut self, t_s: f64, delta: Vec3, source: ResetSource) -> Reset {
        self.offset += delta;
        self.count += 1;
        self.last_reset_t = Some(t_s);
        let r = Reset {
            t_s,
            delta,
            source,
            offset: self.offset,
        };
        self.last = Some(r);
        r
    }

    /// A counter change whose window ran out without a step: counted, no shift.
    fn expire(&mut self, t_s: f64) -> Option<Reset> {
        match self.pending {
            Some((until, source)) if t_s > until => {
                self.pending = None;
                (source == ResetSource::Counter)
                    .then(|| self.found(t_s, Vec3::zeros(), ResetSource::Counter))
            }
            _ => None,
        }
    }
}

impl Default for ResetDetector {
    fn default() -> Self {
        Self::new(ResetConfig::default())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::control::testutil::lcg;
    use crate::control::{PaperTrajectory, Reference};

    /// Samples of a reference flown exactly, with estimate noise `sp` (m) and `sv` (m/s), at
    /// `hz`, for `secs`, time-scaled by `speed` (faster flight, same path).
    fn flight(
        hz: f64,
        secs: f64,
        speed: f64,
        sp: f64,
        sv: f64,
        seed: u64,
    ) -> Vec<(f64, MeasuredState)> {
        let r = PaperTrajectory::default();
        let mut s = seed;
        let n = (secs * hz) as usize;
        (0..n)
            .map(|k| {
                let t = k as f64 / hz;
                let q = r.sample(t * speed);
                let noise = |s: &mut u64, a: f64| Vec3::new(lcg(s), lcg(s), lcg(s)) * a;
                let x = MeasuredState {
                    p: q.p + noise(&mut s, sp),
                    v: q.v * speed + noise(&mut s, sv),
                };
                (t, x)
            })
            .collect()
    }

    #[test]
    fn no_false_positive_on_aggressive_continuous_flight() {
        // The paper trajectory at 1×, 2× and 3× its speed (up to ≈ 3× its acceleration),
        // 10–100 Hz, with estimate noise up to 5 cm and 0.2 m/s (uniform, i.e. peaks).
        let mut worst: f64 = 0.0;
        for hz in [10.0, 20.0, 50.0, 100.0] {
            for speed in [1.0, 2.0, 3.0] {
                for (sp, sv) in [(0.0, 0.0), (0.02, 0.05), (0.05, 0.2)] {
                    for seed in 1..4 {
                        let mut d = ResetDetector::default();
                        for (t, x) in flight(hz, 40.0, speed, sp, sv, seed) {
                            let r = d.observe(t, &x);
                            assert!(
                                r.is_none(),
                                "false reset {r:?} at {hz} Hz ×{speed} noise {sp}/{sv}"
                            );
                        }
                        worst = worst.max(d.noise_m());
                    }
                }
            }
        }
        assert!(worst < 0.1, "noise {worst}");
    }

    #[test]
    fn a_step_of_a_metre_or_more_is_found_with_its_delta_and_re_anchored() {
        for hz in [10.0, 20.0, 50.0, 100.0] {
            for (sp, sv) in [(0.0, 0.0), (0.02, 0.05), (0.05, 0.2)] {
                for (k, step) in [
                    Vec3::new(0.0, 1.0, 0.0),
                    Vec3::new(-0.8, 0.6, 0.0),
                    Vec3::new(0.0, 33.0, 0.0),
                    Vec3::new(0.0, 0.0, -1.2),
                ]
                .into_iter()
                .enumerate()
                {
                    let mut d = ResetDetector::default();
                    let samples = flight(hz, 30.0, 2.0, sp, sv, 7 + k as u64);
                    let at = samples.len() / 2;
                    let mut found = Vec::new();
                    for (i, (t, mut x)) in samples.into_iter().enumerate() {
                        if i >= at {
                            x.p += step;
                        }
                        if let Some(r) = d.observe(t, &x) {
                            found.push((i, r));
                        }
                    }
                    assert_eq!(found.len(), 1, "{hz} Hz {sp}/{sv} {step:?}: {found:?}");
                    let (i, r) = found[0];
                    assert_eq!(i, at);
                    assert_eq!(r.source, ResetSource::Step);
                    // The delta is the step within the estimate's noise.
                    assert!((r.delta - step).norm() < 3.0 * sp + sv / hz + 0.01, "{r:?}");
                    assert_eq!(d.offset(), r.delta);
                }
            }
        }
    }

    #[test]
    fn the_counter_lowers_the_floor_and_a_lone_counter_is_counted() {
        let samples = flight(50.0, 20.0, 1.0, 0.005, 0.01, 3);
        let step = Vec3::new(0.2, 0.0, 0.0);
        // 20 cm: below the unhinted floor, seen with the counter (before or after the step).
        for counter_at in [490usize, 500, 510] {
            let mut d = ResetDetector::default();
            let mut found = Vec::new();
            for (i, (t, mut x)) in samples.iter().copied().enumerate() {
                d.counter(t, if i >= counter_at { 1 } else { 0 });
                if i >= 500 {
                    x.p += step;
                }
                if let Some(r) = d.observe(t, &x) {
                    found.push(r);
                }
            }
            if counter_at <= 500 {
                assert_eq!(found.len(), 1, "{found:?}");
                assert_eq!(found[0].source, ResetSource::Counter);
                assert!((found[0].delta - step).norm() < 0.05);
            } else {
                // The counter came after the step was flown through unseen: counted, no shift.
                assert_eq!(found.len(), 1, "{found:?}");
                assert_eq!(found[0].delta, Vec3::zeros());
            }
        }
        // Without the counter, 20 cm is not a reset.
        let mut d = ResetDetector::default();
        for (i, (t, mut x)) in samples.iter().copied().enumerate() {
            if i >= 500 {
                x.p += step;
            }
            assert!(d.observe(t, &x).is_none());
        }
        // A counter right after a large step found by itself is the same reset.
        let mut d = ResetDetector::default();
        let mut n = 0;
        for (i, (t, mut x)) in samples.iter().copied().enumerate() {
            d.counter(t, if i >= 502 { 1 } else { 0 });
            if i >= 500 {
                x.p += Vec3::new(0.0, 10.0, 0.0);
            }
            n += d.observe(t, &x).is_some() as u32;
        }
        assert_eq!((n, d.count()), (1, 1));
        assert_eq!(d.last().map(|r| r.source), Some(ResetSource::Counter));
    }

    #[test]
    fn gaps_duplicates_and_bad_input_are_not_resets() {
        let mut d = ResetDetector::default();
        let samples = flight(50.0, 10.0, 1.0, 0.0, 0.0, 1);
        for (i, (t, x)) in samples.iter().enumerate() {
            // A 2 s hole in the stream: the vehicle moved, judged as no reset.
            if (200..300).contains(&i) {
                continue;
            }
            assert!(d.observe(*t, x).is_none());
            assert!(d.observe(*t, x).is_none(), "duplicate");
        }
        let bad = MeasuredState {
            p: Vec3::new(f64::NAN, 0.0, 0.0),
            v: Vec3::zeros(),
        };
        assert!(d.observe(11.0, &bad).is_none());
        assert_eq!(d.count(), 0);
        // A hint with a step: attributed to the hint.
        let mut d = ResetDetector::default();
        for (i, (t, mut x)) in samples.iter().copied().enumerate() {
            if i == 100 {
                d.hint(t);
            }
            if i >= 110 {
                x.p.z += 0.3;
            }
            if let Some(r) = d.observe(t, &x) {
                assert_eq!(r.source, ResetSource::Hint);
            }
        }
        assert_eq!(d.count(), 1);
        let x = MeasuredState {
            p: Vec3::new(1.0, 2.0, 3.3),
            v: Vec3::zeros(),
        };
        assert!((d.anchored(&x).p - Vec3::new(1.0, 2.0, 3.0)).norm() < 0.01);
    }
}
