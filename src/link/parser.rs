//! The MAVLink frame walker: every frame of a datagram (or any byte buffer), MAVLink 1 and 2,
//! signed or not, decoded or classified ([`Rejection`]) — built on rust-mavlink's frame types,
//! CRC, signing and message parser, with no IO. rust-mavlink's own readers skip bad frames
//! without a trace; here every frame that is not returned is counted by its caller.
//!
//! One datagram may hold several frames (MAVLink routers pack them); they come out one by one,
//! in order. The transport (`crate::transport::udp`) feeds it datagrams.

use std::net::SocketAddr;

use mavlink::dialects::common::MavMessage;
use mavlink::{
    MAVLinkV1MessageRaw, MAVLinkV2MessageRaw, MavHeader, MavlinkVersion, Message, SigningData,
};

const STX_V1: u8 = 0xFE;
const STX_V2: u8 = 0xFD;
const IFLAG_SIGNED: u8 = 0x01;
/// v2 frame: STX + 9 header bytes + payload + 2 CRC (+ 13 signature).
const V2_OVERHEAD: usize = 12;
const SIGNATURE_LEN: usize = 13;
/// v1 frame: STX + 5 header bytes + payload + 2 CRC.
const V1_OVERHEAD: usize = 8;

/// Why a frame (or a run of bytes) was not returned.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Rejection {
    /// Junk between frames, truncated frame, bad CRC, unsupported incompatibility flags or a
    /// payload the dialect cannot decode.
    Malformed,
    /// Valid framing and a message id the `common` dialect lacks.
    UnknownId(u32),
    /// Unsigned (or MAVLink 1) while signing is required.
    Unsigned,
    /// Signed with another key, or a replay (timestamp not newer than the stream's last).
    BadSignature,
    /// From an address other than the pinned autopilot.
    ForeignAddress,
}

/// What one receive produced.
// Messages are the common case: boxing them would cost an allocation per telemetry message.
#[allow(clippy::large_enum_variant)]
#[derive(Debug)]
pub enum Received {
    /// A valid frame, decoded.
    Message {
        /// Its header.
        header: MavHeader,
        /// The message.
        msg: MavMessage,
        /// The datagram's source (UDP only).
        from: Option<SocketAddr>,
    },
    /// Something was dropped (see [`Rejection`]).
    Rejected(Rejection),
}

/// Walk every frame of `buf` (MAVLink 1 and 2, signed or not), calling `out` with each decoded
/// message or rejection, in order. A run of junk bytes counts as one `Malformed`.
///
/// `signing`: verify signed frames with it (and drop replays). `require`: drop unsigned
/// frames, MAVLink 1 included.
pub fn parse_datagram(
    buf: &[u8],
    signing: Option<&SigningData>,
    require: bool,
    mut out: impl FnMut(Result<(MavHeader, MavMessage), Rejection>),
) {
    let mut i = 0;
    let mut junk = false;
    while i < buf.len() {
        let r = match buf[i] {
            STX_V2 => parse_v2(&buf[i..], signing, require),
            STX_V1 => parse_v1(&buf[i..], require),
            _ => {
                junk = true;
                i += 1;
                continue;
            }
        };
        if std::mem::take(&mut junk) {
            out(Err(Rejection::Malformed));
        }
        match r {
            Step::Frame(len, res) => {
                out(res);
                i += len;
            }
            Step::Resync => {
                out(Err(Rejection::Malformed));
                i += 1;
                while i < buf.len() && buf[i] != STX_V1 && buf[i] != STX_V2 {
                    i += 1;
                }
            }
        }
    }
    if junk {
        out(Err(Rejection::Malformed));
    }
}

#[allow(clippy::large_enum_variant)] // short-lived, on the stack; see `Received`
enum Step {
    /// A complete frame of this length (valid or not).
    Frame(usize, Result<(MavHeader, MavMessage), Rejection>),
    /// Not a frame here: skip to the next start byte.
    Resync,
}

fn known(msgid: u32) -> bool {
    MavMessage::default_message_from_id(msgid).is_some()
}

fn parse_v2(b: &[u8], signing: Option<&SigningData>, require: bool) -> Step {
    if b.len() < V2_OVERHEAD {
        return Step::Resync;
    }
    let len = b[1] as usize;
    let incompat = b[2];
    if incompat & !IFLAG_SIGNED != 0 {
        return Step::Resync; // unknown incompatibility flags: must not be parsed
    }
    let signed = incompat & IFLAG_SIGNED != 0;
    let total = V2_OVERHEAD + len + if signed { SIGNATURE_LEN } else { 0 };
    if b.len() < total {
        return Step::Resync;
    }
    let mut raw = MAVLinkV2MessageRaw::new();
    raw.as_mut_slice()[..total].copy_from_slice(&b[..total]);
    let msgid = raw.message_id();
    if !known(msgid) {
        // Can't check the CRC without CRC_EXTRA: a whole frame of an unknown message.
        return Step::Frame(total, Err(Rejection::UnknownId(msgid)));
    }
    if !raw.has_valid_crc::<MavMessage>() {
        return Step::Resync;
    }
    if signed {
        // A signed frame is only accepted if it verifies: without a key there is nothing to
        // verify it with, and it is taken as unsigned input would be.
        if let Some(s) = signing
            && !s.verify_signature(&raw)
        {
            return Step::Frame(total, Err(Rejection::BadSignature));
        }
    } else if require {
        return Step::Frame(total, Err(Rejection::Unsigned));
    }
    let header = MavHeader {
        sequence: raw.sequence(),
        system_id: raw.system_id(),
        component_id: raw.component_id(),
    };
    match MavMessage::parse(MavlinkVersion::V2, msgid, raw.payload()) {
        Ok(m) => Step::Frame(total, Ok((header, m))),
        Err(_) => Step::Frame(total, Err(Rejection::Malformed)),
    }
}

fn parse_v1(b: &[u8], require: bool) -> Step {
    if b.len() < V1_OVERHEAD {
        return Step::Resync;
    }
    let len = b[1] as usize;
    let total = V1_OVERHEAD + len;
    if b.len() < total {
        return Step::Resync;
    }
    let mut raw = MAVLinkV1MessageRaw::new();
    raw.as_mut_slice()[..total].copy_from_slice(&b[..total]);
    let msgid = u32::from(raw.message_id());
    if !known(msgid) {
        return Step::Frame(total, Err(Rejection::UnknownId(msgid)));
    }
    if !raw.has_valid_crc::<MavMessage>() {
        return Step::Resync;
    }
    if require {
        return Step::Frame(total, Err(Rejection::Unsigned));
    }
    let header = MavHeader {
        sequence: raw.sequence(),
        system_id: u32::from(raw.system_id()),
        component_id: raw.component_id(),
    };
    match MavMessage::parse(MavlinkVersion::V1, msgid, raw.payload()) {
        Ok(m) => Step::Frame(total, Ok((header, m))),
        Err(_) => Step::Frame(total, Err(Rejection::Malformed)),
    }
}

/// Frames for the tests of the walker and of the transports.
#[cfg(test)]
pub(crate) mod testutil {
    use super::*;
    use mavlink::dialects::common::LOCAL_POSITION_NED_DATA;

    /// A header from (`sysid`, compid 1).
    pub(crate) fn h(sysid: u32) -> MavHeader {
        MavHeader {
            system_id: sysid,
            component_id: 1,
            sequence: 0,
        }
    }
    /// A LOCAL_POSITION_NED stamped `t` ms.
    pub(crate) fn pos(t: u32) -> MavMessage {
        MavMessage::LOCAL_POSITION_NED(LOCAL_POSITION_NED_DATA {
            time_boot_ms: t,
            vz: 1.0, // a full-length payload (MAVLink 2 trims trailing zeros)
            ..Default::default()
        })
    }
    /// `m` framed as MAVLink `v` from `sysid`.
    pub(crate) fn frame(v: MavlinkVersion, sysid: u32, m: &MavMessage) -> Vec<u8> {
        let mut b = Vec::new();
        mavlink::write_versioned_msg(&mut b, v, h(sysid), m).unwrap();
        b
    }
}

#[cfg(test)]
mod tests {
    use super::testutil::{frame, h, pos};
    use super::*;
    use mavlink::SigningConfig;

    fn signed(key: [u8; 32], m: &MavMessage) -> Vec<u8> {
        let s = SigningData::from_config(SigningConfig::new(key, 1, true, false));
        let mut raw = MAVLinkV2MessageRaw::new();
        raw.serialize_message_for_signing(h(1), m);
        s.sign_message(&mut raw);
        raw.raw_bytes().to_vec()
    }
    fn walk(buf: &[u8], s: Option<&SigningData>, require: bool) -> Vec<Result<u32, Rejection>> {
        let mut v = Vec::new();
        parse_datagram(buf, s, require, |r| {
            v.push(r.map(|(_, m)| match m {
                MavMessage::LOCAL_POSITION_NED(p) => p.time_boot_ms,
                _ => u32::MAX,
            }))
        });
        v
    }

    #[test]
    fn every_frame_and_every_bad_run_is_reported_in_order() {
        let mut dg = frame(MavlinkVersion::V2, 1, &pos(10));
        dg.extend(b"junk");
        dg.extend(frame(MavlinkVersion::V1, 1, &pos(20)));
        let mut bad = frame(MavlinkVersion::V2, 1, &pos(30));
        let n = bad.len();
        bad[n - 1] ^= 0x55; // CRC
        dg.extend(bad);
        dg.extend(frame(MavlinkVersion::V2, 1, &pos(40)));
        // An unknown message id (60000) with a valid-looking v2 frame.
        let mut unknown = frame(MavlinkVersion::V2, 1, &pos(0));
        unknown[7..10].copy_from_slice(&60000u32.to_le_bytes()[..3]);
        dg.extend(unknown);
        let mut truncated = frame(MavlinkVersion::V2, 1, &pos(50));
        truncated.truncate(20);
        dg.extend(truncated);
        assert_eq!(
            walk(&dg, None, false),
            vec![
                Ok(10),
                Err(Rejection::Malformed),
                Ok(20),
                Err(Rejection::Malformed),
                Ok(40),
                Err(Rejection::UnknownId(60000)),
                Err(Rejection::Malformed),
            ]
        );
        assert_eq!(walk(b"", None, false), vec![]);
        assert_eq!(walk(&[0xFD], None, false), vec![Err(Rejection::Malformed)]);
    }

    #[test]
    fn signing_verifies_drops_replays_and_requires() {
        let key = [7u8; 32];
        let verifier = SigningData::from_config(SigningConfig::new(key, 1, true, false));
        let good = signed(key, &pos(1));
        assert_eq!(walk(&good, Some(&verifier), true), vec![Ok(1)]);
        // The same frame again: a replay (timestamp not newer).
        assert_eq!(
            walk(&good, Some(&verifier), true),
            vec![Err(Rejection::BadSignature)]
        );
        let forged = signed([8u8; 32], &pos(2));
        assert_eq!(
            walk(&forged, Some(&verifier), true),
            vec![Err(Rejection::BadSignature)]
        );
        let plain = frame(MavlinkVersion::V2, 1, &pos(3));
        let v1 = frame(MavlinkVersion::V1, 1, &pos(4));
        assert_eq!(
            walk(&plain, Some(&verifier), true),
            vec![Err(Rejection::Unsigned)]
        );
        assert_eq!(
            walk(&v1, Some(&verifier), true),
            vec![Err(Rejection::Unsigned)]
        );
        // Not required: unsigned accepted, wrong signatures still refused.
        let lax = SigningData::from_config(SigningConfig::new(key, 1, true, true));
        assert_eq!(walk(&plain, Some(&lax), false), vec![Ok(3)]);
        assert_eq!(
            walk(&forged, Some(&lax), false),
            vec![Err(Rejection::BadSignature)]
        );
    }
}
