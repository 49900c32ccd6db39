//! MAVLink 2 message signing for the simulator (<https://mavlink.io/en/guide/message_signing.html>):
//! the secret key (32 bytes, given as 64 hex characters in a file or an environment variable,
//! never logged), a [`Verifier`] that keeps only correctly signed, fresh frames of a datagram
//! and counts what it drops and why, and a [`Signer`] for outgoing messages.
//!
//! Fail closed: a missing, unreadable, malformed or all-zero key is an error (PX4 accepts
//! everything in that case, PX4#26813; we don't).
//!
//! Verification follows the spec (and rust-mavlink's `SigningData`): the 48-bit signature is
//! the first 6 bytes of SHA-256(key ‖ frame from STX to CRC ‖ link id ‖ timestamp); the
//! timestamp (10 µs units since 2015-01-01) must grow on each (link id, sysid, compid)
//! stream, and a new stream may not start more than a minute behind the newest timestamp seen
//! (or the local clock). MAVLink 1 frames cannot be signed and are rejected.

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::time::SystemTime;

use mavlink::dialects::common::MavMessage;
use mavlink::{
    MAVLinkV2MessageRaw, MavHeader, MavlinkVersion, Message, SigningConfig, SigningData,
};

/// Environment variable holding the key (64 hex characters) when no key file is given.
pub const KEY_ENV: &str = "ADP_MAVLINK_SIGNING_KEY";

// Deliberately not shared with the bridge's `adp_bridge::link::signing` (the same key format,
// errors and checks, written twice): adp-sim never depends on adp-bridge, so that a bug in one
// key parser is caught end to end by the other instead of cancelling out.

/// A 32-byte MAVLink 2 signing key. `Debug` never shows it; there is no `Display`.
#[derive(Clone, PartialEq, Eq)]
pub struct SigningKey([u8; 32]);

impl std::fmt::Debug for SigningKey {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("SigningKey(<redacted>)")
    }
}

impl Drop for SigningKey {
    /// The secret does not outlive the key (nor linger in freed memory).
    fn drop(&mut self) {
        zeroize::Zeroize::zeroize(&mut self.0);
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
    let t = text.trim();
    let bad = |reason: String| KeyError::Malformed {
        from: from.to_string(),
        reason,
    };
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

/// The key from `file` if given, else from the environment variable `env` (None if it is
/// unset). `Ok(None)` = no key configured.
pub fn load_key(file: Option<&Path>, env: &str) -> Result<Option<SigningKey>, KeyError> {
    if let Some(p) = file {
        let text = std::fs::read_to_string(p).map_err(|source| KeyError::Unreadable {
            path: p.to_path_buf(),
            source,
        })?;
        return parse_key(&text, &p.display().to_string()).map(Some);
    }
    match std::env::var(env) {
        Ok(v) => parse_key(&v, &format!("${env}")).map(Some),
        Err(std::env::VarError::NotPresent) => Ok(None),
        Err(std::env::VarError::NotUnicode(_)) => Err(KeyError::Malformed {
            from: format!("${env}"),
            reason: "not valid UTF-8".into(),
        }),
    }
}

/// Like [`load_key`], but a missing key is an error too (for `--require-signing`).
pub fn require_key(file: Option<&Path>, env: &str) -> Result<SigningKey, KeyError> {
    load_key(file, env)?.ok_or(KeyError::Missing)
}

/// Current signing timestamp: 10 µs units since 2015-01-01 00:00 UTC.
pub fn now_timestamp() -> u64 {
    let us = SystemTime::now()
        .duration_since(SystemTime::UNIX_EPOCH)
        .map(|d| d.as_micros())
        .unwrap_or(0);
    (us.saturating_sub(1_420_070_400u128 * 1_000_000) / 10) as u64
}

/// A minute in signing-timestamp units.
const ONE_MINUTE: u64 = 60 * 1000 * 100;

/// Why a frame was dropped.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Rejection {
    /// MAVLink 2 without a signature, or MAVLink 1 (cannot be signed).
    Unsigned,
    /// Signature does not match the key.
    BadSignature,
    /// Timestamp not newer than the stream's last one, or a new stream a minute too old.
    Replayed,
    /// Not a complete frame (junk, truncated, unsupported flags).
    Malformed,
}

/// What the verifier dropped, by reason and by kind of message.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct SigningStats {
    /// Frames with a valid, fresh signature.
    pub accepted: u64,
    /// Unsigned frames let through because unsigned input is allowed (signing not required).
    pub unsigned_allowed: u64,
    /// Unsigned (MAVLink 2 unsigned or MAVLink 1).
    pub unsigned: u64,
    /// Wrong signature.
    pub bad_signature: u64,
    /// Replayed / stale timestamp.
    pub replayed: u64,
    /// Junk / truncated.
    pub malformed: u64,
    /// Of the dropped frames: commands (COMMAND_LONG, COMMAND_INT, SET_MODE, PARAM_SET).
    pub rejected_commands: u64,
    /// Of the dropped frames: setpoints (SET_ATTITUDE_TARGET, SET_POSITION_TARGET_*).
    pub rejected_setpoints: u64,
}

impl SigningStats {
    /// All dropped frames.
    pub fn rejected(&self) -> u64 {
        self.unsigned + self.bad_signature + self.replayed + self.malformed
    }
}

fn is_command(id: u32) -> bool {
    matches!(id, 11 | 23 | 75 | 76)
}

fn is_setpoint(id: u32) -> bool {
    matches!(id, 82 | 84 | 86)
}

/// Keeps the correctly signed, fresh frames of each datagram.
#[derive(Debug)]
pub struct Verifier {
    key: SigningKey,
    streams: HashMap<(u8, u32, u8), u64>,
    newest: u64,
    allow_unsigned: bool,
    stats: SigningStats,
}

impl Verifier {
    /// A verifier for `key` that drops unsigned frames (`--require-signing`).
    pub fn new(key: SigningKey) -> Self {
        Verifier {
            key,
            streams: HashMap::new(),
            newest: 0,
            allow_unsigned: false,
            stats: SigningStats::default(),
        }
    }

    /// Let unsigned frames (MAVLink 1 and unsigned 2) through; signed ones must still verify.
    pub fn allowing_unsigned(mut self, allow: bool) -> Self {
        self.allow_unsigned = allow;
        self
    }

    /// Counters so far.
    pub fn stats(&self) -> &SigningStats {
        &self.stats
    }

    /// The verified frames of `datagram`, back to back (what the vehicle may act on).
    pub fn filter(&mut self, datagram: &[u8]) -> Vec<u8> {
        let mut out = Vec::new();
        let mut i = 0;
        let mut junk = false;
        while i < datagram.len() {
            let b = &datagram[i..];
            let len = match b[0] {
                0xFE if b.len() >= 8 => Some((8 + b[1] as usize, None)),
                0xFD if b.len() >= 12 => {
                    let sig = if b[2] & 0x01 != 0 { 13 } else { 0 };
                    Some((12 + b[1] as usize + sig, Some(b[2])))
                }
                _ => None,
            };
            match len {
                Some((n, flags)) if n <= b.len() => {
                    if junk {
                        self.reject(Rejection::Malformed, None);
                        junk = false;
                    }
                    let frame = &b[..n];
                    let id = match flags {
                        None => u32::from(frame[5]),
                        Some(_) => u32::from_le_bytes([frame[7], frame[8], frame[9], 0]),
                    };
                    match self.check(frame, flags) {
                        Ok(()) => {
                            self.stats.accepted += 1;
                            out.extend_from_slice(frame);
                        }
                        Err(Rejection::Unsigned) if self.allow_unsigned => {
                            self.stats.unsigned_allowed += 1;
                            out.extend_from_slice(frame);
                        }
                        Err(r) => self.reject(r, Some(id)),
                    }
                    i += n;
                }
                _ => {
                    junk = true;
                    i += 1;
                }
            }
        }
        if junk {
            self.reject(Rejection::Malformed, None);
        }
        out
    }

    fn reject(&mut self, r: Rejection, id: Option<u32>) {
        let s = &mut self.stats;
        match r {
            Rejection::Unsigned => s.unsigned += 1,
            Rejection::BadSignature => s.bad_signature += 1,
            Rejection::Replayed => s.replayed += 1,
            Rejection::Malformed => s.malformed += 1,
        }
        if let Some(id) = id {
            s.rejected_commands += u64::from(is_command(id));
            s.rejected_setpoints += u64::from(is_setpoint(id));
        }
    }

    fn check(&mut self, frame: &[u8], flags: Option<u8>) -> Result<(), Rejection> {
        let Some(flags) = flags else {
            return Err(Rejection::Unsigned); // MAVLink 1
        };
        if flags & 0x01 == 0 {
            return Err(Rejection::Unsigned);
        }
        if flags != 0x01 {
            return Err(Rejection::Malformed); // SYSID32 or unknown flags
        }
        let mut buf = [0u8; mavlink::consts::MAX_FRAME_SIZE];
        if frame.len() > buf.len() {
            return Err(Rejection::Malformed);
        }
        buf[..frame.len()].copy_from_slice(frame);
        let raw = MAVLinkV2MessageRaw::from_bytes_unparsed(buf);
        let mut sig = [0u8; 6];
        raw.calculate_signature(self.key.bytes(), &mut sig);
        if sig != raw.signature_value() {
            return Err(Rejection::BadSignature);
        }
        let ts = raw.signature_timestamp();
        let stream = (raw.signature_link_id(), raw.system_id(), raw.component_id());
        let newest = self.newest.max(now_timestamp());
        match self.streams.get(&stream) {
            Some(&last) if ts <= last => return Err(Rejection::Replayed),
            None if ts + ONE_MINUTE < newest => return Err(Rejection::Replayed),
            _ => {}
        }
        // Bounded: a flood of forged streams cannot get here (signature checked first).
        self.streams.insert(stream, ts);
        self.newest = self.newest.max(ts);
        Ok(())
    }
}

/// Signs outgoing MAVLink 2 messages (rust-mavlink's signer: monotonic timestamps).
pub struct Signer {
    data: SigningData,
}

impl std::fmt::Debug for Signer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("Signer(<key redacted>)")
    }
}

impl Signer {
    /// Sign with `key` on `link_id`.
    pub fn new(key: &SigningKey, link_id: u8) -> Self {
        Signer {
            data: SigningData::from_config(SigningConfig::new(*key.bytes(), link_id, true, false)),
        }
    }

    /// `msg` as a signed MAVLink 2 frame (empty on an encoder error).
    pub fn encode(&self, header: MavHeader, msg: &MavMessage) -> Vec<u8> {
        let mut buf = Vec::with_capacity(80);
        if mavlink::write_versioned_msg_signed(
            &mut buf,
            MavlinkVersion::V2,
            header,
            msg,
            Some(&self.data),
        )
        .is_err()
        {
            buf.clear();
        }
        buf
    }

    /// Sign an already serialized, unsigned MAVLink 2 frame (e.g. a hand-built COMMAND_ACK):
    /// sets the signed flag, recomputes the CRC, appends link id, timestamp and signature.
    /// Anything else (MAVLink 1, already signed, truncated) comes back empty.
    pub fn sign_frame(&self, frame: &[u8]) -> Vec<u8> {
        if frame.len() < 12 || frame[0] != 0xFD || frame[2] != 0 {
            return Vec::new();
        }
        let n = 10 + frame[1] as usize; // up to the CRC
        if frame.len() != n + 2 {
            return Vec::new();
        }
        let msgid = u32::from_le_bytes([frame[7], frame[8], frame[9], 0]);
        let mut buf = [0u8; mavlink::consts::MAX_FRAME_SIZE];
        buf[..n].copy_from_slice(&frame[..n]);
        buf[2] = 0x01;
        let crc = mavlink::calculate_crc(&buf[1..n], MavMessage::extra_crc(msgid));
        buf[n..n + 2].copy_from_slice(&crc.to_le_bytes());
        let mut raw = MAVLinkV2MessageRaw::from_bytes_unparsed(buf);
        self.data.sign_message(&mut raw);
        raw.as_slice()[..n + 2 + 13].to_vec()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use mavlink::dialects::common::HEARTBEAT_DATA;

    const KEY: &str = "000102030405060708090a0b0c0d0e0f101112131415161718191a1b1c1d1e1f";

    fn key() -> SigningKey {
        parse_key(KEY, "test").unwrap()
    }

    #[test]
    fn keys_fail_closed_and_never_show() {
        assert!(matches!(
            parse_key(&"0".repeat(64), "f"),
            Err(KeyError::AllZero { .. })
        ));
        let e = parse_key("abcd", "f").unwrap_err().to_string();
        assert!(e.contains("64 hex") && e.contains("got 4"), "{e}");
        let e = parse_key(&format!("{}zz", &KEY[..62]), "f")
            .unwrap_err()
            .to_string();
        assert!(e.contains("non-hex"), "{e}");
        assert!(!format!("{:?}", key()).contains("0102"));
        let e = load_key(Some(Path::new("/nonexistent/key")), KEY_ENV)
            .unwrap_err()
            .to_string();
        assert!(e.contains("/nonexistent/key"), "{e}");
        assert!(matches!(
            require_key(None, "ADP_TEST_UNSET_VARIABLE_XYZ"),
            Err(KeyError::Missing)
        ));
    }

    #[test]
    fn verifies_signs_and_rejects() {
        let h = MavHeader {
            system_id: 255,
            component_id: 190,
            sequence: 0,
        };
        let m = MavMessage::HEARTBEAT(HEARTBEAT_DATA::default());
        let signer = Signer::new(&key(), 1);
        let mut v = Verifier::new(key());
        let a = signer.encode(h, &m);
        assert_eq!(v.filter(&a), a);
        // Replay of the same frame.
        assert!(v.filter(&a).is_empty());
        assert_eq!(v.stats().replayed, 1);
        // Wrong key.
        let other = parse_key(&KEY.replace('0', "f"), "t").unwrap();
        assert!(v.filter(&Signer::new(&other, 1).encode(h, &m)).is_empty());
        assert_eq!(v.stats().bad_signature, 1);
        // Unsigned v2 and v1.
        let mut u = Vec::new();
        mavlink::write_versioned_msg(&mut u, MavlinkVersion::V2, h, &m).unwrap();
        mavlink::write_versioned_msg(&mut u, MavlinkVersion::V1, h, &m).unwrap();
        assert!(v.filter(&u).is_empty());
        assert_eq!(v.stats().unsigned, 2);
        // A hand-built frame signed after the fact.
        let mut plain = Vec::new();
        mavlink::write_versioned_msg(&mut plain, MavlinkVersion::V2, h, &m).unwrap();
        let late = signer.sign_frame(&plain);
        assert_eq!(v.filter(&late), late);
        assert!(signer.sign_frame(&a).is_empty());
        // Tampered payload.
        let mut t = signer.encode(h, &m);
        t[12] ^= 1;
        assert!(v.filter(&t).is_empty());
        assert_eq!(v.stats().bad_signature, 2);
        assert_eq!(v.stats().accepted, 2);
        // Unsigned allowed (signing not required): unsigned passes, forged signed does not.
        let mut lax = Verifier::new(key()).allowing_unsigned(true);
        assert_eq!(lax.filter(&u), u);
        assert!(lax.filter(&t).is_empty());
        assert_eq!(lax.stats().unsigned_allowed, 2);
    }
}
