//! The simulator's error type. Every message names what was wrong and where: the config key
//! (`sim.vehicle.tau must be > 0 …`), the file, or the address.

use crate::disturbance::{DisturbanceError, SpecError};
use crate::poscontrol::PosControlError;
use crate::quadrotor::{QuadConfigError, QuadrotorError};
use std::net::SocketAddr;
use std::path::PathBuf;

/// What can go wrong building or running the simulator.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    /// A configuration value is out of range or inconsistent. `key` is its path in the config
    /// file (`sim.px4.COM_OF_LOSS_T`, `server.speed`, …) or the command-line option.
    #[error("{key}{}{reason}", if reason.is_empty() { "" } else { " " })]
    Invalid {
        /// Where the value lives.
        key: String,
        /// What is wrong with it (starts with a verb: "must be > 0, got -1").
        reason: String,
    },
    /// A TOML document did not parse into the config (the message names the key).
    #[error("{0}")]
    Toml(String),
    /// A `[vehicle]` value is out of range (`vehicle.tau must be > 0 s, got 0`).
    #[error("vehicle.{0}")]
    Vehicle(#[from] QuadConfigError),
    /// A `[position_control]` gain or limit is out of range.
    #[error("position_control.{0}")]
    PositionControl(#[from] PosControlError),
    /// A `[disturbance]` parameter is out of range.
    #[error("disturbance.{0}")]
    Disturbance(#[from] DisturbanceError),
    /// The quadrotor could not be built (`vehicle ` + the model's message). The vehicle
    /// checks its config first, so this only backs up the model's own checks.
    #[error("vehicle {0}")]
    Quadrotor(#[from] QuadrotorError),
    /// An error of a table nested in another (`[sim]` in a config file): `table` is the outer
    /// tables' path, put in front of the inner error's key.
    #[error("{table}.{source}")]
    Within {
        /// The path of the table the error's key is in (`sim`).
        table: String,
        /// The error, its key relative to `table`.
        source: Box<SimError>,
    },
    /// A command-line shorthand (`--disturbance gusts:1,0.5`) did not parse; the message
    /// quotes it and says what was expected.
    #[error(transparent)]
    Spec(#[from] SpecError),
    /// A file could not be read or written.
    #[error("{}: {source}", path.display())]
    File {
        /// The file.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// The UDP socket could not be bound.
    #[error("cannot bind UDP {addr}: {source}")]
    Bind {
        /// The address asked for.
        addr: SocketAddr,
        /// The OS error.
        source: std::io::Error,
    },
    /// MAVLink 2 signing could not be set up (missing or malformed key).
    #[cfg(feature = "mavlink-shell")]
    #[error(transparent)]
    Signing(#[from] crate::signing::KeyError),
    /// Any other IO error of the running server (socket, thread).
    #[error("{context}: {source}")]
    Io {
        /// What the server was doing.
        context: &'static str,
        /// The OS error.
        source: std::io::Error,
    },
}

impl SimError {
    /// An invalid value at `key`.
    pub fn invalid(key: impl Into<String>, reason: impl Into<String>) -> Self {
        SimError::Invalid {
            key: key.into(),
            reason: reason.into(),
        }
    }

    /// The same error with `prefix.` put in front of its key (for nested config tables).
    /// Errors without a key (IO, parsing) are returned as they are.
    pub fn within(self, prefix: &str) -> Self {
        match self {
            SimError::Invalid { key, reason } => SimError::Invalid {
                key: format!("{prefix}.{key}"),
                reason,
            },
            SimError::Within { table, source } => SimError::Within {
                table: format!("{prefix}.{table}"),
                source,
            },
            e @ (SimError::Vehicle(_)
            | SimError::PositionControl(_)
            | SimError::Disturbance(_)
            | SimError::Quadrotor(_)) => SimError::Within {
                table: prefix.to_owned(),
                source: Box::new(e),
            },
            e => e,
        }
    }
}
