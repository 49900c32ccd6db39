//! Bad MAVLink input for the fuzz and flood tests (bridge and sim): frames of every message
//! id of the common dialect with random payloads (so every field of every message, NaN and
//! ±inf floats, out-of-range enums), in MAVLink 1 and 2, and their broken variants: bad CRC,
//! truncated, oversized, unknown incompatibility flags, unknown message ids, random bytes.
//! Used by `tests/fuzz_*.rs` and (via `#[path]`) `sim/tests/fuzz_*.rs`; depends on `mavlink`
//! and `proptest` only.

#![allow(dead_code)] // each test binary uses a different part

use std::sync::OnceLock;

use mavlink::Message;
use mavlink::dialects::common::MavMessage;

/// `PROPTEST_CASES` if set (longer runs), else `default` (the CI run).
pub fn cases(default: u32) -> u32 {
    std::env::var("PROPTEST_CASES")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(default)
}

/// The fuzz tests' proptest configuration: [`cases`]`(default)` cases, no failure files.
pub fn proptest_config(default: u32) -> proptest::test_runner::Config {
    proptest::test_runner::Config {
        cases: cases(default),
        failure_persistence: None,
        ..proptest::test_runner::Config::default()
    }
}

/// Every message id the common dialect knows (scanned once).
pub fn known_ids() -> &'static [u32] {
    static IDS: OnceLock<Vec<u32>> = OnceLock::new();
    IDS.get_or_init(|| {
        (0..=u16::MAX as u32)
            .filter(|&id| MavMessage::default_message_from_id(id).is_some())
            .collect()
    })
}

/// A message id the dialect does not know.
pub fn unknown_id(k: u32) -> u32 {
    let ids = known_ids();
    let mut id = 20_000 + (k % 20_000);
    while ids.binary_search(&id).is_ok() {
        id += 1;
    }
    id
}

/// A well-formed frame (valid CRC for known ids) around `payload`.
pub fn frame(v2: bool, seq: u8, sysid: u8, compid: u8, msgid: u32, payload: &[u8]) -> Vec<u8> {
    let extra = if known_ids().binary_search(&msgid).is_ok() {
        MavMessage::extra_crc(msgid)
    } else {
        0
    };
    let mut b = Vec::with_capacity(payload.len() + 12);
    let len = payload.len().min(255);
    if v2 {
        b.extend_from_slice(&[0xFD, len as u8, 0, 0, seq, sysid, compid]);
        b.extend_from_slice(&msgid.to_le_bytes()[..3]);
    } else {
        b.extend_from_slice(&[0xFE, len as u8, seq, sysid, compid, msgid as u8]);
    }
    b.extend_from_slice(&payload[..len]);
    let crc = mavlink::calculate_crc(&b[1..], extra);
    b.extend_from_slice(&crc.to_le_bytes());
    b
}

/// A real message, serialized.
pub fn encode(v2: bool, sysid: u8, compid: u8, msg: &MavMessage) -> Vec<u8> {
    let h = mavlink::MavHeader {
        system_id: sysid.into(),
        component_id: compid,
        sequence: 0,
    };
    let mut b = Vec::new();
    let v = if v2 {
        mavlink::MavlinkVersion::V2
    } else {
        mavlink::MavlinkVersion::V1
    };
    mavlink::write_versioned_msg(&mut b, v, h, msg).ok();
    b
}

/// What was done to a frame.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Kind {
    /// Valid framing and CRC (the payload may still not decode, e.g. a bad enum).
    Valid,
    /// Last CRC byte flipped.
    BadCrc,
    /// Cut short.
    Truncated,
    /// Garbage appended inside the declared frame (length byte lies) — CRC then fails.
    Oversized,
    /// Unknown incompatibility flag set.
    BadFlags,
    /// Message id unknown to the dialect.
    UnknownId,
    /// Random bytes.
    Random,
}

/// All kinds, for strategies.
pub const KINDS: [Kind; 7] = [
    Kind::Valid,
    Kind::BadCrc,
    Kind::Truncated,
    Kind::Oversized,
    Kind::BadFlags,
    Kind::UnknownId,
    Kind::Random,
];

/// One generated input frame.
#[derive(Clone, Debug)]
pub struct Spec {
    /// MAVLink 2 (else 1; v1 only carries ids < 256, others become v2).
    pub v2: bool,
    /// Source system.
    pub sysid: u8,
    /// Source component.
    pub compid: u8,
    /// Index into [`known_ids`] (mod its length).
    pub id_index: usize,
    /// Payload bytes (random, so fields take any value).
    pub payload: Vec<u8>,
    /// Damage.
    pub kind: Kind,
    /// Cut / extra-length parameter.
    pub cut: usize,
}

impl Spec {
    /// The message id this spec uses.
    pub fn msgid(&self) -> u32 {
        match self.kind {
            Kind::UnknownId => unknown_id(self.id_index as u32),
            _ => {
                let ids = known_ids();
                ids[self.id_index % ids.len()]
            }
        }
    }

    /// The bytes.
    pub fn bytes(&self) -> Vec<u8> {
        let id = self.msgid();
        let v2 = self.v2 || id > 255;
        // Oversized needs room to lie about the length.
        let payload = match self.kind {
            Kind::Oversized => &self.payload[..self.payload.len().min(200)],
            _ => &self.payload[..],
        };
        let mut b = frame(v2, 0, self.sysid, self.compid, id, payload);
        match self.kind {
            Kind::Valid | Kind::UnknownId => {}
            Kind::BadCrc => {
                let n = b.len();
                b[n - 1] ^= 0x5A;
            }
            Kind::Truncated => {
                let keep = self.cut % b.len().max(1);
                b.truncate(keep);
            }
            Kind::Oversized => {
                // Claim more payload than there is and append junk: the CRC does not match
                // (the 16-bit CRC over the claimed bytes equals the junk where it is read with
                // p = 2⁻¹⁶, ≈ once in six runs of 20,000 cases: then it *is* a valid frame of
                // that length, so one junk byte is changed to make it the damaged one meant).
                b[1] = b[1].saturating_add((self.cut % 50) as u8 + 1);
                b.extend(std::iter::repeat_n(0xA5, self.cut % 300 + 1));
                let header = if v2 { 10 } else { 6 };
                let end = header + b[1] as usize;
                if end + 2 <= b.len() {
                    let extra = if known_ids().binary_search(&id).is_ok() {
                        MavMessage::extra_crc(id)
                    } else {
                        0
                    };
                    let crc = mavlink::calculate_crc(&b[1..end], extra).to_le_bytes();
                    if b[end..end + 2] == crc {
                        b[end] ^= 0xFF;
                    }
                }
            }
            Kind::BadFlags => {
                if v2 {
                    b[2] |= 0x80;
                } else {
                    b[0] = 0xFD; // a v1 body behind a v2 marker: garbage
                }
            }
            Kind::Random => {
                b = self.payload.clone();
                b.push(self.cut as u8);
            }
        }
        b
    }
}

/// proptest strategy for a [`Spec`]; `sysids` restricts the source system.
pub fn spec(
    sysids: std::ops::RangeInclusive<u8>,
) -> impl proptest::strategy::Strategy<Value = Spec> {
    use proptest::prelude::*;
    (
        any::<bool>(),
        sysids,
        any::<u8>(),
        any::<usize>(),
        proptest::collection::vec(any::<u8>(), 0..=255),
        0..KINDS.len(),
        any::<usize>(),
    )
        .prop_map(|(v2, sysid, compid, id_index, payload, k, cut)| Spec {
            v2,
            sysid,
            compid,
            id_index,
            payload,
            kind: KINDS[k],
            cut,
        })
}
