//! Autopilot discovery that the first packet cannot hijack, and the filter that keeps every
//! other system out once locked. Pure (no clock: the caller passes the time of each message).
//!
//! The rule ([`VehicleFilter::accept`]):
//! - with `target_sysid` configured, only that system's autopilot (compid 1) is ever heard; the
//!   filter locks onto it at its first autopilot HEARTBEAT;
//! - without it, the filter **listens** for a window ([`Discovery::window_s`], counted from the
//!   first autopilot HEARTBEAT heard) and records every autopilot that sends one (compid 1,
//!   `autopilot ≠ MAV_AUTOPILOT_INVALID`). At an autopilot HEARTBEAT after the window it
//!   decides, over the autopilots still alive (a HEARTBEAT within [`Discovery::alive_s`]):
//!   - one of them heard only once so far → keep listening (is it a stray packet, or the first
//!     heartbeat of a second vehicle? its next HEARTBEAT, or its silence, will tell);
//!   - exactly one heard at least [`MIN_HEARTBEATS`] times → lock onto it (at one of its own
//!     HEARTBEATs, so the caller can pin its address on that very packet);
//!   - several → [`Verdict::Ambiguous`], for good: the caller refuses and names them all;
//! - once locked, nothing from another system or component passes, and nothing changes the lock.
//!
//! A second vehicle, a replayed capture or a foreign autopilot flooding heartbeats before the
//! bridge starts therefore ends in a refusal naming every sysid heard, never in a lock onto
//! whichever spoke first.

use mavlink::dialects::common::{MavAutopilot, MavMessage};

use super::messages::AUTOPILOT_COMPID;

/// HEARTBEATs an autopilot must have sent (within [`Discovery::alive_s`]) to be locked onto.
pub const MIN_HEARTBEATS: u32 = 2;

/// Discovery timing, in the caller's clock (s).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Discovery {
    /// Listen this long after the first autopilot HEARTBEAT before deciding (s).
    pub window_s: f64,
    /// An autopilot without a HEARTBEAT for this long no longer counts (s).
    pub alive_s: f64,
}

impl Default for Discovery {
    /// 1.5 s window (PX4 and ArduPilot send HEARTBEAT at 1 Hz: two of them), 3 s alive (MAVSDK's
    /// heartbeat timeout).
    fn default() -> Self {
        Discovery {
            window_s: 1.5,
            alive_s: 3.0,
        }
    }
}

/// An autopilot heard during discovery.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Heard {
    /// Its system id.
    pub sysid: u8,
    /// What it says it is.
    pub autopilot: MavAutopilot,
    /// HEARTBEATs received from it.
    pub heartbeats: u32,
}

impl std::fmt::Display for Heard {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let name = match self.autopilot {
            MavAutopilot::MAV_AUTOPILOT_PX4 => "PX4".to_string(),
            MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA => "ArduPilot".to_string(),
            a => format!("{a:?}"),
        };
        write!(
            f,
            "sysid {} ({name}, {} heartbeats)",
            self.sysid, self.heartbeats
        )
    }
}

/// Where discovery stands.
#[derive(Clone, Debug, PartialEq)]
pub enum Verdict {
    /// Still listening.
    Listening,
    /// Locked onto this sysid.
    Locked(u8),
    /// Several autopilots alive and no `target_sysid`: refuse. Sorted by sysid.
    Ambiguous(Vec<Heard>),
}

#[derive(Clone, Copy, Debug)]
struct Entry {
    heard: Heard,
    last_s: f64,
}

/// Picks the vehicle to talk to and filters everyone else out. See the module docs.
#[derive(Clone, Debug)]
pub struct VehicleFilter {
    configured: Option<u8>,
    rule: Discovery,
    verdict: Verdict,
    first_s: Option<f64>,
    /// At most one entry per sysid (≤ 255).
    heard: Vec<Entry>,
}

impl VehicleFilter {
    /// `target_sysid`: `Some(id)` to talk only to that system; `rule`: the discovery timing.
    pub fn new(target_sysid: Option<u8>, rule: Discovery) -> Self {
        VehicleFilter {
            configured: target_sysid,
            rule,
            verdict: Verdict::Listening,
            first_s: None,
            heard: Vec::new(),
        }
    }

    /// The locked vehicle's sysid.
    pub fn target(&self) -> Option<u8> {
        match self.verdict {
            Verdict::Locked(t) => Some(t),
            _ => None,
        }
    }

    /// Where discovery stands.
    pub fn verdict(&self) -> &Verdict {
        &self.verdict
    }

    /// Every autopilot heard so far (sorted by sysid).
    pub fn heard(&self) -> Vec<Heard> {
        let mut v: Vec<Heard> = self.heard.iter().map(|e| e.heard).collect();
        v.sort_by_key(|h| h.sysid);
        v
    }

    /// Should a message from (`sysid`, `compid`), received at `now_s`, be processed? Only the
    /// locked autopilot's are; the message that locks is one of its HEARTBEATs.
    pub fn accept(&mut self, sysid: u8, compid: u8, msg: &MavMessage, now_s: f64) -> bool {
        if let Verdict::Locked(t) = self.verdict {
            return sysid == t && compid == AUTOPILOT_COMPID;
        }
        if compid != AUTOPILOT_COMPID {
            return false;
        }
        if let Some(c) = self.configured
            && c != sysid
        {
            return false;
        }
        let MavMessage::HEARTBEAT(h) = msg else {
            return false;
        };
        if h.autopilot == MavAutopilot::MAV_AUTOPILOT_INVALID {
            return false;
        }
        self.record(sysid, h.autopilot, now_s);
        if self.configured.is_some() {
            self.verdict = Verdict::Locked(sysid);
            return true;
        }
        if matches!(self.verdict, Verdict::Ambiguous(_)) {
            return false;
        }
        self.decide(now_s);
        self.verdict == Verdict::Locked(sysid)
    }

    fn record(&mut self, sysid: u8, autopilot: MavAutopilot, now_s: f64) {
        self.first_s.get_or_insert(now_s);
        let alive = self.rule.alive_s;
        match self.heard.iter_mut().find(|e| e.heard.sysid == sysid) {
            Some(e) => {
                // Silent for longer than `alive_s`: it starts over.
                if now_s - e.last_s > alive {
                    e.heard.heartbeats = 0;
                }
                e.heard.heartbeats = e.heard.heartbeats.saturating_add(1);
                e.heard.autopilot = autopilot;
                e.last_s = now_s;
            }
            None => self.heard.push(Entry {
                heard: Heard {
                    sysid,
                    autopilot,
                    heartbeats: 1,
                },
                last_s: now_s,
            }),
        }
    }

    fn decide(&mut self, now_s: f64) {
        let Some(first) = self.first_s else { return };
        if now_s - first < self.rule.window_s {
            return;
        }
        let alive: Vec<Heard> = self
            .heard
            .iter()
            .filter(|e| now_s - e.last_s <= self.rule.alive_s)
            .map(|e| e.heard)
            .collect();
        if alive.iter().any(|h| h.heartbeats < MIN_HEARTBEATS) {
            return; // a newcomer: wait for its next heartbeat, or its silence
        }
        match alive.as_slice() {
            [] => {}
            [one] => self.verdict = Verdict::Locked(one.sysid),
            _ => {
                let mut all = alive;
                all.sort_by_key(|h| h.sysid);
                self.verdict = Verdict::Ambiguous(all);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use mavlink::dialects::common as m;

    fn hb(autopilot: m::MavAutopilot) -> MavMessage {
        MavMessage::HEARTBEAT(m::HEARTBEAT_DATA {
            custom_mode: 0,
            mavtype: m::MavType::MAV_TYPE_QUADROTOR,
            autopilot,
            base_mode: m::MavModeFlag::empty(),
            system_status: m::MavState::MAV_STATE_STANDBY,
            mavlink_version: 3,
        })
    }

    fn px4() -> MavMessage {
        hb(m::MavAutopilot::MAV_AUTOPILOT_PX4)
    }

    fn pos() -> MavMessage {
        MavMessage::LOCAL_POSITION_NED(m::LOCAL_POSITION_NED_DATA::default())
    }

    #[test]
    fn locks_onto_a_single_autopilot_heard_consistently() {
        let mut f = VehicleFilter::new(None, Discovery::default());
        // A GCS / companion heartbeat is never a candidate.
        assert!(!f.accept(255, 190, &hb(m::MavAutopilot::MAV_AUTOPILOT_INVALID), 0.0));
        assert!(!f.accept(7, 1, &hb(m::MavAutopilot::MAV_AUTOPILOT_INVALID), 0.0));
        // Its first heartbeat does not lock; nothing of it passes while listening.
        assert!(!f.accept(1, 1, &px4(), 0.1));
        assert!(!f.accept(1, 1, &pos(), 0.2));
        assert!(!f.accept(1, 1, &px4(), 1.1), "window not over");
        assert_eq!(f.verdict(), &Verdict::Listening);
        assert!(f.accept(1, 1, &px4(), 2.1), "locks at its own heartbeat");
        assert_eq!(f.target(), Some(1));
        assert!(f.accept(1, 1, &pos(), 2.2));
        // Afterwards nothing from another system or component passes or changes the lock.
        for t in 0..50 {
            assert!(!f.accept(2, 1, &px4(), 2.3 + t as f64 * 0.1));
        }
        assert!(!f.accept(1, 2, &pos(), 9.0));
        assert_eq!(f.target(), Some(1));
    }

    #[test]
    fn two_autopilots_without_a_target_are_ambiguous_naming_both() {
        // A foreign armed autopilot at 10 Hz from before the bridge started, the vehicle at
        // 1 Hz with its first heartbeat at every phase of the foreign's window.
        for phase in [0.0, 0.3, 0.7, 0.95, 1.4] {
            let mut f = VehicleFilter::new(None, Discovery::default());
            let mut t = 0.0;
            let mut next_vehicle = phase;
            while t < 6.0 {
                if t >= next_vehicle {
                    assert!(!f.accept(1, 1, &px4(), t), "phase {phase}: locked onto 1");
                    next_vehicle += 1.0;
                }
                assert!(!f.accept(42, 1, &px4(), t), "phase {phase}: locked onto 42");
                t += 0.1;
            }
            match f.verdict() {
                Verdict::Ambiguous(all) => {
                    let ids: Vec<u8> = all.iter().map(|h| h.sysid).collect();
                    assert_eq!(ids, [1, 42], "phase {phase}");
                    let text = all.iter().map(|h| h.to_string()).collect::<Vec<_>>();
                    assert!(text[0].starts_with("sysid 1 (PX4"), "{text:?}");
                }
                v => panic!("phase {phase}: {v:?}"),
            }
            // Refused for good: not even the real vehicle's heartbeats pass.
            assert!(!f.accept(1, 1, &px4(), 7.0));
            assert_eq!(f.target(), None);
        }
    }

    #[test]
    fn a_stray_heartbeat_delays_the_lock_but_does_not_block_it() {
        let mut f = VehicleFilter::new(None, Discovery::default());
        assert!(!f.accept(1, 1, &px4(), 0.0));
        assert!(!f.accept(9, 1, &px4(), 0.5)); // once, never again
        assert!(!f.accept(1, 1, &px4(), 1.0));
        assert!(
            !f.accept(1, 1, &px4(), 2.0),
            "the stray might be a second vehicle"
        );
        assert!(!f.accept(1, 1, &px4(), 3.0));
        assert!(f.accept(1, 1, &px4(), 4.0), "stray silent > 3 s: locked");
        assert_eq!(f.target(), Some(1));
        assert_eq!(f.heard().len(), 2);
    }

    #[test]
    fn a_lost_heartbeat_does_not_hand_the_lock_to_a_foreign_autopilot() {
        // The vehicle's second heartbeat is lost: it is still alive (heard once) when the
        // window ends, so the filter waits, hears both, and refuses.
        let mut f = VehicleFilter::new(None, Discovery::default());
        assert!(!f.accept(42, 1, &px4(), 0.0));
        assert!(!f.accept(1, 1, &px4(), 0.9));
        for k in 1..30 {
            assert!(!f.accept(42, 1, &px4(), k as f64 * 0.1));
        }
        assert!(!f.accept(1, 1, &px4(), 2.9));
        assert!(!f.accept(42, 1, &px4(), 3.0));
        assert!(matches!(f.verdict(), Verdict::Ambiguous(v) if v.len() == 2));
    }

    #[test]
    fn a_configured_target_locks_at_once_and_ignores_the_rest() {
        let mut f = VehicleFilter::new(Some(2), Discovery::default());
        for k in 0..20 {
            assert!(!f.accept(42, 1, &px4(), k as f64 * 0.1));
            assert!(!f.accept(1, 1, &px4(), k as f64 * 0.1));
        }
        assert_eq!(f.target(), None);
        assert!(!f.accept(2, 1, &pos(), 2.0), "a position does not lock");
        assert!(f.accept(2, 1, &px4(), 2.0));
        assert_eq!(f.target(), Some(2));
        assert!(!f.accept(42, 1, &px4(), 2.1));
    }
}
