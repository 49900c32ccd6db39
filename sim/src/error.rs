//! The simulator's error type. Every message names what was wrong and where: the config key
//! (`sim.vehicle.tau must be > 0 …`), the file, or the address.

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
    /// A command-line shorthand (`--disturbance gusts:1,0.5`) did not parse; the message
    /// quotes it and says what was expected.
    #[error("{0}")]
    Spec(String),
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
    pub fn within(self, prefix: &str) -> Self {
        match self {
            SimError::Invalid { key, reason } => SimError::Invalid {
                key: format!("{prefix}.{key}"),
                reason,
            },
            e => e,
        }
    }
}

/// An invalid value from a message of the form "`field` must be …" (key = the first word).
pub(crate) fn field(msg: String) -> SimError {
    match msg.split_once(' ') {
        Some((field, reason)) => SimError::invalid(field, reason),
        None => SimError::invalid(msg, ""),
    }
}

/// The physics modules validate with `Result<(), String>` messages of the form
/// "`field` must be …"; this makes one an [`SimError::Invalid`] whose key is `prefix.field`
/// (so it reads exactly as `prefix.` + the message).
#[cfg(feature = "mavlink-shell")]
pub(crate) fn from_field_message(prefix: &str, msg: String) -> SimError {
    match msg.split_once(' ') {
        Some((field, reason)) => SimError::invalid(format!("{prefix}.{field}"), reason),
        None => SimError::invalid(format!("{prefix}.{msg}"), ""),
    }
}
