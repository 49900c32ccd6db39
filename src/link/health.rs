//! Is the vehicle ready to arm? (pure). What the autopilot reports about it — SYS_STATUS's
//! pre-arm bit, ArduPilot's EKF_STATUS_REPORT, HEARTBEAT.system_status, the position stream —
//! gathered in [`Health`], and [`missing`]: what the bridge still waits for before arming, per
//! autopilot, each with a line a person can act on. The supervisor's readiness wait
//! (`app::readiness`) prints them and names what never came on a timeout.
//!
//! - **PX4**: a valid local position (PX4 streams LOCAL_POSITION_NED only while it has one)
//!   and its pre-flight checks passed (SYS_STATUS health bit `MAV_SYS_STATUS_PREARM_CHECK`;
//!   PX4 sets the health bit without the present bit).
//! - **ArduPilot**: its EKF using an absolute position (EKF_STATUS_REPORT: attitude, velocity,
//!   horizontal position relative and absolute — which needs the EKF origin —, vertical
//!   position; not in constant-position mode), a position stream (ArduPilot sends
//!   LOCAL_POSITION_NED only once the EKF has a position: ≈ 40 s after a SITL boot, when "EKF3
//!   IMU0 is using GPS"), and its pre-arm checks passed (the same SYS_STATUS bit).
//!
//! A report the vehicle never sends cannot hold the flight forever: once `grace_over` (the
//! caller's few seconds), a missing SYS_STATUS or EKF_STATUS_REPORT is no longer waited for
//! (the caller says so); a report that did arrive must be good.

use mavlink::dialects::common::MavState;

use super::Profile;
use super::extra::{EkfStatusReport, ekf};

/// SYS_STATUS sensor bit MAV_SYS_STATUS_PREARM_CHECK: the autopilot's pre-arm checks.
pub const PREARM_CHECK: u32 = 1 << 28;

/// The EKF_STATUS_REPORT bits ArduPilot must report before the bridge arms: a full position
/// and velocity solution on an origin.
pub const EKF_NEEDED: u16 = ekf::ATTITUDE
    | ekf::VELOCITY_HORIZ
    | ekf::VELOCITY_VERT
    | ekf::POS_HORIZ_REL
    | ekf::POS_HORIZ_ABS
    | ekf::POS_VERT_ABS;
/// EKF_STATUS_REPORT bits that must be clear.
pub const EKF_FORBIDDEN: u16 = ekf::CONST_POS_MODE | ekf::UNINITIALIZED;

/// SYS_STATUS's three sensor bitmasks.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct SensorBits {
    /// onboard_control_sensors_present.
    pub present: u32,
    /// onboard_control_sensors_enabled.
    pub enabled: u32,
    /// onboard_control_sensors_health.
    pub health: u32,
}

impl SensorBits {
    /// The pre-arm checks passed (health bit; PX4 sets it without the present bit).
    pub fn prearm_ok(&self) -> bool {
        self.health & PREARM_CHECK != 0
    }

    /// The report carries the pre-arm bit at all (present, enabled or healthy). Older PX4 and
    /// other stacks never set it: their pre-arm state is only known from the ARM answer.
    pub fn reports_prearm(&self) -> bool {
        (self.present | self.enabled | self.health) & PREARM_CHECK != 0
    }
}

/// Where the landed state comes from.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum LandedSource {
    /// Nothing reported it yet.
    #[default]
    None,
    /// EXTENDED_SYS_STATE.landed_state.
    ExtendedSysState,
    /// ArduPilot's HEARTBEAT.system_status: STANDBY while `land_complete`, ACTIVE in the air
    /// (GCS_MAVLINK_Copter::vehicle_system_status); used until EXTENDED_SYS_STATE arrives.
    Heartbeat,
}

/// What the vehicle reported about its health (latest of each).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Health {
    /// SYS_STATUS.
    pub sys_status: Option<SensorBits>,
    /// ArduPilot's EKF_STATUS_REPORT.
    pub ekf: Option<EkfStatusReport>,
    /// HEARTBEAT.system_status.
    pub system_status: Option<MavState>,
    /// Where [`super::messages::Landed`] comes from.
    pub landed_source: LandedSource,
    /// ATTITUDE_QUATERNION messages received.
    pub attitude_quaternions: u64,
    /// ATTITUDE (Euler) messages received (the attitude when no quaternion comes).
    pub attitude_eulers: u64,
    /// Some SYS_STATUS so far carried the pre-arm bit ([`SensorBits::reports_prearm`]).
    pub prearm_reported: bool,
}

impl Health {
    /// SYS_STATUS comes, but none so far carried the pre-arm bit: an autopilot that does not
    /// report its pre-arm checks there (or has not yet: PX4 sets it once its checks pass).
    pub fn prearm_unreported(&self) -> bool {
        self.sys_status.is_some() && !self.prearm_reported
    }
}

/// The position stream, as the caller sees it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum PositionState {
    /// No LOCAL_POSITION_NED yet.
    Never,
    /// The last one is older than the stale limit.
    Stale,
    /// Fresh and finite.
    Fresh,
}

/// One thing the bridge still waits for before arming.
#[derive(Clone, Debug, PartialEq)]
pub enum Missing {
    /// A fresh LOCAL_POSITION_NED.
    Position(PositionState),
    /// A report not received yet (message name).
    Report(&'static str),
    /// ArduPilot's EKF lacks these needed bits, or has a forbidden one.
    Ekf {
        /// The flags reported.
        flags: u16,
    },
    /// SYS_STATUS: pre-arm checks not passed.
    PreArm,
}

impl std::fmt::Display for Missing {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Missing::Position(PositionState::Never) => {
                write!(f, "a position estimate (no LOCAL_POSITION_NED yet)")
            }
            Missing::Position(_) => write!(f, "a fresh position (LOCAL_POSITION_NED stopped)"),
            Missing::Report(m) => write!(f, "{m} (none received yet)"),
            Missing::Ekf { flags } => {
                let lacking = EKF_NEEDED & !flags;
                let mut parts = Vec::new();
                if lacking != 0 {
                    parts.push(format!("no {}", ekf::describe(lacking)));
                }
                if flags & EKF_FORBIDDEN != 0 {
                    parts.push(ekf::describe(flags & EKF_FORBIDDEN));
                }
                write!(
                    f,
                    "the EKF to use an absolute position: {} (EKF_STATUS_REPORT flags {flags:#06x})",
                    parts.join("; ")
                )
            }
            Missing::PreArm => write!(
                f,
                "the autopilot's pre-arm checks (SYS_STATUS MAV_SYS_STATUS_PREARM_CHECK not healthy)"
            ),
        }
    }
}

/// The reports `profile` is asked for and waited for (message names), in the order
/// [`missing`] lists them.
pub fn reports(profile: Profile) -> &'static [&'static str] {
    match profile {
        Profile::Px4 => &["SYS_STATUS"],
        Profile::Ardupilot => &["EKF_STATUS_REPORT", "SYS_STATUS"],
    }
}

/// What `profile`'s vehicle still lacks before arming, given its `health` and `position`;
/// empty when ready. `grace_over`: reports never received are no longer waited for.
pub fn missing(
    profile: Profile,
    health: &Health,
    position: PositionState,
    grace_over: bool,
) -> Vec<Missing> {
    let mut m = Vec::new();
    if profile == Profile::Ardupilot {
        match health.ekf {
            Some(r) if r.flags & EKF_NEEDED != EKF_NEEDED || r.flags & EKF_FORBIDDEN != 0 => {
                m.push(Missing::Ekf { flags: r.flags })
            }
            Some(_) => {}
            None if !grace_over => m.push(Missing::Report("EKF_STATUS_REPORT")),
            None => {}
        }
    }
    if position != PositionState::Fresh {
        m.push(Missing::Position(position));
    }
    match health.sys_status {
        Some(s) if !s.prearm_ok() => m.push(Missing::PreArm),
        Some(_) => {}
        None if !grace_over => m.push(Missing::Report("SYS_STATUS")),
        None => {}
    }
    m
}

/// The landed state ArduPilot's HEARTBEAT.system_status implies: `Some(true)` on the ground
/// (STANDBY: `land_complete`), `Some(false)` flying (ACTIVE), `None` otherwise (BOOT,
/// CRITICAL — a failsafe, either way —, …). PX4's STANDBY means disarmed, not landed: `None`.
pub fn landed_from_heartbeat(profile: Profile, status: MavState) -> Option<bool> {
    match (profile, status) {
        (Profile::Ardupilot, MavState::MAV_STATE_STANDBY) => Some(true),
        (Profile::Ardupilot, MavState::MAV_STATE_ACTIVE) => Some(false),
        _ => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn report(flags: u16) -> EkfStatusReport {
        EkfStatusReport {
            flags,
            velocity_variance: 0.0,
            pos_horiz_variance: 0.0,
            pos_vert_variance: 0.0,
            compass_variance: 0.0,
            terrain_alt_variance: 0.0,
        }
    }

    fn bits(health: u32) -> SensorBits {
        SensorBits {
            present: PREARM_CHECK,
            enabled: PREARM_CHECK,
            health,
        }
    }

    #[test]
    fn ardupilot_waits_for_the_ekf_the_position_and_its_prearm_checks() {
        use PositionState::*;
        let ap = Profile::Ardupilot;
        let mut h = Health::default();
        // Nothing reported yet.
        assert_eq!(
            missing(ap, &h, Never, false),
            vec![
                Missing::Report("EKF_STATUS_REPORT"),
                Missing::Position(Never),
                Missing::Report("SYS_STATUS")
            ]
        );
        // As observed on ArduPilot SITL 23 s after boot: pre-arm good (GUIDED_NOGPS could
        // arm), EKF in constant-position mode, no LOCAL_POSITION_NED.
        h.ekf = Some(report(0x00a7));
        h.sys_status = Some(bits(PREARM_CHECK));
        let m = missing(ap, &h, Never, true);
        assert_eq!(
            m,
            vec![Missing::Ekf { flags: 0x00a7 }, Missing::Position(Never)]
        );
        assert_eq!(
            m[0].to_string(),
            "the EKF to use an absolute position: no horizontal position (relative), \
             horizontal position (absolute); constant-position mode (EKF_STATUS_REPORT flags 0x00a7)"
        );
        // 41 s: "EKF3 IMU0 is using GPS", flags 0x033f, positions flow.
        h.ekf = Some(report(0x033f));
        assert_eq!(missing(ap, &h, Fresh, true), vec![]);
        // A failing pre-arm check holds it.
        h.sys_status = Some(bits(0));
        assert_eq!(missing(ap, &h, Fresh, true), vec![Missing::PreArm]);
    }

    #[test]
    fn px4_waits_for_a_position_and_its_health_bit() {
        use PositionState::*;
        let px4 = Profile::Px4;
        let mut h = Health::default();
        assert_eq!(
            missing(px4, &h, Fresh, false),
            vec![Missing::Report("SYS_STATUS")]
        );
        // A vehicle that sends no SYS_STATUS is not waited for past the grace period.
        assert_eq!(missing(px4, &h, Fresh, true), vec![]);
        // PX4 SIH (observed): present 0x300402f (no PREARM bit), health 0x1320c83f (PREARM).
        h.sys_status = Some(SensorBits {
            present: 0x0300_402f,
            enabled: 0x0301_402f,
            health: 0x1320_c83f,
        });
        assert_eq!(missing(px4, &h, Fresh, false), vec![]);
        assert_eq!(
            missing(px4, &h, Stale, false),
            vec![Missing::Position(Stale)]
        );
        // An EKF report is not asked of PX4.
        h.ekf = Some(report(0));
        assert_eq!(missing(px4, &h, Fresh, false), vec![]);
    }

    #[test]
    fn ardupilot_heartbeat_status_is_its_landed_state() {
        use MavState::*;
        assert_eq!(
            landed_from_heartbeat(Profile::Ardupilot, MAV_STATE_STANDBY),
            Some(true)
        );
        assert_eq!(
            landed_from_heartbeat(Profile::Ardupilot, MAV_STATE_ACTIVE),
            Some(false)
        );
        assert_eq!(
            landed_from_heartbeat(Profile::Ardupilot, MAV_STATE_CRITICAL),
            None
        );
        assert_eq!(landed_from_heartbeat(Profile::Px4, MAV_STATE_STANDBY), None);
    }
}
