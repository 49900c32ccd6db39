//! The few ArduPilot messages the bridge reads that the `common` dialect lacks, decoded by
//! hand (building rust-mavlink's whole `ardupilotmega` dialect for one message would double
//! the codec's compile time): EKF_STATUS_REPORT (193, ArduPilot's EKF health, in
//! `ardupilotmega.xml`). The frame walker ([`super::parser`]) checks their CRC with the
//! CRC_EXTRA below and hands them up as [`Extra`].

/// EKF_STATUS_REPORT's message id.
pub const EKF_STATUS_REPORT_ID: u32 = 193;
/// EKF_STATUS_REPORT's CRC_EXTRA (from its field list; checked in the tests).
pub const EKF_STATUS_REPORT_CRC_EXTRA: u8 = 71;
/// Its payload length without the extension field `airspeed_variance` (5 floats + u16).
const EKF_STATUS_REPORT_BASE_LEN: usize = 22;

/// A message outside the `common` dialect, decoded.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Extra {
    /// ArduPilot's EKF_STATUS_REPORT.
    EkfStatusReport(EkfStatusReport),
}

/// ArduPilot's EKF_STATUS_REPORT: which estimates the EKF has, and its variances
/// (dimensionless test ratios, 1.0 = at the failsafe limit).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EkfStatusReport {
    /// EKF_STATUS_FLAGS bits ([`ekf`]).
    pub flags: u16,
    /// Velocity variance.
    pub velocity_variance: f32,
    /// Horizontal position variance.
    pub pos_horiz_variance: f32,
    /// Vertical position variance.
    pub pos_vert_variance: f32,
    /// Compass variance.
    pub compass_variance: f32,
    /// Terrain altitude variance.
    pub terrain_alt_variance: f32,
}

/// EKF_STATUS_FLAGS (ardupilotmega.xml).
pub mod ekf {
    /// Attitude estimate good.
    pub const ATTITUDE: u16 = 1;
    /// Horizontal velocity estimate good.
    pub const VELOCITY_HORIZ: u16 = 2;
    /// Vertical velocity estimate good.
    pub const VELOCITY_VERT: u16 = 4;
    /// Horizontal position (relative) good.
    pub const POS_HORIZ_REL: u16 = 8;
    /// Horizontal position (absolute: needs the EKF origin) good.
    pub const POS_HORIZ_ABS: u16 = 16;
    /// Vertical position (absolute) good.
    pub const POS_VERT_ABS: u16 = 32;
    /// Vertical position above ground good.
    pub const POS_VERT_AGL: u16 = 64;
    /// Constant-position mode: no position source (GPS) in use yet.
    pub const CONST_POS_MODE: u16 = 128;
    /// Predicted horizontal position (relative) good.
    pub const PRED_POS_HORIZ_REL: u16 = 256;
    /// Predicted horizontal position (absolute) good.
    pub const PRED_POS_HORIZ_ABS: u16 = 512;
    /// The EKF has not been initialised.
    pub const UNINITIALIZED: u16 = 1024;
    /// GPS glitching.
    pub const GPS_GLITCHING: u16 = 32768;

    /// Every named bit with its name, lowest first.
    pub const NAMES: [(u16, &str); 12] = [
        (ATTITUDE, "attitude"),
        (VELOCITY_HORIZ, "horizontal velocity"),
        (VELOCITY_VERT, "vertical velocity"),
        (POS_HORIZ_REL, "horizontal position (relative)"),
        (POS_HORIZ_ABS, "horizontal position (absolute)"),
        (POS_VERT_ABS, "vertical position (absolute)"),
        (POS_VERT_AGL, "height above ground"),
        (CONST_POS_MODE, "constant-position mode"),
        (
            PRED_POS_HORIZ_REL,
            "predicted horizontal position (relative)",
        ),
        (
            PRED_POS_HORIZ_ABS,
            "predicted horizontal position (absolute)",
        ),
        (UNINITIALIZED, "uninitialised"),
        (GPS_GLITCHING, "GPS glitching"),
    ];

    /// The names of the bits of `flags` (unnamed bits as hex), comma separated.
    pub fn describe(flags: u16) -> String {
        let mut v: Vec<String> = NAMES
            .iter()
            .filter(|(b, _)| flags & b != 0)
            .map(|(_, n)| (*n).to_string())
            .collect();
        let named = NAMES.iter().fold(0, |a, (b, _)| a | b);
        if flags & !named != 0 {
            v.push(format!("{:#06x}", flags & !named));
        }
        if v.is_empty() {
            "none".into()
        } else {
            v.join(", ")
        }
    }
}

/// The CRC_EXTRA of a message id this module decodes, if it does.
pub fn crc_extra(msgid: u32) -> Option<u8> {
    (msgid == EKF_STATUS_REPORT_ID).then_some(EKF_STATUS_REPORT_CRC_EXTRA)
}

/// Decode the payload of message `msgid` (MAVLink 2 trims trailing zeros: a short payload is
/// zero-extended). `None`: not a message of this module, or longer than it can be.
pub fn decode(msgid: u32, payload: &[u8]) -> Option<Extra> {
    if msgid != EKF_STATUS_REPORT_ID || payload.len() > EKF_STATUS_REPORT_BASE_LEN + 4 {
        return None;
    }
    let mut b = [0u8; EKF_STATUS_REPORT_BASE_LEN];
    let n = payload.len().min(b.len());
    b[..n].copy_from_slice(&payload[..n]);
    let f = |i: usize| f32::from_le_bytes([b[i], b[i + 1], b[i + 2], b[i + 3]]);
    Some(Extra::EkfStatusReport(EkfStatusReport {
        velocity_variance: f(0),
        pos_horiz_variance: f(4),
        pos_vert_variance: f(8),
        compass_variance: f(12),
        terrain_alt_variance: f(16),
        flags: u16::from_le_bytes([b[20], b[21]]),
    }))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// MAVLink's CRC-16/MCRF4XX (X.25), as CRC_EXTRA is defined on.
    fn x25(bytes: &[u8]) -> u16 {
        let mut crc: u16 = 0xFFFF;
        for &b in bytes {
            let mut tmp = b ^ (crc & 0xFF) as u8;
            tmp ^= tmp << 4;
            crc = (crc >> 8) ^ ((tmp as u16) << 8) ^ ((tmp as u16) << 3) ^ ((tmp as u16) >> 4);
        }
        crc
    }

    #[test]
    fn crc_extra_is_the_one_of_the_message_definition() {
        // mavgen: the name, then each non-extension field in wire order (largest type
        // first): "type name ".
        let mut s = String::from("EKF_STATUS_REPORT ");
        for f in [
            "velocity_variance",
            "pos_horiz_variance",
            "pos_vert_variance",
            "compass_variance",
            "terrain_alt_variance",
        ] {
            s.push_str(&format!("float {f} "));
        }
        s.push_str("uint16_t flags ");
        let crc = x25(s.as_bytes());
        assert_eq!(
            ((crc & 0xFF) ^ (crc >> 8)) as u8,
            EKF_STATUS_REPORT_CRC_EXTRA
        );
    }

    #[test]
    fn decodes_a_pymavlink_frame_payload() {
        // pymavlink 2.4.50 ardupilotmega: EKF_STATUS_REPORT(flags 0x033f, 0.1, 0.2, 0.3, 0.4,
        // 0.5, airspeed 0.6) packed as MAVLink 2 from 1/1; its payload (26 bytes):
        let frame = hex::decode(
            "fd1a0000000101c10000cdcccc3dcdcc4c3e9a99993ecdcccc3e0000003f3f039a99193fc961",
        )
        .unwrap();
        let payload = &frame[10..10 + 26];
        let Some(Extra::EkfStatusReport(r)) = decode(193, payload) else {
            panic!()
        };
        assert_eq!(r.flags, 0x033f);
        assert_eq!(r.velocity_variance, 0.1);
        assert_eq!(r.terrain_alt_variance, 0.5);
        // Trimmed trailing zeros are zero-extended.
        let Some(Extra::EkfStatusReport(r)) = decode(193, &payload[..21]) else {
            panic!()
        };
        assert_eq!(r.flags, 0x3f);
        assert_eq!(decode(192, payload), None);
        assert_eq!(decode(193, &[0; 40]), None);
    }

    #[test]
    fn flags_are_described_by_name() {
        assert_eq!(
            ekf::describe(0x00a7),
            "attitude, horizontal velocity, vertical velocity, vertical position (absolute), constant-position mode"
        );
        assert_eq!(ekf::describe(0), "none");
        assert_eq!(ekf::describe(0x2000), "0x2000");
    }
}
