//! The telemetry rates in flight (pure): does the position stream still arrive at the rate the
//! bridge measured before OFFBOARD? Another client can lower it at any time — MAVProxy asks
//! ArduPilot for all its stream groups at 4 Hz every 15 s by default (REQUEST_DATA_STREAM),
//! which re-initialises the intervals SET_MESSAGE_INTERVAL set; a GCS can send its own
//! SET_MESSAGE_INTERVAL; PX4 scales its streams down to its `MAV_x_RATE` byte budget without
//! a word. [`RateWatch`] measures the rate over windows of the stream's own timestamps
//! (vehicle time: exact for a steady stream, unaffected by when the caller wakes up) and says
//! when it drops below a share of what was measured, and when it is back. The supervisor
//! re-asserts its request on a drop and reports both (`app::supervisor::inflight`).

/// A window's rate below this share of the expected rate is a drop.
pub const DROP_SHARE: f64 = 0.7;
/// Back once a window's rate is at or above this share (hysteresis).
pub const BACK_SHARE: f64 = 0.85;
/// The shortest window measured (s of vehicle time): a few samples even at 10 Hz.
pub const MIN_WINDOW_S: f64 = 0.5;

/// One sample of the stream: its count so far (the receiver's sequence), its timestamp
/// (`time_boot_ms`) and the boot it belongs to (a reboot restarts the clock).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct StreamMark {
    /// Messages of the stream received so far.
    pub seq: u64,
    /// Its `time_boot_ms`.
    pub time_boot_ms: u32,
    /// The vehicle boot it came from.
    pub boot: u32,
}

/// What a window showed.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum RateNews {
    /// The rate fell below [`DROP_SHARE`] of the expected one (Hz measured, Hz expected).
    Dropped {
        /// Measured over the window (Hz).
        hz: f64,
        /// Expected (Hz).
        expected: f64,
    },
    /// Still low since the drop (Hz measured).
    StillLow {
        /// Measured over the window (Hz).
        hz: f64,
    },
    /// Back at or above [`BACK_SHARE`] of the expected rate after `after_s` s (vehicle time).
    Back {
        /// Measured over the window (Hz).
        hz: f64,
        /// How long it was low (s).
        after_s: f64,
    },
}

/// Watches one stream against its expected rate. See the module docs.
#[derive(Clone, Debug)]
pub struct RateWatch {
    expected_hz: f64,
    from: Option<StreamMark>,
    low_since_ms: Option<(u32, u32)>,
    drops: u64,
    lowest_hz: Option<f64>,
}

impl RateWatch {
    /// Watch for `expected_hz` (what arrived before OFFBOARD; ≤ 0 or non-finite: never a drop).
    pub fn new(expected_hz: f64) -> Self {
        Self {
            expected_hz: if expected_hz.is_finite() {
                expected_hz
            } else {
                0.0
            },
            from: None,
            low_since_ms: None,
            drops: 0,
            lowest_hz: None,
        }
    }

    /// The rate expected (Hz).
    pub fn expected_hz(&self) -> f64 {
        self.expected_hz
    }

    /// Drops seen so far.
    pub fn drops(&self) -> u64 {
        self.drops
    }

    /// The lowest rate a window measured during a drop (Hz), if there was one.
    pub fn lowest_hz(&self) -> Option<f64> {
        self.lowest_hz
    }

    /// Low now (a drop not yet back).
    pub fn low(&self) -> bool {
        self.low_since_ms.is_some()
    }

    /// The stream's latest sample `now`; news when a window of at least [`MIN_WINDOW_S`]
    /// closes with something to say. A new boot, a clock going back or no new message
    /// restarts the window without news (the reboot and stale-telemetry checks own those).
    pub fn observe(&mut self, now: StreamMark) -> Option<RateNews> {
        let Some(from) = self.from else {
            self.from = Some(now);
            return None;
        };
        if now.boot != from.boot || now.time_boot_ms < from.time_boot_ms || now.seq < from.seq {
            self.from = Some(now);
            self.low_since_ms = None;
            return None;
        }
        let span_s = f64::from(now.time_boot_ms - from.time_boot_ms) / 1000.0;
        if span_s < MIN_WINDOW_S || now.seq == from.seq {
            return None;
        }
        self.from = Some(now);
        let hz = (now.seq - from.seq) as f64 / span_s;
        if self.expected_hz <= 0.0 {
            return None;
        }
        match self.low_since_ms {
            None if hz < DROP_SHARE * self.expected_hz => {
                self.drops += 1;
                self.note_low(hz);
                self.low_since_ms = Some((from.time_boot_ms, from.boot));
                Some(RateNews::Dropped {
                    hz,
                    expected: self.expected_hz,
                })
            }
            None => None,
            Some((since, _)) if hz >= BACK_SHARE * self.expected_hz => {
                self.low_since_ms = None;
                let after_s = f64::from(from.time_boot_ms.saturating_sub(since)) / 1000.0;
                Some(RateNews::Back { hz, after_s })
            }
            Some(_) => {
                self.note_low(hz);
                Some(RateNews::StillLow { hz })
            }
        }
    }

    fn note_low(&mut self, hz: f64) {
        self.lowest_hz = Some(self.lowest_hz.map_or(hz, |l| l.min(hz)));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Feed `hz` for `secs` from `t0_ms` (a sample each period), observing every 0.1 s.
    fn feed(w: &mut RateWatch, seq: &mut u64, t_ms: &mut u32, hz: f64, secs: f64) -> Vec<RateNews> {
        let period_ms = (1000.0 / hz).round() as u32;
        let end = *t_ms + (secs * 1000.0) as u32;
        let mut news = Vec::new();
        let mut next_observe = *t_ms;
        while *t_ms < end {
            *t_ms += period_ms;
            *seq += 1;
            if *t_ms >= next_observe {
                next_observe += 100;
                news.extend(w.observe(StreamMark {
                    seq: *seq,
                    time_boot_ms: *t_ms,
                    boot: 1,
                }));
            }
        }
        news
    }

    #[test]
    fn a_steady_stream_is_never_a_drop() {
        let mut w = RateWatch::new(50.0);
        let (mut seq, mut t) = (0, 1000);
        assert!(feed(&mut w, &mut seq, &mut t, 50.0, 30.0).is_empty());
        // Slightly slow (PX4's 100 Hz streams arrive at 95-99 Hz) is not a drop either.
        let mut w = RateWatch::new(100.0);
        assert!(feed(&mut w, &mut seq, &mut t, 80.0, 10.0).is_empty());
        assert_eq!(w.drops(), 0);
    }

    #[test]
    fn a_drop_is_said_once_then_its_return_with_how_long_it_lasted() {
        let mut w = RateWatch::new(50.0);
        let (mut seq, mut t) = (0, 1000);
        assert!(feed(&mut w, &mut seq, &mut t, 50.0, 5.0).is_empty());
        let low = feed(&mut w, &mut seq, &mut t, 4.0, 3.0);
        assert!(
            matches!(low[0], RateNews::Dropped { hz, expected } if hz < DROP_SHARE * 50.0 && expected == 50.0),
            "{low:?}"
        );
        assert!(
            low[1..]
                .iter()
                .all(|n| matches!(n, RateNews::StillLow { .. }))
        );
        assert!(w.low());
        let back = feed(&mut w, &mut seq, &mut t, 50.0, 2.0);
        let b = back
            .iter()
            .find_map(|n| match n {
                RateNews::Back { hz, after_s } => Some((*hz, *after_s)),
                _ => None,
            })
            .expect("back");
        assert!(b.0 > 40.0 && (2.5..4.0).contains(&b.1), "{b:?}");
        assert_eq!(w.drops(), 1);
        assert!(w.lowest_hz().unwrap() < 10.0);
        assert!(!w.low());
    }

    #[test]
    fn a_reboot_or_an_unknown_rate_says_nothing() {
        let mut w = RateWatch::new(50.0);
        let (mut seq, mut t) = (0, 1000);
        feed(&mut w, &mut seq, &mut t, 50.0, 2.0);
        // The clock restarts (a reboot): a new window, no news.
        assert_eq!(
            w.observe(StreamMark {
                seq: seq + 1,
                time_boot_ms: 10,
                boot: 2
            }),
            None
        );
        let mut none = RateWatch::new(f64::NAN);
        assert!(feed(&mut none, &mut seq, &mut t, 1.0, 5.0).is_empty());
    }
}
