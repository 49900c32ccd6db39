//! Delay compensation: a Smith-style prediction of the state over the link's round trip.
//!
//! Over a link with a total delay `D` (telemetry down + setpoint up), the measurement `x(t_m)`
//! reaches the controller `D_down` late, and the command computed from it acts `D_up` later
//! still: the law should act on `x(t_m + D)`, not on `x(t_m)`. What happens over
//! `[t_m, t_m + D]` is known but for the disturbance: the inner loop keeps following the
//! commands already sent (the last `D` seconds of them are "in flight": sent, not yet seen in
//! the telemetry), and the disturbance is what the observer estimates. So, per axis
//! ([`predict`]):
//!
//! ```text
//!   v(t_m + D) = v + ∫₀ᴰ (a(τ) + δ̂ + δ̂̇ τ) dτ,    p(t_m + D) = p + ∫₀ᴰ v,
//!   T ȧ = c(τ) − a,   a(0) = the acceleration applied at t_m (from the measured attitude),
//! ```
//!
//! with `c(τ)` the command acting at `τ`: with one command per measurement, the one sent `k`
//! steps ago acts over `[D − S_k, D − S_{k−1}]` (`S_k` the sum of the last `k` step lengths),
//! whatever the split of `D` between the two directions. The inner loop is a first-order lag per
//! axis: horizontally the attitude loop's, vertically the motors', both identified in flight
//! from what the bridge commanded and what it measured ([`LagEstimator`]; until identified, or
//! with `control.identify_lag = false`, `vehicle.attitude_lag_s` on every axis). Integrated
//! exactly, piece by piece. The observer keeps stepping on the measurement (its input, the measured attitude, is
//! delayed alike, so the two stay consistent); only the law's error uses the prediction, with the
//! reference at `t_m + D` ([`super::FlightLaw::step_delayed`]).
//!
//! ENU, SI units; no allocation per step (the history is preallocated and bounded).

use std::collections::VecDeque;

use super::{Vec3, all_finite3};

/// Longest delay compensated (s); longer ones are clamped.
pub const MAX_DELAY_S: f64 = 0.5;
/// Commands remembered (1024: 0.5 s of them up to a 2 kHz loop).
pub const HISTORY: usize = 1024;

/// One command sent.
#[derive(Clone, Copy, Debug)]
struct Sent {
    /// The acceleration it commands (m/s², net of gravity).
    a: Vec3,
    /// Its collective thrust (N).
    thrust_n: f64,
    /// The length of the step it was computed at (s).
    dt: f64,
}

/// The commands sent, newest first.
#[derive(Clone, Debug)]
pub struct CommandHistory {
    cmds: VecDeque<Sent>,
    span: f64,
}

impl Default for CommandHistory {
    fn default() -> Self {
        Self::new()
    }
}

impl CommandHistory {
    /// Empty, with room for [`HISTORY`] commands.
    pub fn new() -> Self {
        Self {
            cmds: VecDeque::with_capacity(HISTORY),
            span: 0.0,
        }
    }

    /// Forget everything (a new flight).
    pub fn clear(&mut self) {
        self.cmds.clear();
        self.span = 0.0;
    }

    /// The command `c` (m/s²) with collective `thrust_n` (N), sent at a step of length `dt`
    /// (s). Non-finite ones are skipped.
    pub fn push(&mut self, c: Vec3, thrust_n: f64, dt: f64) {
        if !(all_finite3(&c) && thrust_n.is_finite() && dt.is_finite() && dt > 0.0) {
            return;
        }
        self.cmds.push_front(Sent { a: c, thrust_n, dt });
        self.span += dt;
        // Keep a little more than the longest horizon.
        while self.cmds.len() > HISTORY
            || (self.cmds.len() > 1
                && self.span - self.cmds.back().map_or(0.0, |c| c.dt) > 2.0 * MAX_DELAY_S)
        {
            if let Some(c) = self.cmds.pop_back() {
                self.span -= c.dt;
            }
        }
    }

    /// The command sent about `age_s` ago (the newest is 0 s old, the one before it was sent
    /// one step length earlier, …), or the oldest one known: `(acceleration, thrust N)`.
    pub fn sent_ago(&self, age_s: f64) -> Option<(Vec3, f64)> {
        let mut age = 0.0;
        let mut found = None;
        for c in &self.cmds {
            found = Some((c.a, c.thrust_n));
            // The next one is `c.dt` older: stop at the nearest.
            if age + 0.5 * c.dt >= age_s {
                break;
            }
            age += c.dt;
        }
        found
    }

    /// Number of commands remembered.
    pub fn len(&self) -> usize {
        self.cmds.len()
    }

    /// Nothing remembered.
    pub fn is_empty(&self) -> bool {
        self.cmds.is_empty()
    }
}

/// What [`predict`] starts from: the measured state and what acts on it at `t_m`.
#[derive(Clone, Copy, Debug)]
pub struct PredictFrom {
    /// Position at `t_m` (m).
    pub p: Vec3,
    /// Velocity at `t_m` (m/s).
    pub v: Vec3,
    /// Acceleration the inner loop applies at `t_m` (m/s², net of gravity).
    pub a: Vec3,
    /// The observer's disturbance estimate δ̂_v (m/s²).
    pub delta: Vec3,
    /// Its rate (m/s³).
    pub delta_rate: Vec3,
}

/// The state `delay_s` after `from` (see the module docs): `(p, v)`. `dt_now` is the length of
/// the current step (the time since the newest command was sent), `lag_s` the inner loop's
/// first-order lag. Without history the inner loop is taken to hold `from.a`.
pub fn predict(
    from: &PredictFrom,
    history: &CommandHistory,
    dt_now: f64,
    lag_s: f64,
    delay_s: f64,
) -> (Vec3, Vec3) {
    predict_axes(from, history, dt_now, &Vec3::repeat(lag_s), delay_s)
}

/// [`predict`] with a lag per axis (s, ENU): the attitude loop's on x and y, the motors' on z.
pub fn predict_axes(
    from: &PredictFrom,
    history: &CommandHistory,
    dt_now: f64,
    lag_s: &Vec3,
    delay_s: f64,
) -> (Vec3, Vec3) {
    let d = delay_s.clamp(0.0, MAX_DELAY_S);
    let cmds = &history.cmds;
    let mut lag = LagIntegral {
        lag_s: *lag_s,
        w: Vec3::zeros(),
        q: Vec3::zeros(),
        a: from.a,
    };
    if d > 0.0 {
        if cmds.is_empty() {
            lag.piece(d, from.a);
        } else {
            // Walking back from D: command i (newest first) acts over [lo_i, lo_i + len_i], with
            // len_0 = dt_now and len_i = the step length command i − 1 was computed at.
            let len = |i: usize| {
                if i == 0 {
                    dt_now.max(0.0)
                } else {
                    cmds[i - 1].dt
                }
            };
            let mut lo = d - len(0);
            let mut m = 1;
            while m < cmds.len() && lo > 0.0 {
                lo -= len(m);
                m += 1;
            }
            // Older than the history: the oldest command known, from τ = 0.
            if lo > 0.0 {
                lag.piece(lo, cmds[m - 1].a);
            }
            // Then forward, oldest first.
            for i in (0..m).rev() {
                let hi = (lo + len(i)).min(d);
                lag.piece(hi - lo.max(0.0), cmds[i].a);
                lo = hi;
            }
        }
    }
    let (q, w) = (lag.q, lag.w);
    let p =
        from.p + from.v * d + q + from.delta * (0.5 * d * d) + from.delta_rate * (d * d * d / 6.0);
    let v = from.v + w + from.delta * d + from.delta_rate * (0.5 * d * d);
    (p, v)
}

/// The lag's part of the prediction: `w = ∫ a`, `q = ∫∫ a` from τ = 0, `a` the lag's state
/// (per axis, each with its own lag).
struct LagIntegral {
    lag_s: Vec3,
    w: Vec3,
    q: Vec3,
    a: Vec3,
}

impl LagIntegral {
    /// `h` s (exactly) under the command `c`: `T ȧ = c − a` on each axis.
    fn piece(&mut self, h: f64, c: Vec3) {
        if h <= 0.0 {
            return;
        }
        for i in 0..3 {
            let (a, c, w) = (self.a[i], c[i], self.w[i]);
            let (dw, dq, a_end) = if self.lag_s[i] > 0.0 {
                let t = self.lag_s[i];
                let ee = (-h / t).exp();
                let k = t * (1.0 - ee);
                (
                    c * h + (a - c) * k,
                    w * h + c * (0.5 * h * h) + (a - c) * (t * (h - k)),
                    c + (a - c) * ee,
                )
            } else {
                (c * h, w * h + c * (0.5 * h * h), c)
            };
            self.q[i] += dq;
            self.w[i] += dw;
            self.a[i] = a_end;
        }
    }
}

/// Candidate lags a [`LagEstimator`] scores: a log grid over its range.
pub const LAG_CANDIDATES: usize = 25;
/// The attitude loop's range (s): [`LagEstimator::attitude`].
pub const LAG_MIN_S: f64 = 0.01;
/// Longest attitude-loop lag identified (s).
pub const LAG_MAX_S: f64 = 0.6;
/// The motors' range (s): [`LagEstimator::motors`].
pub const MOTOR_LAG_MIN_S: f64 = 0.002;
/// Longest motor lag identified (s).
pub const MOTOR_LAG_MAX_S: f64 = 0.3;
/// Memory of the fit (vehicle s): errors older than this fade as `e^{−age/window}`.
pub const LAG_WINDOW_S: f64 = 4.0;
/// Share of the measured signal's variation the best lag must explain (R² ≥ this).
pub const LAG_MIN_FIT: f64 = 0.5;
/// Data needed before any estimate (vehicle s of steps).
pub const LAG_MIN_DATA_S: f64 = 2.0;
/// Time constant the lag flown moves towards a new estimate with (vehicle s).
pub const LAG_SMOOTH_S: f64 = 0.5;

/// A first-order lag identified online from what was commanded and what was measured (sans-IO,
/// fixed size, no allocation): the inner loop's lag as the bridge sees it in flight.
///
/// Per step, the command that was acting at the vehicle (in the bridge's clock, the one sent a
/// round trip before the measurement arrived: `CommandHistory::sent_ago`) is run through each
/// candidate lag `T_i` (exactly, as its mean over the step, since the measurements are step
/// means), and each candidate's residual against the measurement is accumulated with
/// exponential forgetting ([`LAG_WINDOW_S`]), its mean removed (a slowly varying bias, the
/// disturbance, is not the lag's business). The lag flown is the best candidate (refined by a
/// parabola in log T) once the data are good enough: [`LAG_MIN_DATA_S`] of steps, commands
/// that vary by at least the excitation given (RMS over the window), and a best fit that
/// explains at least [`LAG_MIN_FIT`] of the measured variation. Until then, and whenever the
/// data turn poor (hover, a gap, garbage), the last good estimate is kept (at first the
/// configured lag). Always within its range; moves smoothly ([`LAG_SMOOTH_S`]).
///
/// Whatever the inner loop's structure (dead time, second or third order, motor lag), `T` is
/// the first-order lag that best explains it at the frequencies the flight excites, dead time
/// and telemetry age included: what [`predict`] and the observer's reconstruction need. Two
/// uses ([`super::FlightLaw`]): the attitude loop (horizontal acceleration from the measured
/// attitude vs the commanded one, [`Self::attitude`]) and the motors (vertical acceleration
/// from the measured velocity vs the commanded collective, [`Self::motors`]).
#[derive(Clone, Debug)]
pub struct LagEstimator {
    cand: [f64; LAG_CANDIDATES],
    range: (f64, f64),
    min_excitation: f64,
    /// Each candidate's filtered command, end of step (two channels).
    y: [[f64; 2]; LAG_CANDIDATES],
    /// Each candidate's forgetting sums of the residual and its square.
    r1: [[f64; 2]; LAG_CANDIDATES],
    r2: [f64; LAG_CANDIDATES],
    /// Forgetting sums: weight, command mean and square, measurement mean and square.
    w: f64,
    c1: [f64; 2],
    c2: f64,
    m1: [f64; 2],
    m2: f64,
    started: bool,
    data_s: f64,
    configured: f64,
    /// The last good estimate (the configured lag until the first).
    target: f64,
    /// The lag flown (smoothed towards `target`).
    flown: f64,
    /// Estimates accepted so far (steps).
    accepted: u64,
}

impl LagEstimator {
    /// The attitude loop's lag (range [`LAG_MIN_S`]–[`LAG_MAX_S`]; horizontal commands must
    /// vary by 0.15 m/s² RMS), starting from (and falling back to) `configured_s`.
    pub fn attitude(configured_s: f64) -> Self {
        Self::new(configured_s, (LAG_MIN_S, LAG_MAX_S), 0.15)
    }

    /// The motors' lag (range [`MOTOR_LAG_MIN_S`]–[`MOTOR_LAG_MAX_S`]; vertical commands must
    /// vary by 0.15 m/s² RMS), starting from (and falling back to) `configured_s`.
    pub fn motors(configured_s: f64) -> Self {
        Self::new(configured_s, (MOTOR_LAG_MIN_S, MOTOR_LAG_MAX_S), 0.15)
    }

    /// Lags in `range` (s, clamped to sane values), commands varying by `min_excitation` (RMS,
    /// the measurement's unit) at least; starting from `configured_s` (clamped into range;
    /// non-finite: the range's start).
    pub fn new(configured_s: f64, range: (f64, f64), min_excitation: f64) -> Self {
        let lo = if range.0.is_finite() {
            range.0.clamp(1e-4, 10.0)
        } else {
            1e-3
        };
        let hi = if range.1.is_finite() {
            range.1.clamp(2.0 * lo, 20.0)
        } else {
            1.0
        };
        let configured = if configured_s.is_finite() {
            configured_s.clamp(lo, hi)
        } else {
            lo
        };
        let mut cand = [0.0; LAG_CANDIDATES];
        let r = (hi / lo).ln();
        for (i, c) in cand.iter_mut().enumerate() {
            *c = lo * (r * i as f64 / (LAG_CANDIDATES - 1) as f64).exp();
        }
        Self {
            cand,
            range: (lo, hi),
            min_excitation: if min_excitation.is_finite() {
                min_excitation.max(0.0)
            } else {
                0.0
            },
            y: [[0.0; 2]; LAG_CANDIDATES],
            r1: [[0.0; 2]; LAG_CANDIDATES],
            r2: [0.0; LAG_CANDIDATES],
            w: 0.0,
            c1: [0.0; 2],
            c2: 0.0,
            m1: [0.0; 2],
            m2: 0.0,
            started: false,
            data_s: 0.0,
            configured,
            target: configured,
            flown: configured,
            accepted: 0,
        }
    }

    /// Forget the data (a new flight, a gap); the last good estimate is kept.
    pub fn clear(&mut self) {
        let (target, flown, accepted) = (self.target, self.flown, self.accepted);
        *self = Self::new(self.configured, self.range, self.min_excitation);
        (self.target, self.flown, self.accepted) = (target, flown, accepted);
    }

    /// One step of `dt` s: `measured` the mean over it of what the vehicle did (two channels),
    /// `commanded` the command that was acting at the vehicle then. Non-finite input or `dt`
    /// is skipped; a step longer than the window restarts the fit.
    pub fn update(&mut self, measured: [f64; 2], commanded: [f64; 2], dt: f64) {
        let fin = |v: &[f64; 2]| v.iter().all(|x| x.is_finite());
        if !(fin(&measured) && fin(&commanded) && dt.is_finite() && dt > 0.0) {
            return;
        }
        if dt > LAG_WINDOW_S {
            self.clear();
            return;
        }
        let keep = (-dt / LAG_WINDOW_S).exp();
        let (m, c) = (measured, commanded);
        for i in 0..LAG_CANDIDATES {
            if !self.started {
                self.y[i] = m;
            }
            let t = self.cand[i];
            let e = (-dt / t).exp();
            let mean_w = (t / dt) * (1.0 - e);
            let mut sq = 0.0;
            for a in 0..2 {
                let y0 = self.y[i][a];
                let mean = c[a] + (y0 - c[a]) * mean_w;
                self.y[i][a] = c[a] + (y0 - c[a]) * e;
                let r = m[a] - mean;
                self.r1[i][a] = self.r1[i][a] * keep + r;
                sq += r * r;
            }
            self.r2[i] = self.r2[i] * keep + sq;
        }
        self.started = true;
        self.w = self.w * keep + 1.0;
        for a in 0..2 {
            self.c1[a] = self.c1[a] * keep + c[a];
            self.m1[a] = self.m1[a] * keep + m[a];
        }
        self.c2 = self.c2 * keep + c[0] * c[0] + c[1] * c[1];
        self.m2 = self.m2 * keep + m[0] * m[0] + m[1] * m[1];
        self.data_s += dt;
        if let Some(t) = self.estimate() {
            self.target = t;
            self.accepted += 1;
        }
        let k = 1.0 - (-dt / LAG_SMOOTH_S).exp();
        self.flown = (self.flown.ln() + (self.target.ln() - self.flown.ln()) * k).exp();
    }

    /// The variance (over the window) of a signal from its forgetting sums.
    fn var(&self, s1: &[f64; 2], s2: f64) -> f64 {
        (s2 / self.w - (s1[0] / self.w).powi(2) - (s1[1] / self.w).powi(2)).max(0.0)
    }

    /// The best lag now, if the data are good enough (see the type's docs).
    fn estimate(&self) -> Option<f64> {
        if self.data_s < LAG_MIN_DATA_S || self.w <= 0.0 {
            return None;
        }
        let c_var = self.var(&self.c1, self.c2);
        let m_var = self.var(&self.m1, self.m2);
        if c_var < self.min_excitation * self.min_excitation || m_var <= 0.0 {
            return None;
        }
        let score: [f64; LAG_CANDIDATES] =
            std::array::from_fn(|i| self.var(&self.r1[i], self.r2[i]));
        let (mut best, mut best_var) = (0, f64::INFINITY);
        for (i, &e) in score.iter().enumerate() {
            if e < best_var {
                (best, best_var) = (i, e);
            }
        }
        if !(best_var.is_finite() && 1.0 - best_var / m_var >= LAG_MIN_FIT) {
            return None;
        }
        // Parabola through the best and its neighbours, in log T (the grid is uniform there).
        let mut x = self.cand[best].ln();
        if best > 0 && best + 1 < LAG_CANDIDATES {
            let (a, b, c) = (score[best - 1], best_var, score[best + 1]);
            let den = a - 2.0 * b + c;
            if den > 0.0 {
                let h = (self.cand[best + 1].ln() - self.cand[best - 1].ln()) / 2.0;
                x += (0.5 * (a - c) / den).clamp(-0.5, 0.5) * h;
            }
        }
        let t = x.exp();
        t.is_finite().then(|| t.clamp(self.range.0, self.range.1))
    }

    /// The lag to fly with now (s).
    pub fn lag_s(&self) -> f64 {
        self.flown
    }

    /// The configured lag it started from (s).
    pub fn configured_s(&self) -> f64 {
        self.configured
    }

    /// Its range (s).
    pub fn range(&self) -> (f64, f64) {
        self.range
    }

    /// Whether an estimate from the flight's data has been accepted yet.
    pub fn identified(&self) -> bool {
        self.accepted > 0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn from(a: Vec3) -> PredictFrom {
        PredictFrom {
            p: Vec3::new(1.0, 2.0, 3.0),
            v: Vec3::new(0.5, 0.0, -0.2),
            a,
            delta: Vec3::zeros(),
            delta_rate: Vec3::zeros(),
        }
    }

    #[test]
    fn no_delay_is_the_measurement() {
        let mut h = CommandHistory::new();
        h.push(Vec3::new(3.0, 0.0, 0.0), 20.0, 0.01);
        let f = from(Vec3::new(1.0, 1.0, 1.0));
        let (p, v) = predict(&f, &h, 0.01, 0.2, 0.0);
        assert_eq!((p, v), (f.p, f.v));
    }

    #[test]
    fn constant_acceleration_and_disturbance_are_kinematics() {
        // Every command = the applied acceleration: a constant a over D, plus δ̂ and its rate.
        let a = Vec3::new(1.0, -2.0, 0.5);
        let mut h = CommandHistory::new();
        for _ in 0..50 {
            h.push(a, 20.0, 0.01);
        }
        let mut f = from(a);
        f.delta = Vec3::new(0.3, 0.0, 0.0);
        f.delta_rate = Vec3::new(0.0, 0.6, 0.0);
        let d = 0.2;
        let (p, v) = predict(&f, &h, 0.01, 0.2, d);
        let acc = a + f.delta;
        let p_exact = f.p + f.v * d + acc * (d * d / 2.0) + f.delta_rate * (d * d * d / 6.0);
        let v_exact = f.v + acc * d + f.delta_rate * (d * d / 2.0);
        assert!((p - p_exact).norm() < 1e-12, "{p:?} vs {p_exact:?}");
        assert!((v - v_exact).norm() < 1e-12);
    }

    #[test]
    fn commands_in_flight_go_through_the_lag_in_the_order_they_act() {
        // One axis, lag T: the vehicle applied 0 at t_m; 100 ms ago (10 steps) the command
        // stepped to 2 m/s². Over D = 0.2 s: command 0 for the first 0.1 s (sent before the
        // step), then 2 for the last 0.1 s. Compare with a fine Euler integration.
        let t = 0.15;
        let mut h = CommandHistory::new();
        for _ in 0..30 {
            h.push(Vec3::zeros(), 20.0, 0.01);
        }
        for _ in 0..10 {
            h.push(Vec3::new(2.0, 0.0, 0.0), 20.0, 0.01);
        }
        let f = from(Vec3::zeros());
        let d = 0.2;
        let (p, v) = predict(&f, &h, 0.01, t, d);
        // Reference: command c(τ) = 0 on [0, 0.1), 2 on [0.1, 0.2].
        let (mut pp, mut vv, mut aa) = (f.p.x, f.v.x, 0.0);
        let n = 200_000;
        let step = d / n as f64;
        for k in 0..n {
            let tau = (k as f64 + 0.5) * step;
            let c = if tau < 0.1 { 0.0 } else { 2.0 };
            aa += (c - aa) / t * step;
            vv += aa * step;
            pp += vv * step;
        }
        assert!((p.x - pp).abs() < 1e-5, "{} vs {pp}", p.x);
        assert!((v.x - vv).abs() < 1e-4, "{} vs {vv}", v.x);
        // Without the lag the commands act at once: more velocity.
        let (_, v0) = predict(&f, &h, 0.01, 0.0, d);
        assert!((v0.x - (f.v.x + 2.0 * 0.1)).abs() < 1e-12, "{}", v0.x);
        assert!(v.x < v0.x);
    }

    #[test]
    fn the_history_is_bounded_and_skips_garbage() {
        let mut h = CommandHistory::new();
        for _ in 0..5000 {
            h.push(Vec3::repeat(1.0), 20.0, 0.001);
        }
        assert!(h.len() <= HISTORY);
        h.push(Vec3::repeat(f64::NAN), 20.0, 0.01);
        h.push(Vec3::repeat(1.0), 20.0, f64::NAN);
        assert!(h.len() <= HISTORY);
        let (p, v) = predict(&from(Vec3::repeat(1.0)), &h, 0.001, 0.2, 0.3);
        assert!(all_finite3(&p) && all_finite3(&v));
        // A horizon beyond the history uses the oldest command.
        let mut short = CommandHistory::new();
        short.push(Vec3::new(1.0, 0.0, 0.0), 20.0, 0.01);
        let (_, v) = predict(&from(Vec3::new(1.0, 0.0, 0.0)), &short, 0.01, 0.0, 0.3);
        assert!((v.x - (0.5 + 0.3)).abs() < 1e-12, "{}", v.x);
    }

    #[test]
    fn the_command_sent_a_while_ago() {
        let mut h = CommandHistory::new();
        assert!(h.sent_ago(0.1).is_none());
        for k in 0..100 {
            h.push(Vec3::repeat(k as f64), k as f64, 0.01);
        }
        assert_eq!(h.sent_ago(0.0).unwrap().1, 99.0);
        assert_eq!(h.sent_ago(0.1).unwrap().1, 89.0);
        assert_eq!(h.sent_ago(0.104).unwrap().1, 89.0);
        assert_eq!(h.sent_ago(0.106).unwrap().1, 88.0);
        assert_eq!(h.sent_ago(5.0).unwrap().1, 0.0, "the oldest");
    }

    /// A horizontal command that moves (a few sines, m/s²) and what an inner loop with lag
    /// `t` (first order, exact per step) applies under it, measured as its mean over each step
    /// plus a bias; `steps` of `dt` from the loop's state `a` (carried from call to call).
    fn fly_lag_from(
        est: &mut LagEstimator,
        a: &mut [f64; 2],
        t: f64,
        dt: f64,
        steps: usize,
        amp: f64,
    ) {
        for k in 0..steps {
            let time = k as f64 * dt;
            let c = [
                amp * ((1.3 * time).sin() + 0.5 * (4.1 * time).sin()),
                amp * ((0.7 * time).cos() + 0.4 * (6.3 * time).sin()),
            ];
            let e = (-dt / t).exp();
            let mut mean = [0.0; 2];
            for i in 0..2 {
                mean[i] = c[i] + (a[i] - c[i]) * (t / dt) * (1.0 - e);
                a[i] = c[i] + (a[i] - c[i]) * e;
            }
            est.update([mean[0] + 0.3, mean[1]], c, dt);
        }
    }

    fn fly_lag(est: &mut LagEstimator, t: f64, dt: f64, steps: usize, amp: f64) {
        fly_lag_from(est, &mut [0.0; 2], t, dt, steps, amp);
    }

    #[test]
    fn the_lag_is_identified_whatever_it_was_configured_to() {
        for (configured, truth) in [(0.2, 0.05), (0.2, 0.2), (0.05, 0.3), (0.2, 0.02)] {
            for dt in [0.01, 0.02] {
                let mut e = LagEstimator::attitude(configured);
                assert_eq!(e.lag_s(), configured);
                fly_lag(&mut e, truth, dt, (10.0 / dt) as usize, 1.0);
                assert!(e.identified(), "{configured} → {truth} at {dt}");
                let r = e.lag_s() / truth;
                assert!((0.85..1.15).contains(&r), "{truth} at {dt}: {}", e.lag_s());
            }
        }
    }

    #[test]
    fn poor_data_keep_the_last_good_lag_and_garbage_is_skipped() {
        // Hover: commands that hardly move — the configured lag stays.
        let mut e = LagEstimator::attitude(0.2);
        fly_lag(&mut e, 0.05, 0.01, 1000, 0.02);
        assert!(!e.identified());
        assert_eq!(e.lag_s(), 0.2);
        // A measurement unrelated to the command (an inner loop we cannot explain): no fit.
        let mut n = LagEstimator::attitude(0.2);
        let mut seed = 7u64;
        for k in 0..1000 {
            let c = [(k as f64 * 0.01).sin(), 0.0];
            let m = [
                crate::control::testutil::lcg(&mut seed),
                crate::control::testutil::lcg(&mut seed),
            ];
            n.update(m, c, 0.01);
        }
        assert!(!n.identified());
        assert_eq!(n.lag_s(), 0.2);
        // Identified, then hover: the estimate is held, not dropped back.
        let mut a = [0.0; 2];
        fly_lag_from(&mut e, &mut a, 0.05, 0.01, 1000, 1.0);
        assert!(e.identified());
        let held = e.lag_s();
        fly_lag_from(&mut e, &mut a, 0.05, 0.01, 2000, 0.02);
        assert!(
            (e.lag_s() / held - 1.0).abs() < 0.1,
            "{} vs {held}",
            e.lag_s()
        );
        // Garbage and bad steps change nothing; the result is always within range.
        let before = e.lag_s();
        e.update([f64::NAN, 0.0], [0.0; 2], 0.01);
        e.update([0.0; 2], [0.0, f64::INFINITY], 0.01);
        e.update([0.0; 2], [0.0; 2], -1.0);
        e.update([0.0; 2], [0.0; 2], f64::NAN);
        assert_eq!(e.lag_s(), before);
        for configured in [f64::NAN, -1.0, 0.0, 9.0] {
            let l = LagEstimator::attitude(configured).lag_s();
            assert!((LAG_MIN_S..=LAG_MAX_S).contains(&l), "{configured}: {l}");
        }
        // A huge lag (beyond the grid) is clamped to its end.
        let mut slow = LagEstimator::attitude(0.2);
        fly_lag(&mut slow, 3.0, 0.01, 3000, 3.0);
        assert!(slow.lag_s() <= LAG_MAX_S);
    }
}
