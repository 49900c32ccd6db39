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
//! whatever the split of `D` between the two directions. The inner loop is the first-order lag
//! `T = vehicle.attitude_lag_s` (the effective lag the lead uses). Integrated exactly, piece by
//! piece. The observer keeps stepping on the measurement (its input, the measured attitude, is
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
    let d = delay_s.clamp(0.0, MAX_DELAY_S);
    let cmds = &history.cmds;
    let mut lag = LagIntegral {
        lag_s,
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

/// The lag's part of the prediction: `w = ∫ a`, `q = ∫∫ a` from τ = 0, `a` the lag's state.
struct LagIntegral {
    lag_s: f64,
    w: Vec3,
    q: Vec3,
    a: Vec3,
}

impl LagIntegral {
    /// `h` s (exactly) under the command `c`: `T ȧ = c − a`.
    fn piece(&mut self, h: f64, c: Vec3) {
        if h <= 0.0 {
            return;
        }
        let (dw, dq, a_end) = if self.lag_s > 0.0 {
            let t = self.lag_s;
            let ee = (-h / t).exp();
            let k = t * (1.0 - ee);
            (
                c * h + (self.a - c) * k,
                self.w * h + c * (0.5 * h * h) + (self.a - c) * (t * (h - k)),
                c + (self.a - c) * ee,
            )
        } else {
            (c * h, self.w * h + c * (0.5 * h * h), c)
        };
        self.q += dq;
        self.w += dw;
        self.a = a_end;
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
}
