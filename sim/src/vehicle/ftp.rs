//! MAVLink FTP (FILE_TRANSFER_PROTOCOL, <https://mavlink.io/en/services/ftp.html>): the
//! simulator has no file system to offer, so every request gets an immediate answer that lets
//! a client fall back at once instead of waiting out its FTP timeout (MAVProxy's `param
//! fetch` tries `@PARAM/param.pck` first; QGroundControl and MAVSDK ask for component
//! metadata). Sessions reset/terminate are ACKed; reads, lists and opens are NAKed
//! FileNotFound (what PX4 answers for `@PARAM/param.pck`); writes Fail; unknown opcodes
//! UnknownCommand. The capability bit MAV_PROTOCOL_CAPABILITY_FTP stays clear.

use super::{Outgoing, Vehicle};
use mavlink::MavHeader;
use mavlink::dialects::common::{FILE_TRANSFER_PROTOCOL_DATA, MavMessage};

/// Opcodes (the FTP header's `opcode`).
mod op {
    pub const TERMINATE_SESSION: u8 = 1;
    pub const RESET_SESSIONS: u8 = 2;
    pub const LIST_DIRECTORY: u8 = 3;
    pub const OPEN_FILE_RO: u8 = 4;
    pub const READ_FILE: u8 = 5;
    pub const CREATE_FILE: u8 = 6;
    pub const WRITE_FILE: u8 = 7;
    pub const REMOVE_FILE: u8 = 8;
    pub const CREATE_DIRECTORY: u8 = 9;
    pub const REMOVE_DIRECTORY: u8 = 10;
    pub const OPEN_FILE_WO: u8 = 11;
    pub const TRUNCATE_FILE: u8 = 12;
    pub const RENAME: u8 = 13;
    pub const CALC_FILE_CRC32: u8 = 14;
    pub const BURST_READ_FILE: u8 = 15;
    pub const ACK: u8 = 128;
    pub const NAK: u8 = 129;
}

/// NAK error codes (first data byte).
mod err {
    pub const FAIL: u8 = 1;
    pub const INVALID_SESSION: u8 = 4;
    pub const UNKNOWN_COMMAND: u8 = 7;
    pub const FILE_NOT_FOUND: u8 = 10;
}

/// The answer to one FTP request payload: (opcode, data).
pub(super) fn answer(request_opcode: u8) -> (u8, Option<u8>) {
    match request_opcode {
        op::TERMINATE_SESSION | op::RESET_SESSIONS => (op::ACK, None),
        op::LIST_DIRECTORY
        | op::OPEN_FILE_RO
        | op::CALC_FILE_CRC32
        | op::REMOVE_FILE
        | op::REMOVE_DIRECTORY
        | op::RENAME => (op::NAK, Some(err::FILE_NOT_FOUND)),
        op::READ_FILE | op::BURST_READ_FILE | op::WRITE_FILE => {
            (op::NAK, Some(err::INVALID_SESSION))
        }
        op::CREATE_FILE | op::CREATE_DIRECTORY | op::OPEN_FILE_WO | op::TRUNCATE_FILE => {
            (op::NAK, Some(err::FAIL))
        }
        _ => (op::NAK, Some(err::UNKNOWN_COMMAND)),
    }
}

impl Vehicle {
    /// FILE_TRANSFER_PROTOCOL: one reply per request (replies are never answered).
    pub(super) fn handle_ftp(
        &mut self,
        h: &MavHeader,
        m: &FILE_TRANSFER_PROTOCOL_DATA,
        out: &mut Vec<Outgoing>,
    ) {
        let p = &m.payload;
        // Header: seq u16, session, opcode, size, req_opcode, burst_complete, padding, offset u32.
        let (seq, session, opcode) = (u16::from_le_bytes([p[0], p[1]]), p[2], p[3]);
        if opcode == op::ACK || opcode == op::NAK {
            return;
        }
        let (reply, error) = answer(opcode);
        let mut payload = [0u8; 251];
        payload[0..2].copy_from_slice(&seq.wrapping_add(1).to_le_bytes());
        payload[2] = session;
        payload[3] = reply;
        payload[5] = opcode;
        if let Some(e) = error {
            payload[4] = 1;
            payload[12] = e;
        }
        out.push(Outgoing::reply(MavMessage::FILE_TRANSFER_PROTOCOL(
            FILE_TRANSFER_PROTOCOL_DATA {
                target_network: 0,
                target_system: h.system_id as u8,
                target_component: h.component_id,
                payload,
            },
        )));
    }
}
