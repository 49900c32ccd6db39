//! MAVLink glue, pure (no tokio, no sockets, no clock): addresses, the frame walker, the frame
//! conversions (the only place NED/FRD meets ENU/FLU), message builders/decoders, signing
//! keys, autopilot profiles and vehicle selection. The transports are `crate::transport`; the
//! async shell is `crate::app`.

pub mod address;
pub mod budget;
pub mod clock;
pub mod discovery;
pub mod extra;
pub mod frames;
pub mod health;
pub mod latency;
pub mod messages;
pub mod parser;
pub mod ratewatch;
pub mod signing;

use serde::{Deserialize, Serialize};

pub use discovery::{Discovery, Heard, VehicleFilter, Verdict};
pub use parser::{Inbound, Received, Rejection};

/// Errors of the link layer.
#[derive(Debug, thiserror::Error)]
pub enum LinkError {
    /// An address string could not be understood.
    #[error("bad connection address `{address}`: {reason}")]
    Address {
        /// What was given.
        address: String,
        /// Why it was rejected.
        reason: &'static str,
    },
    /// Opening the transport failed.
    #[error("cannot open `{address}`: {source}")]
    Open {
        /// The (normalized) address.
        address: String,
        /// The IO error.
        source: std::io::Error,
    },
}

/// Which autopilot semantics to speak.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum Profile {
    /// PX4: OFFBOARD (main 6), hold = AUTO_LOITER, normalized thrust 0..1.
    #[default]
    Px4,
    /// ArduPilot Copter: GUIDED_NOGPS (20); thrust as thrust needs GUID_OPTIONS bit 3.
    Ardupilot,
}

/// A flight mode as (DO_SET_MODE param2, param3) and its HEARTBEAT.custom_mode.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Mode {
    /// DO_SET_MODE param2 (PX4 main mode / ArduPilot mode number).
    pub main: u8,
    /// DO_SET_MODE param3 (PX4 sub mode; 0 for ArduPilot).
    pub sub: u8,
}

impl Mode {
    /// HEARTBEAT.custom_mode for this mode under `profile`.
    pub fn custom_mode(self, profile: Profile) -> u32 {
        match profile {
            Profile::Px4 => (self.main as u32) << 16 | (self.sub as u32) << 24,
            Profile::Ardupilot => self.main as u32,
        }
    }
}

/// PX4 custom modes (protocol.md §1.3).
pub mod px4 {
    use super::Mode;
    /// OFFBOARD.
    pub const OFFBOARD: Mode = Mode { main: 6, sub: 0 };
    /// AUTO_LOITER (MAVSDK "Hold").
    pub const HOLD: Mode = Mode { main: 4, sub: 3 };
    /// AUTO_LAND.
    pub const LAND: Mode = Mode { main: 4, sub: 6 };
    /// POSCTL (PX4's offboard-loss failsafe mode).
    pub const POSCTL: Mode = Mode { main: 3, sub: 0 };
}

/// ArduPilot Copter modes.
pub mod ardupilot {
    use super::Mode;
    /// GUIDED_NOGPS: takes SET_ATTITUDE_TARGET without position estimate.
    pub const GUIDED_NOGPS: Mode = Mode { main: 20, sub: 0 };
    /// LOITER (hold position).
    pub const LOITER: Mode = Mode { main: 5, sub: 0 };
    /// LAND.
    pub const LAND: Mode = Mode { main: 9, sub: 0 };
    /// GUID_OPTIONS bit 3: SetAttitudeTarget thrust is thrust, not climb rate.
    pub const GUID_OPTIONS_THRUST_AS_THRUST: i64 = 8;
}

/// The name of HEARTBEAT.custom_mode `custom_mode` under `profile`, as the autopilot's own
/// ground stations show it: PX4's main/sub mode names (`commander_state` / `px4_custom_mode.h`:
/// "AUTO_LOITER", "POSCTL", "OFFBOARD", …), ArduPilot Copter's mode names (`mode.h`:
/// "GUIDED_NOGPS", "LAND", "RTL", …); an unknown number is given as such.
pub fn mode_name(profile: Profile, custom_mode: u32) -> String {
    let known = match profile {
        Profile::Px4 => {
            let main = (custom_mode >> 16) & 0xff;
            let sub = custom_mode >> 24;
            match (main, sub) {
                (1, _) => Some("MANUAL"),
                (2, _) => Some("ALTCTL"),
                (3, 0) => Some("POSCTL"),
                (3, 1) => Some("POSCTL_ORBIT"),
                (3, 2) => Some("POSCTL_SLOW"),
                (4, 1) => Some("AUTO_READY"),
                (4, 2) => Some("AUTO_TAKEOFF"),
                (4, 3) => Some("AUTO_LOITER"),
                (4, 4) => Some("AUTO_MISSION"),
                (4, 5) => Some("AUTO_RTL"),
                (4, 6) => Some("AUTO_LAND"),
                (4, 8) => Some("AUTO_FOLLOW_TARGET"),
                (4, 9) => Some("AUTO_PRECLAND"),
                (4, 10) => Some("AUTO_VTOL_TAKEOFF"),
                (5, _) => Some("ACRO"),
                (6, _) => Some("OFFBOARD"),
                (7, _) => Some("STABILIZED"),
                (8, _) => Some("RATTITUDE"),
                (9, _) => Some("TERMINATION"),
                _ => None,
            }
        }
        Profile::Ardupilot => match custom_mode {
            0 => Some("STABILIZE"),
            1 => Some("ACRO"),
            2 => Some("ALT_HOLD"),
            3 => Some("AUTO"),
            4 => Some("GUIDED"),
            5 => Some("LOITER"),
            6 => Some("RTL"),
            7 => Some("CIRCLE"),
            9 => Some("LAND"),
            11 => Some("DRIFT"),
            13 => Some("SPORT"),
            14 => Some("FLIP"),
            15 => Some("AUTOTUNE"),
            16 => Some("POSHOLD"),
            17 => Some("BRAKE"),
            18 => Some("THROW"),
            19 => Some("AVOID_ADSB"),
            20 => Some("GUIDED_NOGPS"),
            21 => Some("SMART_RTL"),
            22 => Some("FLOWHOLD"),
            23 => Some("FOLLOW"),
            24 => Some("ZIGZAG"),
            25 => Some("SYSTEMID"),
            26 => Some("AUTOROTATE"),
            27 => Some("AUTO_RTL"),
            28 => Some("TURTLE"),
            _ => None,
        },
    };
    match known {
        Some(n) => n.to_string(),
        None => format!("custom_mode {custom_mode}"),
    }
}

impl Profile {
    /// The external-control mode's name ("OFFBOARD", "GUIDED_NOGPS").
    pub fn offboard_name(self) -> String {
        mode_name(self, self.offboard().custom_mode(self))
    }

    /// The external-control mode.
    pub fn offboard(self) -> Mode {
        match self {
            Profile::Px4 => px4::OFFBOARD,
            Profile::Ardupilot => ardupilot::GUIDED_NOGPS,
        }
    }
    /// The position-hold mode.
    pub fn hold(self) -> Mode {
        match self {
            Profile::Px4 => px4::HOLD,
            Profile::Ardupilot => ardupilot::LOITER,
        }
    }
    /// The landing mode (PX4 lands on NAV_LAND; the mode is what HEARTBEAT shows).
    pub fn land(self) -> Mode {
        match self {
            Profile::Px4 => px4::LAND,
            Profile::Ardupilot => ardupilot::LAND,
        }
    }
    /// The command that lands: PX4 NAV_LAND (AUTO_LAND at the current position); ArduPilot
    /// the LAND mode (as its GCSs do).
    pub fn land_command(self) -> messages::Command {
        match self {
            Profile::Px4 => messages::Command::Land,
            Profile::Ardupilot => messages::Command::SetMode(ardupilot::LAND),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn modes_are_named_as_the_autopilots_name_them() {
        let px = |m: Mode| mode_name(Profile::Px4, m.custom_mode(Profile::Px4));
        assert_eq!(px(px4::OFFBOARD), "OFFBOARD");
        assert_eq!(px(px4::HOLD), "AUTO_LOITER");
        assert_eq!(px(px4::LAND), "AUTO_LAND");
        assert_eq!(px(px4::POSCTL), "POSCTL");
        assert_eq!(mode_name(Profile::Px4, 50_593_792), "AUTO_LOITER");
        assert_eq!(mode_name(Profile::Px4, (4 << 16) | (5 << 24)), "AUTO_RTL");
        assert_eq!(mode_name(Profile::Ardupilot, 20), "GUIDED_NOGPS");
        assert_eq!(mode_name(Profile::Ardupilot, 9), "LAND");
        assert_eq!(mode_name(Profile::Ardupilot, 6), "RTL");
        assert_eq!(mode_name(Profile::Ardupilot, 99), "custom_mode 99");
        assert_eq!(mode_name(Profile::Px4, 12 << 16), "custom_mode 786432");
        assert_eq!(Profile::Ardupilot.offboard_name(), "GUIDED_NOGPS");
        assert_eq!(Profile::Px4.offboard_name(), "OFFBOARD");
    }

    #[test]
    fn custom_mode_encoding() {
        assert_eq!(px4::OFFBOARD.custom_mode(Profile::Px4), 393216);
        assert_eq!(px4::HOLD.custom_mode(Profile::Px4), 50593792);
        assert_eq!(px4::LAND.custom_mode(Profile::Px4), 100925440);
        assert_eq!(px4::POSCTL.custom_mode(Profile::Px4), 196608);
        assert_eq!(ardupilot::GUIDED_NOGPS.custom_mode(Profile::Ardupilot), 20);
    }
}
