//! MAVLink 2 message signing on the bridge's connection: the key (32 bytes, 64 hex characters
//! from `--signing-key-file FILE` or `$ADP_MAVLINK_SIGNING_KEY`, never logged, zeroed when
//! dropped) and rust-mavlink's `SigningConfig` for the connection, so that everything the bridge
//! sends is signed and signed input is verified (bad signatures and replays dropped).
//!
//! Fail closed: a key file that is given but missing, unreadable, malformed or all zeros is an
//! error, and so is `require_signing` without any key. With `require_signing` the bridge also
//! drops unsigned input (the vehicle must sign its telemetry).
//!
//! The simulator reads the same file format with its own code (`adp_sim::signing`): deliberately
//! not shared, the bridge does not link the simulator, and the end-to-end tests check the two
//! against each other.

use std::path::{Path, PathBuf};

use mavlink::SigningConfig;
use zeroize::{Zeroize, Zeroizing};

/// The environment variable holding the key when no file is given.
pub const KEY_ENV: &str = "ADP_MAVLINK_SIGNING_KEY";

/// Link id the bridge signs with (one link).
pub const LINK_ID: u8 = 1;

/// A 32-byte MAVLink 2 signing key. `Debug` never shows it, there is no `Display`, and its
/// bytes are overwritten with zeros when it is dropped.
#[derive(Clone, PartialEq, Eq)]
pub struct SigningKey([u8; 32]);

impl std::fmt::Debug for SigningKey {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("SigningKey(<redacted>)")
    }
}

impl Drop for SigningKey {
    fn drop(&mut self) {
        self.0.zeroize();
    }
}

impl SigningKey {
    /// The raw key bytes (for the signing code only; never print them).
    pub fn bytes(&self) -> &[u8; 32] {
        &self.0
    }
}

/// Why a key could not be had. Messages name the source and the reason, never key material.
#[derive(Debug, thiserror::Error)]
pub enum KeyError {
    /// Signing required but no key given.
    #[error(
        "message signing is required but no key was given (use --signing-key-file FILE or set {KEY_ENV})"
    )]
    Missing,
    /// The key file could not be read.
    #[error("cannot read the signing key file {path}: {source}")]
    Unreadable {
        /// The file.
        path: PathBuf,
        /// The IO error.
        source: std::io::Error,
    },
    /// Not 64 hex characters.
    #[error("the signing key from {from} is malformed: {reason}")]
    Malformed {
        /// Where it came from (file path or variable name).
        from: String,
        /// What is wrong.
        reason: String,
    },
    /// All zero bytes (a placeholder, not a secret).
    #[error("the signing key from {from} is all zeros: refusing to sign with it")]
    AllZero {
        /// Where it came from.
        from: String,
    },
}

/// Parse a key: exactly 64 hex characters (surrounding whitespace ignored).
pub fn parse_key(text: &str, from: &str) -> Result<SigningKey, KeyError> {
    let bad = |reason: String| KeyError::Malformed {
        from: from.to_string(),
        reason,
    };
    let t = text.trim();
    let mut key = SigningKey([0; 32]);
    hex::decode_to_slice(t, &mut key.0).map_err(|e| {
        bad(match e {
            hex::FromHexError::InvalidHexCharacter { index, .. } => {
                format!("non-hex character at position {}", index + 1)
            }
            _ => format!(
                "expected 64 hex characters (32 bytes), got {} characters",
                t.chars().count()
            ),
        })
    })?;
    if key.0.iter().all(|b| *b == 0) {
        return Err(KeyError::AllZero {
            from: from.to_string(),
        });
    }
    Ok(key)
}

/// The key to use: from `key_file` if given, else `$ADP_MAVLINK_SIGNING_KEY`; with `require`,
/// no key at all is an error. `Ok(None)`: signing off.
pub fn resolve(key_file: Option<&Path>, require: bool) -> Result<Option<SigningKey>, KeyError> {
    let key = match key_file {
        Some(p) => {
            let text = Zeroizing::new(std::fs::read_to_string(p).map_err(|source| {
                KeyError::Unreadable {
                    path: p.to_path_buf(),
                    source,
                }
            })?);
            Some(parse_key(&text, &p.display().to_string())?)
        }
        None => match std::env::var(KEY_ENV) {
            Ok(v) => Some(parse_key(&Zeroizing::new(v), &format!("${KEY_ENV}"))?),
            Err(std::env::VarError::NotPresent) => None,
            Err(std::env::VarError::NotUnicode(_)) => {
                return Err(KeyError::Malformed {
                    from: format!("${KEY_ENV}"),
                    reason: "not valid UTF-8".into(),
                });
            }
        },
    };
    match key {
        None if require => Err(KeyError::Missing),
        k => Ok(k),
    }
}

/// rust-mavlink's signing configuration: sign everything sent; accept unsigned input only
/// when signing is not `require`d.
pub fn config(key: &SigningKey, require: bool) -> SigningConfig {
    SigningConfig::new(*key.bytes(), LINK_ID, true, !require)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keys_parse_and_bad_ones_are_named_without_their_content() {
        let good = "00112233445566778899aabbccddeeff00112233445566778899AABBCCDDEEFF";
        let k = parse_key(&format!("  {good}\n"), "f").unwrap();
        assert_eq!(k.bytes()[1], 0x11);
        assert_eq!(format!("{k:?}"), "SigningKey(<redacted>)");
        let short = parse_key("abcd", "f").unwrap_err().to_string();
        assert!(
            short.contains("64 hex characters") && short.contains("got 4"),
            "{short}"
        );
        let mut bad = good.to_string();
        bad.replace_range(10..11, "z");
        let e = parse_key(&bad, "f").unwrap_err().to_string();
        assert!(e.contains("position 11") && !e.contains(good), "{e}");
        let zeros = "0".repeat(64);
        assert!(matches!(
            parse_key(&zeros, "f"),
            Err(KeyError::AllZero { .. })
        ));
    }
}
