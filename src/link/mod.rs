//! MAVLink glue, pure (no tokio, no sockets, no clock): addresses, the frame walker, the frame
//! conversions (the only place NED/FRD meets ENU/FLU), message builders/decoders, signing
//! keys, autopilot profiles and vehicle selection. The transports are `crate::transport`; the
//! async shell is `crate::app`.

pub mod address;
pub mod clock;
pub mod discovery;
pub mod extra;
pub mod frames;
pub mod health;
pub mod latency;
pub mod messages;
pub mod parser;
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

impl Profile {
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
    fn custom_mode_encoding() {
        assert_eq!(px4::OFFBOARD.custom_mode(Profile::Px4), 393216);
        assert_eq!(px4::HOLD.custom_mode(Profile::Px4), 50593792);
        assert_eq!(px4::LAND.custom_mode(Profile::Px4), 100925440);
        assert_eq!(px4::POSCTL.custom_mode(Profile::Px4), 196608);
        assert_eq!(ardupilot::GUIDED_NOGPS.custom_mode(Profile::Ardupilot), 20);
    }
}
