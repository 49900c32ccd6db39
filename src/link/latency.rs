//! The link's delay, measured: TIMESYNC round trips with the autopilot, and the telemetry's own
//! timestamps for each sample's share of the jitter. Pure (the caller passes its clock, seconds
//! since any origin; vehicle time = `time_scale` × that).
//!
//! - **Round trip** `D`: the bridge sends TIMESYNC `{tc1: 0, ts1: now}`; the autopilot answers
//!   `{tc1: its clock, ts1}` (PX4, ArduPilot, adp-sim), so `D = now − ts1` when the answer
//!   arrives (× `time_scale`: vehicle time). The estimate is the median of the last
//!   [`RTT_WINDOW`] (robust to a late answer); the one-way delay is `D / 2` (a symmetric link:
//!   what TIMESYNC alone can tell).
//! - **Per sample**: a position's "relative age" `time_scale·t_arrival − time_boot_ms` is its
//!   downlink delay plus a constant clock offset; its deviation from the median of the last
//!   [`AGE_WINDOW`] is how much later (or earlier) than usual this sample came. The horizon the
//!   controller predicts over for it is `D + deviation` ([`LinkDelay::horizon_s`]): the time from
//!   the measurement to the moment the command computed from it acts at the vehicle.

/// TIMESYNC round trips the estimate is the median of.
pub const RTT_WINDOW: usize = 15;
/// Positions the per-sample deviation is measured against.
pub const AGE_WINDOW: usize = 64;
/// Round trips kept for the flight's summary.
const FLIGHT_SAMPLES: usize = 20_000;
/// An answer this late (s, our clock) or from the future is not a round trip.
const MAX_RTT_S: f64 = 5.0;

/// See the module docs.
#[derive(Clone, Debug)]
pub struct LinkDelay {
    scale: f64,
    rtt: Ring<RTT_WINDOW>,
    age: Ring<AGE_WINDOW>,
    age_median: Option<f64>,
    flight: Vec<f64>,
}

/// The flight's delay figures (vehicle s).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DelaySummary {
    /// TIMESYNC answers.
    pub samples: usize,
    /// Median round trip.
    pub rtt_median_s: f64,
    /// Smallest and largest round trip.
    pub rtt_min_s: f64,
    /// Largest round trip.
    pub rtt_max_s: f64,
}

impl DelaySummary {
    /// The one-way delay a symmetric link has: half the median round trip.
    pub fn one_way_s(&self) -> f64 {
        self.rtt_median_s / 2.0
    }
}

impl LinkDelay {
    /// For a vehicle whose clock runs `time_scale` × ours.
    pub fn new(time_scale: f64) -> Self {
        LinkDelay {
            scale: if time_scale.is_finite() && time_scale > 0.0 {
                time_scale
            } else {
                1.0
            },
            rtt: Ring::default(),
            age: Ring::default(),
            age_median: None,
            flight: Vec::new(),
        }
    }

    /// The `ts1` (ns, our clock) of a request sent at `now_s`.
    pub fn request_ts1(now_s: f64) -> i64 {
        (now_s.max(0.0) * 1e9) as i64 + 1 // never 0
    }

    /// A TIMESYNC received at `now_s`: an answer to one of ours (`tc1 ≠ 0`) gives a round trip
    /// (vehicle s), returned; a request (`tc1 = 0`) or garbage gives `None`.
    pub fn on_timesync(&mut self, tc1: i64, ts1: i64, now_s: f64) -> Option<f64> {
        if tc1 == 0 || ts1 <= 0 {
            return None;
        }
        let rtt = now_s - ts1 as f64 / 1e9;
        if !(rtt.is_finite() && (0.0..MAX_RTT_S).contains(&rtt)) {
            return None;
        }
        let d = rtt * self.scale;
        self.rtt.push(d);
        if self.flight.len() < FLIGHT_SAMPLES {
            self.flight.push(d);
        }
        Some(d)
    }

    /// A position stamped `time_boot_ms` arrived at `arrival_s`.
    pub fn on_position(&mut self, time_boot_ms: u32, arrival_s: f64) {
        self.age.push(self.relative_age(time_boot_ms, arrival_s));
        self.age_median = self.age.median(8);
    }

    /// Forget the per-sample reference (the vehicle rebooted: its clock restarted).
    pub fn reset_ages(&mut self) {
        self.age = Ring::default();
        self.age_median = None;
    }

    fn relative_age(&self, time_boot_ms: u32, arrival_s: f64) -> f64 {
        arrival_s * self.scale - f64::from(time_boot_ms) / 1000.0
    }

    /// The round trip now (vehicle s): the median of the last answers (3 at least).
    pub fn round_trip_s(&self) -> Option<f64> {
        self.rtt.median(3)
    }

    /// The prediction horizon (vehicle s) for the position stamped `time_boot_ms` that arrived
    /// at `arrival_s`: the round trip plus how much later than usual it came (module docs),
    /// never below 0.
    pub fn horizon_s(&self, time_boot_ms: u32, arrival_s: f64) -> Option<f64> {
        let d = self.round_trip_s()?;
        let dev = match self.age_median {
            Some(m) => self.relative_age(time_boot_ms, arrival_s) - m,
            None => 0.0,
        };
        Some((d + dev).max(0.0))
    }

    /// The whole flight's round trips, if any was measured.
    pub fn summary(&self) -> Option<DelaySummary> {
        if self.flight.is_empty() {
            return None;
        }
        let mut v = self.flight.clone();
        v.sort_by(f64::total_cmp);
        Some(DelaySummary {
            samples: v.len(),
            rtt_median_s: v[v.len() / 2],
            rtt_min_s: v[0],
            rtt_max_s: v[v.len() - 1],
        })
    }
}

/// The last `N` values.
#[derive(Clone, Copy, Debug)]
struct Ring<const N: usize> {
    v: [f64; N],
    n: usize,
    next: usize,
}

impl<const N: usize> Default for Ring<N> {
    fn default() -> Self {
        Ring {
            v: [0.0; N],
            n: 0,
            next: 0,
        }
    }
}

impl<const N: usize> Ring<N> {
    fn push(&mut self, x: f64) {
        if !x.is_finite() {
            return;
        }
        self.v[self.next] = x;
        self.next = (self.next + 1) % N;
        self.n = (self.n + 1).min(N);
    }

    /// The median, once `min` values are in.
    fn median(&self, min: usize) -> Option<f64> {
        if self.n < min.max(1) {
            return None;
        }
        let mut v = self.v;
        let s = &mut v[..self.n];
        s.sort_by(f64::total_cmp);
        Some(s[self.n / 2])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_round_trip_is_the_median_of_the_answers_in_vehicle_time() {
        // A sim at 4× real time behind a link of 25 ms wall each way: 200 ms vehicle round trip.
        let mut d = LinkDelay::new(4.0);
        assert_eq!(d.round_trip_s(), None);
        for k in 0..20 {
            let sent = k as f64 * 0.0625;
            let late = if k == 7 { 0.5 } else { 0.0 }; // one answer very late
            let r = d.on_timesync(123, LinkDelay::request_ts1(sent), sent + 0.05 + late);
            assert!(r.is_some());
        }
        assert!((d.round_trip_s().unwrap() - 0.2).abs() < 1e-6);
        let s = d.summary().unwrap();
        assert_eq!(s.samples, 20);
        assert!((s.one_way_s() - 0.1).abs() < 1e-6);
        assert!((s.rtt_max_s - 2.2).abs() < 1e-6);
        // Requests from the vehicle and garbage are not round trips.
        assert_eq!(d.on_timesync(0, 5, 1.0), None);
        assert_eq!(d.on_timesync(9, -5, 1.0), None);
        assert_eq!(d.on_timesync(9, LinkDelay::request_ts1(3.0), 1.0), None);
        assert_eq!(d.on_timesync(9, LinkDelay::request_ts1(0.0), 60.0), None);
    }

    #[test]
    fn a_late_sample_gets_a_longer_horizon() {
        // 100 Hz positions, 50 ms down (real time), vehicle clock 1000 s ahead; round trip 0.1 s.
        let mut d = LinkDelay::new(1.0);
        for k in 0..10 {
            d.on_timesync(1, LinkDelay::request_ts1(k as f64), k as f64 + 0.1);
        }
        // No positions yet: the round trip alone.
        let h0 = d.horizon_s(0, 0.0).unwrap();
        assert!((h0 - 0.1).abs() < 1e-6, "{h0}");
        for k in 0..100u32 {
            let t = f64::from(k) * 0.01;
            d.on_position(1_000_000 + k * 10, t + 0.05);
        }
        // Usual: the round trip. 30 ms later than usual: 30 ms more.
        let t_boot = 1_000_000 + 100 * 10;
        let usual = d.horizon_s(t_boot, 1.0 + 0.05).unwrap();
        assert!((usual - 0.1).abs() < 1e-6, "{usual}");
        let late = d.horizon_s(t_boot, 1.0 + 0.08).unwrap();
        assert!((late - 0.13).abs() < 1e-6, "{late}");
        // Never negative.
        assert_eq!(d.horizon_s(t_boot, 0.0).unwrap(), 0.0);
    }
}
