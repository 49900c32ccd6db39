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

#[cfg(test)]
mod tests {
    use super::*;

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
