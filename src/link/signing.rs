//! MAVLink 2 message signing on the bridge's connection: the key (32 bytes, 64 hex
//! characters from `--signing-key-file FILE` or `$ADP_MAVLINK_SIGNING_KEY`, never logged)
//! and rust-mavlink's `SigningConfig`/`SigningData` on the connection (the bridge's UDP
//! transport or rust-mavlink's own), so that everything the bridge sends is signed and signed
//! input is verified (bad signatures and replays dropped, and counted on UDP).
//!
//! Fail closed: a key file that is given but missing, unreadable, malformed or all zeros is an
//! error, and so is `require_signing` without any key. With `require_signing` the bridge also
//! drops unsigned input (the vehicle must sign its telemetry).
//!
//! The key parsing is adp-sim's (one definition of the file format for both programs); the
//! verification paths are independent (rust-mavlink's `SigningData` here, `adp_sim::signing`
//! in the simulator), so the end-to-end tests check two implementations against each other.

use std::path::Path;

use mavlink::SigningConfig;

pub use adp_sim::signing::{KEY_ENV, KeyError, SigningKey, load_key, parse_key, require_key};

/// Link id the bridge signs with (one link).
pub const LINK_ID: u8 = 1;

/// The key to use: from `key_file` if given, else `$ADP_MAVLINK_SIGNING_KEY`; with `require`,
/// no key at all is an error. `Ok(None)`: signing off.
pub fn resolve(key_file: Option<&Path>, require: bool) -> Result<Option<SigningKey>, KeyError> {
    if require {
        require_key(key_file, KEY_ENV).map(Some)
    } else {
        load_key(key_file, KEY_ENV)
    }
}

/// rust-mavlink's signing configuration: sign everything sent; accept unsigned input only
/// when signing is not `require`d.
pub fn config(key: &SigningKey, require: bool) -> SigningConfig {
    SigningConfig::new(*key.bytes(), LINK_ID, true, !require)
}
