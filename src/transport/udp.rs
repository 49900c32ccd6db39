//! The bridge's own UDP transport (`udpin:` / `udpout:`), feeding datagrams to the frame
//! walker ([`crate::link::parser`]), with two things rust-mavlink's `udpin` connection lacks:
//!
//! - **A pinned peer.** rust-mavlink's `udpin` replies to whoever sent the last datagram, so
//!   a single stray or hostile datagram on the bridge's port redirects the setpoint stream.
//!   Here, replies go to the sender of the last *valid* frame only until the receive task
//!   [`pin`](UdpLink::pin)s the autopilot's address (its first accepted HEARTBEAT); from then
//!   on datagrams from any other address are dropped and counted, and nothing else can move
//!   the destination. [`unpin`](UdpLink::unpin) (on heartbeat loss) accepts datagrams from any
//!   address again so the vehicle can come back from a new one, but replies keep going to the
//!   last pinned address until the receive task pins the vehicle again (on its next HEARTBEAT,
//!   by sysid): a foreign system's datagram never moves the destination once it was pinned.
//! - **Counted rejections** ([`Rejection`]), from the frame walker, plus foreign addresses.
//!
//! `udpout:` sends to its fixed address and accepts frames from anyone (the system-id filter
//! still applies above this layer).

use std::collections::VecDeque;
use std::io;
use std::net::SocketAddr;
use std::sync::Mutex;
use std::sync::atomic::AtomicU8;

use mavlink::dialects::common::MavMessage;
use mavlink::{MavHeader, SigningConfig, SigningData};

use crate::link::parser::{Received, Rejection, parse_datagram};

/// Largest UDP payload.
const MAX_DATAGRAM: usize = 65_536;

/// Whom to send to.
#[derive(Clone, Copy, Debug)]
struct Peer {
    dest: Option<SocketAddr>,
    /// `udpin`: pinned to the autopilot. `udpout`: always (the configured address).
    pinned: bool,
    /// `udpout`: accept frames from any address.
    fixed: bool,
    /// Pinned at least once: the destination no longer follows senders.
    ever_pinned: bool,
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
                ever_pinned: dest.is_some(),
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
            p.ever_pinned = true;
        }
    }

    /// Accept datagrams from any address again (`udpin`), e.g. after a heartbeat loss; replies
    /// still go to the last pinned address until [`pin`](Self::pin) is called again.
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
        let raw = super::encode_v2(header, &self.seq, self.signing.as_ref(), msg);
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
            parse_datagram(&buf[..n], self.signing.as_ref(), self.require_signed, |r| {
                any_valid |= r.is_ok();
                queue.push_back(Received::of(r, Some(from)));
            });
            if any_valid && !peer.pinned && !peer.ever_pinned {
                let mut p = self.peer.lock().unwrap_or_else(|e| e.into_inner());
                if !p.pinned && !p.ever_pinned {
                    p.dest = Some(from);
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::link::parser::testutil::{frame, h, pos};
    use mavlink::MavlinkVersion;
    use mavlink::dialects::common::HEARTBEAT_DATA;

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
        // Unpinned (heartbeat loss): anyone's frames are read again (the vehicle may come back
        // from a new address), but replies stay with the vehicle until it is pinned again.
        link.unpin();
        rogue
            .send_to(&frame(MavlinkVersion::V2, 1, &hb()), me)
            .unwrap();
        assert!(matches!(
            link.recv().await.unwrap(),
            Received::Message { .. }
        ));
        assert!(link.send(&h(255), &hb()).await.unwrap() > 0);
        assert!(vehicle.recv_from(&mut buf).is_ok(), "still the vehicle");
        assert!(rogue.recv_from(&mut buf).is_err(), "rogue got nothing");
        link.pin(rogue.local_addr().unwrap());
        assert!(link.send(&h(255), &hb()).await.unwrap() > 0);
        assert!(rogue.recv_from(&mut buf).is_ok(), "re-pinned by the caller");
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
