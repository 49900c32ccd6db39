//! The bridge's own UDP transport (`udpin:` / `udpout:`), built on rust-mavlink's frame types,
//! CRC, signing and message parser, with two things its `udpin` connection lacks:
//!
//! - **A pinned peer.** rust-mavlink's `udpin` replies to whoever sent the last datagram, so
//!   a single stray or hostile datagram on the bridge's port redirects the setpoint stream.
//!   Here, replies go to the sender of the last *valid* frame only until the receive task
//!   [`pin`](UdpLink::pin)s the autopilot's address (its first accepted HEARTBEAT); from then
//!   on datagrams from any other address are dropped and counted, and nothing else can move
//!   the destination. [`unpin`](UdpLink::unpin) (on heartbeat loss) lets the vehicle come
//!   back from a new address; the receive task pins it again on its next HEARTBEAT.
//! - **Counted rejections.** Every frame that is not returned is classified
//!   ([`Rejection`]): junk or bad CRC, unknown message id, unsigned or wrongly signed
//!   (replayed) when signing is on, foreign address. rust-mavlink's reader skips those
//!   silently.
//!
//! One datagram may hold several frames (MAVLink routers pack them); they are returned one by
//! one, in order. `udpout:` sends to its fixed address and accepts frames from anyone (the
//! system-id filter still applies above this layer).

use std::collections::VecDeque;
use std::io;
use std::net::SocketAddr;
use std::sync::Mutex;
use std::sync::atomic::{AtomicU8, Ordering};

use mavlink::dialects::common::MavMessage;
use mavlink::{
    MAVLinkV1MessageRaw, MAVLinkV2MessageRaw, MavHeader, MavlinkVersion, Message, SigningConfig,
    SigningData,
};

/// Largest UDP payload.
const MAX_DATAGRAM: usize = 65_536;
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

/// Whom to send to.
#[derive(Clone, Copy, Debug)]
struct Peer {
    dest: Option<SocketAddr>,
    /// `udpin`: pinned to the autopilot. `udpout`: always (the configured address).
    pinned: bool,
    /// `udpout`: accept frames from any address.
    fixed: bool,
}

struct RxState {
    buf: Vec<u8>,
    queue: VecDeque<Received>,
}

/// A MAVLink UDP link. See the module docs.
pub struct UdpLink {
    socket: tokio::net::UdpSocket,
    peer: Mutex<Peer>,
    rx: tokio::sync::Mutex<RxState>,
    signing: Option<SigningData>,
    /// Signing on and unsigned input refused.
    require_signed: bool,
    seq: AtomicU8,
}

impl UdpLink {
    /// Listen on `socket` (`udpin`): reply to the autopilot once pinned.
    pub fn listen(socket: std::net::UdpSocket) -> io::Result<Self> {
        Self::new(socket, None)
    }

    /// Send to `dest` (`udpout`) from `socket` (bind `0.0.0.0:0` for an ephemeral port).
    pub fn to(socket: std::net::UdpSocket, dest: SocketAddr) -> io::Result<Self> {
        Self::new(socket, Some(dest))
    }

    fn new(socket: std::net::UdpSocket, dest: Option<SocketAddr>) -> io::Result<Self> {
        socket.set_nonblocking(true)?;
        Ok(UdpLink {
            socket: tokio::net::UdpSocket::from_std(socket)?,
            peer: Mutex::new(Peer {
                dest,
                pinned: dest.is_some(),
                fixed: dest.is_some(),
            }),
            rx: tokio::sync::Mutex::new(RxState {
                buf: vec![0; MAX_DATAGRAM],
                queue: VecDeque::new(),
            }),
            signing: None,
            require_signed: false,
            seq: AtomicU8::new(0),
        })
    }

    /// The bound address.
    pub fn local_addr(&self) -> io::Result<SocketAddr> {
        self.socket.local_addr()
    }

    /// Turn MAVLink 2 signing on (rust-mavlink's `SigningData`): everything sent is signed
    /// with `link_id`, signed input is verified (wrong key or replay dropped), and unsigned
    /// input (MAVLink 1 included) is dropped if `require`d. `None`: signing off.
    pub fn setup_signing(&mut self, key: Option<[u8; 32]>, link_id: u8, require: bool) {
        self.require_signed = key.is_some() && require;
        self.signing =
            key.map(|k| SigningData::from_config(SigningConfig::new(k, link_id, true, !require)));
    }

    /// Send replies only to `addr` and drop datagrams from anywhere else (`udpin`; a no-op
    /// for `udpout`, which is pinned to its configured address).
    pub fn pin(&self, addr: SocketAddr) {
        let mut p = self.peer.lock().unwrap_or_else(|e| e.into_inner());
        if !p.fixed {
            p.dest = Some(addr);
            p.pinned = true;
        }
    }

    /// Forget the pinned address (`udpin`): the next valid frame's sender is replied to until
    /// [`pin`](Self::pin) is called again. Datagrams already sent keep their destination.
    pub fn unpin(&self) {
        let mut p = self.peer.lock().unwrap_or_else(|e| e.into_inner());
        if !p.fixed {
            p.pinned = false;
        }
    }

    /// The pinned address, if any.
    pub fn pinned(&self) -> Option<SocketAddr> {
        let p = *self.peer.lock().unwrap_or_else(|e| e.into_inner());
        if p.pinned { p.dest } else { None }
    }

    /// Send one message as MAVLink 2 (signed if signing is on) to the current destination.
    /// `Ok(0)`: no destination yet (nothing heard).
    pub async fn send(&self, header: &MavHeader, msg: &MavMessage) -> io::Result<usize> {
        let Some(dest) = self.peer.lock().unwrap_or_else(|e| e.into_inner()).dest else {
            return Ok(0);
        };
        let header = MavHeader {
            sequence: self.seq.fetch_add(1, Ordering::Relaxed),
            ..*header
        };
        let mut raw = MAVLinkV2MessageRaw::new();
        match &self.signing {
            Some(s) => {
                raw.serialize_message_for_signing(header, msg);
                s.sign_message(&mut raw);
            }
            _ => raw.serialize_message(header, msg),
        }
        self.socket.send_to(raw.raw_bytes(), dest).await
    }

    /// The next frame or rejection. Errors only on socket failure.
    pub async fn recv(&self) -> io::Result<Received> {
        let mut rx = self.rx.lock().await;
        loop {
            if let Some(r) = rx.queue.pop_front() {
                return Ok(r);
            }
            let RxState { buf, queue } = &mut *rx;
            let (n, from) = match self.socket.recv_from(buf).await {
                Ok(v) => v,
                // ICMP port unreachable from an earlier send (the vehicle not up yet / gone):
                // not a failure of this socket.
                Err(e) if e.kind() == io::ErrorKind::ConnectionRefused => continue,
                Err(e) => return Err(e),
            };
            let peer = *self.peer.lock().unwrap_or_else(|e| e.into_inner());
            if peer.pinned && !peer.fixed && peer.dest != Some(from) {
                queue.push_back(Received::Rejected(Rejection::ForeignAddress));
                continue;
            }
            let mut any_valid = false;
            parse_datagram(
                &buf[..n],
                self.signing.as_ref(),
                self.require_signed,
                |r| match r {
                    Ok((header, msg)) => {
                        any_valid = true;
                        queue.push_back(Received::Message {
                            header,
                            msg,
                            from: Some(from),
                        });
                    }
                    Err(rej) => queue.push_back(Received::Rejected(rej)),
                },
            );
            if any_valid && !peer.pinned {
                let mut p = self.peer.lock().unwrap_or_else(|e| e.into_inner());
                if !p.pinned {
                    p.dest = Some(from);
                }
            }
        }
    }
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

#[cfg(test)]
mod tests {
    use super::*;
    use mavlink::dialects::common::{HEARTBEAT_DATA, LOCAL_POSITION_NED_DATA};

    fn h(sysid: u32) -> MavHeader {
        MavHeader {
            system_id: sysid,
            component_id: 1,
            sequence: 0,
        }
    }
    fn pos(t: u32) -> MavMessage {
        MavMessage::LOCAL_POSITION_NED(LOCAL_POSITION_NED_DATA {
            time_boot_ms: t,
            vz: 1.0, // a full-length payload (MAVLink 2 trims trailing zeros)
            ..Default::default()
        })
    }
    fn frame(v: MavlinkVersion, sysid: u32, m: &MavMessage) -> Vec<u8> {
        let mut b = Vec::new();
        mavlink::write_versioned_msg(&mut b, v, h(sysid), m).unwrap();
        b
    }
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

    fn udp(addr: &str) -> std::net::UdpSocket {
        let s = std::net::UdpSocket::bind(addr).unwrap();
        s.set_read_timeout(Some(std::time::Duration::from_millis(300)))
            .unwrap();
        s
    }

    fn hb() -> MavMessage {
        MavMessage::HEARTBEAT(HEARTBEAT_DATA::default())
    }

    #[tokio::test]
    async fn pinned_link_ignores_other_senders_and_keeps_its_destination() {
        let link = UdpLink::listen(std::net::UdpSocket::bind("127.0.0.1:0").unwrap()).unwrap();
        let me = link.local_addr().unwrap();
        let vehicle = udp("127.0.0.1:0");
        let rogue = udp("127.0.0.1:0");
        // Nothing heard: nowhere to send.
        assert_eq!(link.send(&h(255), &hb()).await.unwrap(), 0);
        // Junk alone does not make anyone the destination.
        rogue.send_to(b"\x00junk", me).unwrap();
        assert!(matches!(
            link.recv().await.unwrap(),
            Received::Rejected(Rejection::Malformed)
        ));
        assert_eq!(link.send(&h(255), &hb()).await.unwrap(), 0);
        vehicle
            .send_to(&frame(MavlinkVersion::V2, 1, &hb()), me)
            .unwrap();
        let Received::Message { from, .. } = link.recv().await.unwrap() else {
            panic!("expected the heartbeat");
        };
        assert_eq!(from, Some(vehicle.local_addr().unwrap()));
        link.pin(vehicle.local_addr().unwrap());
        // A rogue's valid frame is dropped and does not redirect replies.
        rogue
            .send_to(&frame(MavlinkVersion::V2, 1, &pos(5)), me)
            .unwrap();
        assert!(matches!(
            link.recv().await.unwrap(),
            Received::Rejected(Rejection::ForeignAddress)
        ));
        assert!(link.send(&h(255), &hb()).await.unwrap() > 0);
        let mut buf = [0u8; 300];
        assert!(vehicle.recv_from(&mut buf).is_ok(), "vehicle got the reply");
        assert!(rogue.recv_from(&mut buf).is_err(), "rogue got nothing");
        // Unpinned (heartbeat loss): the next valid sender is replied to.
        link.unpin();
        rogue
            .send_to(&frame(MavlinkVersion::V2, 1, &hb()), me)
            .unwrap();
        assert!(matches!(
            link.recv().await.unwrap(),
            Received::Message { .. }
        ));
        assert!(link.send(&h(255), &hb()).await.unwrap() > 0);
        assert!(rogue.recv_from(&mut buf).is_ok());
    }

    #[tokio::test]
    async fn signed_link_interoperates_with_itself() {
        let key = [3u8; 32];
        let mut a = UdpLink::listen(std::net::UdpSocket::bind("127.0.0.1:0").unwrap()).unwrap();
        a.setup_signing(Some(key), 1, true);
        let a_addr = a.local_addr().unwrap();
        let mut b = UdpLink::to(std::net::UdpSocket::bind("127.0.0.1:0").unwrap(), a_addr).unwrap();
        b.setup_signing(Some(key), 2, true);
        b.send(&h(1), &pos(77)).await.unwrap();
        match a.recv().await.unwrap() {
            Received::Message { msg, .. } => {
                assert!(matches!(msg, MavMessage::LOCAL_POSITION_NED(p) if p.time_boot_ms == 77))
            }
            r => panic!("{r:?}"),
        }
        let mut c = UdpLink::to(std::net::UdpSocket::bind("127.0.0.1:0").unwrap(), a_addr).unwrap();
        c.setup_signing(Some([4u8; 32]), 2, true);
        c.send(&h(1), &pos(78)).await.unwrap();
        assert!(matches!(
            a.recv().await.unwrap(),
            Received::Rejected(Rejection::BadSignature)
        ));
    }
}
