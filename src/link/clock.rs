//! The vehicle's clock as seen through a lossy, reordering link: tells a reordered (late)
//! sample from a vehicle reboot.
//!
//! A sample whose `time_boot_ms` is older than the newest one seen is either *late* (the link
//! reordered it: drop it, it carries no new information) or the first of a *new boot* (the
//! autopilot restarted and its clock began again: never fly on the old state). The rule:
//! a backward jump of more than [`REBOOT_JUMP_MS`] is a reboot at once; a smaller one is a
//! reboot only if [`REBOOT_RUN`] backward samples come in a row (a reordering link interleaves
//! late samples with fresh ones; a rebooted vehicle sends only "old" ones).

/// A backward jump larger than this (ms) is a reboot at once. PX4 and ArduPilot take seconds
/// to boot before they stream positions, and a link that delays a packet this long is broken.
pub const REBOOT_JUMP_MS: u32 = 1000;
/// This many backward samples in a row (each older than the newest seen) is a reboot.
pub const REBOOT_RUN: u32 = 3;

/// What a new sample's timestamp means.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Tick {
    /// The first sample seen.
    First,
    /// Newer than every sample so far, by this many ms.
    Fresh(u32),
    /// The same timestamp as the newest (a duplicated packet).
    Duplicate,
    /// Older than the newest: a late, reordered sample. Drop it.
    Late,
    /// The vehicle rebooted: its clock went from `was_ms` back to `now_ms`.
    Reboot {
        /// Newest timestamp of the old boot.
        was_ms: u32,
        /// This sample's.
        now_ms: u32,
    },
}

/// See the module docs.
#[derive(Clone, Copy, Debug, Default)]
pub struct VehicleClock {
    newest: Option<u32>,
    backward_run: u32,
    boot: u32,
}

impl VehicleClock {
    /// Classify a sample stamped `t_ms` and advance.
    pub fn observe(&mut self, t_ms: u32) -> Tick {
        let Some(newest) = self.newest else {
            self.newest = Some(t_ms);
            return Tick::First;
        };
        if t_ms > newest {
            self.newest = Some(t_ms);
            self.backward_run = 0;
            return Tick::Fresh(t_ms - newest);
        }
        if t_ms == newest {
            return Tick::Duplicate;
        }
        self.backward_run += 1;
        if newest - t_ms > REBOOT_JUMP_MS || self.backward_run >= REBOOT_RUN {
            self.newest = Some(t_ms);
            self.backward_run = 0;
            self.boot += 1;
            return Tick::Reboot {
                was_ms: newest,
                now_ms: t_ms,
            };
        }
        Tick::Late
    }

    /// Which boot the samples belong to: 0 for the first, +1 at every [`Tick::Reboot`].
    pub fn boot(&self) -> u32 {
        self.boot
    }

    /// Forget everything (a new connection).
    pub fn reset(&mut self) {
        *self = Self::default();
    }
}

/// A position older than this many of the link's measured position periods is stale.
pub const STALE_PERIODS: f64 = 5.0;
/// The stale limit never grows past this (ms): PX4's COM_OF_LOSS_T (1 s) — the setpoints stop
/// with the positions, so past it the autopilot's own offboard-loss failsafe has already acted.
pub const STALE_CAP_MS: f64 = 1000.0;
/// Fresh-sample intervals the period estimate is the median of.
const PERIOD_WINDOW: usize = 32;
/// Intervals needed before the estimate is used.
const PERIOD_MIN_SAMPLES: usize = 8;

/// The link's position period as delivered (vehicle ms between fresh samples, losses included):
/// the median of the last 32 intervals, so a single gap or burst does not move it.
#[derive(Clone, Copy, Debug, Default)]
pub struct PositionPeriod {
    ring: [u32; PERIOD_WINDOW],
    n: usize,
    next: usize,
}

impl PositionPeriod {
    /// A fresh sample `delta_ms` after the previous one ([`Tick::Fresh`]).
    pub fn observe(&mut self, delta_ms: u32) {
        self.ring[self.next] = delta_ms;
        self.next = (self.next + 1) % PERIOD_WINDOW;
        self.n = (self.n + 1).min(PERIOD_WINDOW);
    }

    /// The median interval (ms), once 8 have been seen.
    pub fn period_ms(&self) -> Option<f64> {
        if self.n < PERIOD_MIN_SAMPLES {
            return None;
        }
        let mut v = self.ring;
        let s = &mut v[..self.n];
        s.sort_unstable();
        Some(f64::from(s[self.n / 2]))
    }

    /// Forget everything (a reboot).
    pub fn reset(&mut self) {
        *self = Self::default();
    }
}

/// The stale-telemetry limit (ms, vehicle time) for a link delivering positions every
/// `period_ms` (measured; `None` before it is known): [`STALE_PERIODS`] periods, never below
/// the configured `floor_ms` (`link.stale_telemetry_ms`) and never above [`STALE_CAP_MS`]
/// (unless the floor is higher). 100 Hz → the floor (200 ms); 30 Hz → 200 ms; 10 Hz → 500 ms;
/// below 5 Hz the cap (1 s), which a link that slow cannot fly under (PX4 wants > 2 Hz of
/// setpoints, and the bridge sends one per position).
pub fn stale_limit_ms(floor_ms: f64, period_ms: Option<f64>) -> f64 {
    match period_ms {
        Some(p) if p.is_finite() && p > 0.0 => (STALE_PERIODS * p).min(STALE_CAP_MS).max(floor_ms),
        _ => floor_ms,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_stale_limit_scales_with_the_measured_period() {
        let mut p = PositionPeriod::default();
        assert_eq!(stale_limit_ms(200.0, p.period_ms()), 200.0);
        for _ in 0..7 {
            p.observe(100);
        }
        assert_eq!(p.period_ms(), None, "too few samples");
        p.observe(100);
        assert_eq!(p.period_ms(), Some(100.0));
        assert_eq!(stale_limit_ms(200.0, p.period_ms()), 500.0, "10 Hz link");
        // One blackout interval and a few losses do not move the median.
        p.observe(2000);
        p.observe(200);
        p.observe(200);
        assert_eq!(p.period_ms(), Some(100.0));
        // A 100 Hz link keeps the floor; a 1 Hz one is capped.
        let mut fast = PositionPeriod::default();
        for _ in 0..40 {
            fast.observe(10);
        }
        assert_eq!(stale_limit_ms(200.0, fast.period_ms()), 200.0);
        let mut slow = PositionPeriod::default();
        for _ in 0..40 {
            slow.observe(1000);
        }
        assert_eq!(stale_limit_ms(200.0, slow.period_ms()), STALE_CAP_MS);
        assert_eq!(stale_limit_ms(1500.0, slow.period_ms()), 1500.0);
        // The window forgets: a link that slows down is followed.
        for _ in 0..PERIOD_WINDOW {
            fast.observe(100);
        }
        assert_eq!(fast.period_ms(), Some(100.0));
    }

    #[test]
    fn reordered_samples_are_late_not_a_reboot() {
        let mut c = VehicleClock::default();
        assert_eq!(c.observe(1000), Tick::First);
        assert_eq!(c.observe(1020), Tick::Fresh(20));
        assert_eq!(c.observe(1060), Tick::Fresh(40));
        assert_eq!(c.observe(1040), Tick::Late); // overtaken by 1060
        assert_eq!(c.observe(1080), Tick::Fresh(20));
        assert_eq!(c.observe(1080), Tick::Duplicate);
        // Two late ones in a row are still reordering.
        assert_eq!(c.observe(1140), Tick::Fresh(60));
        assert_eq!(c.observe(1100), Tick::Late);
        assert_eq!(c.observe(1120), Tick::Late);
        assert_eq!(c.observe(1160), Tick::Fresh(20));
    }

    #[test]
    fn a_big_jump_back_is_a_reboot_at_once() {
        let mut c = VehicleClock::default();
        c.observe(60_000);
        assert_eq!(
            c.observe(4_000),
            Tick::Reboot {
                was_ms: 60_000,
                now_ms: 4_000
            }
        );
        // The new boot's clock is the reference from now on.
        assert_eq!(c.observe(4_020), Tick::Fresh(20));
        assert_eq!(c.boot(), 1);
    }

    #[test]
    fn a_quick_reboot_is_caught_by_the_run_of_old_samples() {
        let mut c = VehicleClock::default();
        c.observe(5_500);
        assert_eq!(c.observe(5_000), Tick::Late);
        assert_eq!(c.observe(5_020), Tick::Late);
        assert_eq!(
            c.observe(5_040),
            Tick::Reboot {
                was_ms: 5_500,
                now_ms: 5_040
            }
        );
        assert_eq!(c.observe(5_060), Tick::Fresh(20));
    }
}
