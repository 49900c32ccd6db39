//! MAVLink framing for datagrams: parse every frame in a UDP payload (v1 and v2, signed or
//! not), classify what is wrong with the rest, and serialize outgoing messages as v2.

// MISSION_ITEM is deprecated in common.xml but MAVLink 1 clients (and PX4) still use it.
#[allow(deprecated)]
use mavlink::dialects::common::{
    COMMAND_ACK_DATA, COMMAND_INT_DATA, COMMAND_LONG_DATA, MISSION_ITEM_DATA,
    MISSION_ITEM_INT_DATA, MavMessage,
};
use mavlink::{MavHeader, MavlinkVersion, Message, MessageData};

/// What a datagram contained, frame by frame.
#[derive(Debug)]
pub enum Frame {
    /// A valid, decoded message.
    Message(MavHeader, Box<MavMessage>, MavlinkVersion),
    /// Valid framing and CRC but a message id this dialect doesn't know.
    Unknown {
        /// The message id.
        msgid: u32,
    },
    /// Bad CRC, truncated frame, undecodable payload or junk between frames.
    Malformed,
    /// A valid COMMAND_LONG/COMMAND_INT whose command id the dialect's `MavCmd` lacks (so it
    /// can't be decoded into a message) — still to be answered with UNSUPPORTED.
    UnknownCommand {
        /// Sender.
        header: MavHeader,
        /// The raw command id.
        command: u16,
        /// Target system.
        target_system: u8,
        /// Target component.
        target_component: u8,
    },
    /// A valid MISSION_ITEM / MISSION_ITEM_INT whose command (or frame) the dialect lacks —
    /// still to be answered with a MISSION_ACK (MAV_MISSION_UNSUPPORTED) during an upload.
    UnknownMissionItem {
        /// Sender.
        header: MavHeader,
        /// Item sequence number.
        seq: u16,
        /// Target system.
        target_system: u8,
        /// Target component.
        target_component: u8,
        /// MAV_MISSION_TYPE (0 mission, 1 fence, 2 rally).
        mission_type: u8,
    },
}

/// Parses every frame in `buf`.
pub fn parse_datagram(buf: &[u8]) -> Vec<Frame> {
    let mut out = Vec::new();
    let mut i = 0;
    let mut junk = false;
    while i < buf.len() {
        let stx = buf[i];
        let parsed = match stx {
            0xFE => parse_v1(&buf[i..]),
            0xFD => parse_v2(&buf[i..]),
            _ => {
                junk = true;
                i += 1;
                continue;
            }
        };
        if junk {
            out.push(Frame::Malformed);
            junk = false;
        }
        match parsed {
            Some((frame, len)) => {
                out.push(frame);
                i += len;
            }
            None => {
                out.push(Frame::Malformed);
                // Resync: look for the next start byte.
                i += 1;
                while i < buf.len() && buf[i] != 0xFE && buf[i] != 0xFD {
                    i += 1;
                }
            }
        }
    }
    if junk {
        out.push(Frame::Malformed);
    }
    out
}

#[allow(deprecated)] // MISSION_ITEM, see the import
fn decode(version: MavlinkVersion, header: MavHeader, msgid: u32, payload: &[u8]) -> Frame {
    match MavMessage::parse(version, msgid, payload) {
        Ok(m) => Frame::Message(header, Box::new(m), version),
        // COMMAND_INT (75) and COMMAND_LONG (76) both carry command u16 at payload offset 28
        // and target system/component at 30/31 (MAVLink 2 may truncate trailing zeros).
        Err(_) if msgid == COMMAND_INT_DATA::ID || msgid == COMMAND_LONG_DATA::ID => {
            let mut p = [0u8; 32];
            let n = payload.len().min(32);
            p[..n].copy_from_slice(&payload[..n]);
            Frame::UnknownCommand {
                header,
                command: u16::from_le_bytes([p[28], p[29]]),
                target_system: p[30],
                target_component: p[31],
            }
        }
        // MISSION_ITEM (39) and MISSION_ITEM_INT (73): seq u16 at 28, command u16 at 30,
        // target system/component at 32/33, mission_type at 37 (an extension: may be cut).
        Err(_) if msgid == MISSION_ITEM_DATA::ID || msgid == MISSION_ITEM_INT_DATA::ID => {
            let mut p = [0u8; 38];
            let n = payload.len().min(38);
            p[..n].copy_from_slice(&payload[..n]);
            Frame::UnknownMissionItem {
                header,
                seq: u16::from_le_bytes([p[28], p[29]]),
                target_system: p[32],
                target_component: p[33],
                mission_type: p[37],
            }
        }
        Err(_) => Frame::Malformed,
    }
}

fn known(msgid: u32) -> bool {
    MavMessage::default_message_from_id(msgid).is_some()
}

fn parse_v1(b: &[u8]) -> Option<(Frame, usize)> {
    if b.len() < 8 {
        return None;
    }
    let len = b[1] as usize;
    let total = 6 + len + 2;
    if b.len() < total {
        return None;
    }
    let msgid = u32::from(b[5]);
    let header = MavHeader {
        sequence: b[2],
        system_id: u32::from(b[3]),
        component_id: b[4],
    };
    if !known(msgid) {
        // Without CRC_EXTRA we can't check it: count it as unknown.
        return Some((Frame::Unknown { msgid }, total));
    }
    let crc = mavlink::calculate_crc(&b[1..6 + len], MavMessage::extra_crc(msgid));
    if crc != u16::from_le_bytes([b[6 + len], b[7 + len]]) {
        return None;
    }
    Some((
        decode(MavlinkVersion::V1, header, msgid, &b[6..6 + len]),
        total,
    ))
}

fn parse_v2(b: &[u8]) -> Option<(Frame, usize)> {
    if b.len() < 12 {
        return None;
    }
    let len = b[1] as usize;
    let incompat = b[2];
    if incompat & !0x01 != 0 {
        return None; // unknown incompatibility flags: must not be parsed
    }
    let sig = if incompat & 0x01 != 0 { 13 } else { 0 };
    let total = 10 + len + 2 + sig;
    if b.len() < total {
        return None;
    }
    let msgid = u32::from_le_bytes([b[7], b[8], b[9], 0]);
    let header = MavHeader {
        sequence: b[4],
        system_id: u32::from(b[5]),
        component_id: b[6],
    };
    if !known(msgid) {
        return Some((Frame::Unknown { msgid }, total));
    }
    let crc = mavlink::calculate_crc(&b[1..10 + len], MavMessage::extra_crc(msgid));
    if crc != u16::from_le_bytes([b[10 + len], b[11 + len]]) {
        return None;
    }
    Some((
        decode(MavlinkVersion::V2, header, msgid, &b[10..10 + len]),
        total,
    ))
}

/// Serializes `msg` as a MAVLink 2 frame.
pub fn encode_v2(header: MavHeader, msg: &MavMessage) -> Vec<u8> {
    let mut buf = Vec::with_capacity(64);
    // Writing to a Vec can't fail; an encoder error (impossible for dialect messages) gives
    // an empty datagram that the caller skips.
    if mavlink::write_versioned_msg(&mut buf, MavlinkVersion::V2, header, msg).is_err() {
        buf.clear();
    }
    buf
}

/// Serializes `msg` as MAVLink 2 with the COMMAND_ACK `command` field replaced by `command`
/// (for command ids the dialect's enum lacks). `msg` must be a COMMAND_ACK.
pub fn encode_v2_ack_with_command(header: MavHeader, msg: &MavMessage, command: u16) -> Vec<u8> {
    let mut buf = encode_v2(header, msg);
    let len = buf.get(1).copied().unwrap_or(0) as usize;
    if buf.len() < 12 || len < 2 || buf.len() < 12 + len {
        return buf;
    }
    buf[10..12].copy_from_slice(&command.to_le_bytes());
    let crc = mavlink::calculate_crc(&buf[1..10 + len], COMMAND_ACK_DATA::EXTRA_CRC);
    buf[10 + len..12 + len].copy_from_slice(&crc.to_le_bytes());
    buf
}

/// Serializes `msg` as a MAVLink 1 frame (for tests).
pub fn encode_v1(header: MavHeader, msg: &MavMessage) -> Vec<u8> {
    let mut buf = Vec::with_capacity(64);
    if mavlink::write_versioned_msg(&mut buf, MavlinkVersion::V1, header, msg).is_err() {
        buf.clear();
    }
    buf
}

#[cfg(test)]
#[allow(deprecated)] // PING is deprecated in common.xml
mod tests {
    use super::*;
    use mavlink::dialects::common::{HEARTBEAT_DATA, PING_DATA};

    #[test]
    fn round_trips_v1_and_v2_and_flags_damage() {
        let h = MavHeader {
            system_id: 245,
            component_id: 190,
            sequence: 7,
        };
        let m = MavMessage::PING(PING_DATA {
            time_usec: 42,
            seq: 3,
            target_system: 0,
            target_component: 0,
        });
        let mut dg = encode_v1(h, &m);
        dg.extend(encode_v2(
            h,
            &MavMessage::HEARTBEAT(HEARTBEAT_DATA::default()),
        ));
        let frames = parse_datagram(&dg);
        assert_eq!(frames.len(), 2);
        assert!(
            matches!(&frames[0], Frame::Message(hh, m, MavlinkVersion::V1) if hh.system_id == 245 && matches!(**m, MavMessage::PING(ref p) if p.time_usec == 42))
        );
        assert!(matches!(
            &frames[1],
            Frame::Message(_, m, MavlinkVersion::V2) if matches!(**m, MavMessage::HEARTBEAT(_))
        ));
        let mut bad = encode_v2(h, &m);
        let n = bad.len();
        bad[n - 1] ^= 0xFF;
        assert!(matches!(parse_datagram(&bad)[..], [Frame::Malformed]));
        assert!(matches!(parse_datagram(b"hello")[..], [Frame::Malformed]));
        assert!(matches!(
            parse_datagram(&encode_v2(h, &m)[..10])[..],
            [Frame::Malformed]
        ));
    }
}
