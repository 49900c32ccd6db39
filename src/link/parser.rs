//! The MAVLink frame walker: every frame of a datagram (or any byte buffer), MAVLink 1 and 2,
//! signed or not, decoded or classified ([`Rejection`]) — built on rust-mavlink's frame types,
//! CRC, signing and message parser, with no IO. rust-mavlink's own readers skip bad frames
//! without a trace; here every frame that is not returned is counted by its caller.
//!
//! One datagram may hold several frames (MAVLink routers pack them); they come out one by one,
//! in order. The UDP transport (`crate::transport::udp`) feeds it datagrams
//! ([`parse_datagram`]); the TCP/serial one (`crate::transport::stream`) a byte stream
//! ([`parse_stream`], which leaves an incomplete last frame for the next read).
//!
//! Besides the `common` dialect it decodes the few ArduPilot messages of [`super::extra`]
//! (EKF_STATUS_REPORT), whose CRC_EXTRA it knows.

use std::net::SocketAddr;

use super::extra::{self, Extra};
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
    /// Valid framing and a message id the `common` dialect (and [`super::extra`]) lacks.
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
    /// A valid frame of a message outside the `common` dialect ([`super::extra`]).
    Extra {
        /// Its header.
        header: MavHeader,
        /// The message.
        msg: Extra,
        /// The datagram's source (UDP only).
        from: Option<SocketAddr>,
    },
    /// Something was dropped (see [`Rejection`]).
    Rejected(Rejection),
}

/// A decoded frame: a `common` message or one of [`super::extra`].
#[allow(clippy::large_enum_variant)] // see `Received`
#[derive(Debug)]
pub enum Inbound {
    /// A message of the `common` dialect.
    Mav(MavMessage),
    /// One of the ArduPilot messages of [`super::extra`].
    Extra(Extra),
}

impl Received {
    /// The [`Received`] of a walker output, from `from` (UDP) or a stream (`None`).
    pub fn of(r: Result<(MavHeader, Inbound), Rejection>, from: Option<SocketAddr>) -> Self {
        match r {
            Ok((header, Inbound::Mav(msg))) => Received::Message { header, msg, from },
            Ok((header, Inbound::Extra(msg))) => Received::Extra { header, msg, from },
            Err(why) => Received::Rejected(why),
        }
    }
}

/// Walk every frame of `buf` (MAVLink 1 and 2, signed or not), calling `out` with each decoded
/// message or rejection, in order. A run of junk bytes counts as one `Malformed`; so does a
/// frame cut short by the end of the datagram.
///
/// `signing`: verify signed frames with it (and drop replays). `require`: drop unsigned
/// frames, MAVLink 1 included.
pub fn parse_datagram(
    buf: &[u8],
    signing: Option<&SigningData>,
    require: bool,
    out: impl FnMut(Result<(MavHeader, Inbound), Rejection>),
) {
    walk(buf, signing, require, false, out);
}

/// [`parse_datagram`] for a byte stream (TCP, serial): a frame that may still be completed by
/// the bytes that follow is left alone. Returns how many bytes of `buf` were consumed; the
/// caller keeps the rest and appends the next read to it.
pub fn parse_stream(
    buf: &[u8],
    signing: Option<&SigningData>,
    require: bool,
    out: impl FnMut(Result<(MavHeader, Inbound), Rejection>),
) -> usize {
    walk(buf, signing, require, true, out)
}

fn walk(
    buf: &[u8],
    signing: Option<&SigningData>,
    require: bool,
    stream: bool,
    mut out: impl FnMut(Result<(MavHeader, Inbound), Rejection>),
) -> usize {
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
            Step::Incomplete if stream => return i,
            Step::Resync | Step::Incomplete => {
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
    i
}

#[allow(clippy::large_enum_variant)] // short-lived, on the stack; see `Received`
enum Step {
    /// A complete frame of this length (valid or not).
    Frame(usize, Result<(MavHeader, Inbound), Rejection>),
    /// Not a frame here: skip to the next start byte.
    Resync,
    /// The buffer ends before the frame would: a frame cut short (datagram), or one still
    /// arriving (stream).
    Incomplete,
}

fn known(msgid: u32) -> bool {
    MavMessage::default_message_from_id(msgid).is_some()
}

/// The CRC check both versions share, on a whole frame of `total` bytes: `crc_ok(CRC_EXTRA)`,
/// from [`extra`] for the messages it adds, else from `common`. `Some(step)`: stop there (a
/// message neither knows: the whole frame rejected, its CRC can't be checked without
/// CRC_EXTRA; a bad CRC: resync); `None`: the CRC holds.
fn check_crc(msgid: u32, total: usize, crc_ok: impl FnOnce(u8) -> bool) -> Option<Step> {
    let extra_crc = extra::crc_extra(msgid);
    if !known(msgid) && extra_crc.is_none() {
        return Some(Step::Frame(total, Err(Rejection::UnknownId(msgid))));
    }
    // rust-mavlink's `has_valid_crc::<MavMessage>()` is this with `MavMessage::extra_crc`.
    let x = extra_crc.unwrap_or_else(|| MavMessage::extra_crc(msgid));
    if crc_ok(x) { None } else { Some(Step::Resync) }
}

fn parse_v2(b: &[u8], signing: Option<&SigningData>, require: bool) -> Step {
    if b.len() < V2_OVERHEAD {
        return Step::Incomplete;
    }
    let len = b[1] as usize;
    let incompat = b[2];
    if incompat & !IFLAG_SIGNED != 0 {
        return Step::Resync; // unknown incompatibility flags: must not be parsed
    }
    let signed = incompat & IFLAG_SIGNED != 0;
    let total = V2_OVERHEAD + len + if signed { SIGNATURE_LEN } else { 0 };
    if b.len() < total {
        return Step::Incomplete;
    }
    let mut raw = MAVLinkV2MessageRaw::new();
    raw.as_mut_slice()[..total].copy_from_slice(&b[..total]);
    let msgid = raw.message_id();
    if let Some(stop) = check_crc(msgid, total, |x| raw.has_valid_crc_with_extra_crc(x)) {
        return stop;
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
    Step::Frame(
        total,
        decode(MavlinkVersion::V2, msgid, raw.payload()).map(|m| (header, m)),
    )
}

fn decode(v: MavlinkVersion, msgid: u32, payload: &[u8]) -> Result<Inbound, Rejection> {
    if extra::crc_extra(msgid).is_some() {
        return extra::decode(msgid, payload)
            .map(Inbound::Extra)
            .ok_or(Rejection::Malformed);
    }
    MavMessage::parse(v, msgid, payload)
        .map(Inbound::Mav)
        .map_err(|_| Rejection::Malformed)
}

fn parse_v1(b: &[u8], require: bool) -> Step {
    if b.len() < V1_OVERHEAD {
        return Step::Incomplete;
    }
    let len = b[1] as usize;
    let total = V1_OVERHEAD + len;
    if b.len() < total {
        return Step::Incomplete;
    }
    let mut raw = MAVLinkV1MessageRaw::new();
    raw.as_mut_slice()[..total].copy_from_slice(&b[..total]);
    let msgid = u32::from(raw.message_id());
    if let Some(stop) = check_crc(msgid, total, |x| raw.has_valid_crc_with_extra_crc(x)) {
        return stop;
    }
    if require {
        return Step::Frame(total, Err(Rejection::Unsigned));
    }
    let header = MavHeader {
        sequence: raw.sequence(),
        system_id: u32::from(raw.system_id()),
        component_id: raw.component_id(),
    };
    Step::Frame(
        total,
        decode(MavlinkVersion::V1, msgid, raw.payload()).map(|m| (header, m)),
    )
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
        parse_datagram(buf, s, require, |r| v.push(r.map(|(_, m)| time_of(m))));
        v
    }
    fn time_of(m: Inbound) -> u32 {
        match m {
            Inbound::Mav(MavMessage::LOCAL_POSITION_NED(p)) => p.time_boot_ms,
            Inbound::Extra(Extra::EkfStatusReport(r)) => 1_000_000 + r.flags as u32,
            _ => u32::MAX,
        }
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
    fn a_stream_keeps_an_unfinished_frame_for_the_next_read() {
        let mut bytes = frame(MavlinkVersion::V2, 1, &pos(10));
        bytes.extend(b"xx");
        bytes.extend(frame(MavlinkVersion::V1, 1, &pos(20)));
        bytes.extend(frame(MavlinkVersion::V2, 1, &pos(30)));
        // Fed in every split: the same frames come out, the junk once per split at most.
        for cut in 0..bytes.len() {
            let mut got = Vec::new();
            let mut buf = bytes[..cut].to_vec();
            let used = parse_stream(&buf, None, false, |r| got.push(r.map(|(_, m)| time_of(m))));
            buf.drain(..used);
            buf.extend(&bytes[cut..]);
            let used = parse_stream(&buf, None, false, |r| got.push(r.map(|(_, m)| time_of(m))));
            assert_eq!(used, buf.len(), "cut {cut}: everything consumed");
            let ok: Vec<u32> = got
                .iter()
                .filter_map(|r| r.as_ref().ok().copied())
                .collect();
            assert_eq!(ok, vec![10, 20, 30], "cut {cut}");
            assert!(
                got.iter().filter(|r| r.is_err()).count() <= 2,
                "cut {cut}: {got:?}"
            );
        }
        // A frame still arriving is not consumed; in a datagram it is a malformed one.
        let half = &bytes[..15];
        assert_eq!(
            parse_stream(half, None, false, |_| panic!("nothing yet")),
            0
        );
        assert_eq!(walk(half, None, false), vec![Err(Rejection::Malformed)]);
    }

    #[test]
    fn ardupilot_ekf_status_report_is_decoded_and_crc_checked() {
        // pymavlink 2.4.50 (ardupilotmega): EKF_STATUS_REPORT flags 0x033f from 1/1.
        let good = hex::decode(
            "fd1a0000000101c10000cdcccc3dcdcc4c3e9a99993ecdcccc3e0000003f3f039a99193fc961",
        )
        .unwrap();
        assert_eq!(walk(&good, None, false), vec![Ok(1_000_000 + 0x033f)]);
        let mut bad = good.clone();
        bad[20] ^= 1;
        assert_eq!(walk(&bad, None, false), vec![Err(Rejection::Malformed)]);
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
