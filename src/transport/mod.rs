//! Transports (tokio): the bridge's own UDP link ([`udp::UdpLink`]: pinned peer, counted
//! rejections) for `udpin:`/`udpout:`, its own stream link ([`stream::StreamLink`]: counted
//! rejections, a dead link named at once, reopen) for `tcpout:`/`tcpin:`/`serial:`, and
//! rust-mavlink's async connection for the rest (broadcast, file). Addresses are parsed by
//! [`crate::link::address`].

pub mod stream;
pub mod udp;

use std::sync::atomic::{AtomicU8, Ordering};

use mavlink::dialects::common::MavMessage;
use mavlink::error::{MessageReadError, ParserError};
use mavlink::{AsyncMavConnection, MAVLinkV2MessageRaw, MavHeader, SigningData};

use crate::link::signing::{self, SigningKey};
use crate::link::{LinkError, Received, Rejection, address};

/// The bridge's connection (see the module docs). One `Arc` feeds the receive task and every
/// sender.
pub enum Conn {
    /// `udpin:` / `udpout:`.
    Udp(udp::UdpLink),
    /// `tcpout:` / `tcpin:` / `serial:`.
    Stream(stream::StreamLink),
    /// Any other rust-mavlink address (`udpbcast:`, `file:`).
    Mav(mavlink::AsyncConnection<MavMessage>),
}

impl Conn {
    /// Send `msg` (MAVLink 2; signed if signing is on). `Ok(0)`: no peer to send to yet.
    pub async fn send(&self, header: &MavHeader, msg: &MavMessage) -> std::io::Result<usize> {
        match self {
            Conn::Udp(u) => u.send(header, msg).await,
            Conn::Stream(s) => s.send(header, msg).await,
            Conn::Mav(c) => c.send(header, msg).await.map_err(|e| match e {
                mavlink::error::MessageWriteError::Io(e) => e,
                e => std::io::Error::other(e.to_string()),
            }),
        }
    }

    /// The next message or rejection; `Err` only when the transport fails (named: which link,
    /// what happened). rust-mavlink's reader (broadcast, file) skips bad-CRC frames and
    /// wrongly signed ones without a trace, so there only undecodable payloads are seen as
    /// rejections.
    pub async fn recv(&self) -> std::io::Result<Received> {
        match self {
            Conn::Udp(u) => u.recv().await,
            Conn::Stream(s) => s.recv().await,
            Conn::Mav(c) => match c.recv().await {
                Ok((header, msg)) => Ok(Received::Message {
                    header,
                    msg,
                    from: None,
                }),
                Err(MessageReadError::Parse(ParserError::UnknownMessage { id })) => {
                    Ok(Received::Rejected(Rejection::UnknownId(id)))
                }
                Err(MessageReadError::Parse(_)) => Ok(Received::Rejected(Rejection::Malformed)),
                Err(MessageReadError::Io(e)) => Err(e),
            },
        }
    }

    /// Pin replies to `addr` (UDP; see [`udp::UdpLink::pin`]).
    pub fn pin(&self, addr: std::net::SocketAddr) {
        if let Conn::Udp(u) = self {
            u.pin(addr);
        }
    }

    /// Unpin (UDP; see [`udp::UdpLink::unpin`]).
    pub fn unpin(&self) {
        if let Conn::Udp(u) = self {
            u.unpin();
        }
    }

    /// Whether this link has a peer address that can be pinned and is not yet.
    pub fn wants_pin(&self) -> bool {
        matches!(self, Conn::Udp(u) if u.pinned().is_none())
    }

    /// Whether the link can be opened again after it died ([`Conn::reopen`]): TCP and serial.
    pub fn can_reopen(&self) -> bool {
        matches!(self, Conn::Stream(_))
    }

    /// Open a dead link again (TCP: connect / accept the next client; serial: open the device).
    pub async fn reopen(&self) -> std::io::Result<()> {
        match self {
            Conn::Stream(s) => s.reopen().await,
            _ => Err(std::io::Error::other("this link cannot be reopened")),
        }
    }

    /// [`Conn::reopen`] until it works or `budget` runs out, waiting 0.5 s before the first
    /// attempt and doubling up to 8 s; `on_retry(attempt, wait, error)` is told before each
    /// wait after a failed attempt. The last error if it never worked.
    pub async fn reopen_with_backoff(
        &self,
        budget: std::time::Duration,
        mut on_retry: impl FnMut(u32, std::time::Duration, &std::io::Error),
    ) -> std::io::Result<()> {
        use std::time::Duration;
        let deadline = tokio::time::Instant::now() + budget;
        let mut wait = Duration::from_millis(500);
        let mut attempt = 1;
        loop {
            let left = deadline.saturating_duration_since(tokio::time::Instant::now());
            tokio::time::sleep(wait.min(left)).await;
            let left = deadline.saturating_duration_since(tokio::time::Instant::now());
            // A tcpin listener waits for its next client: bounded by the budget too.
            let e = match tokio::time::timeout(left.max(Duration::from_millis(1)), self.reopen())
                .await
            {
                Ok(Ok(())) => return Ok(()),
                Ok(Err(e)) => e,
                Err(_) => std::io::Error::new(std::io::ErrorKind::TimedOut, "no connection"),
            };
            if tokio::time::Instant::now() >= deadline {
                return Err(e);
            }
            wait = (wait * 2).min(Duration::from_secs(8));
            on_retry(attempt, wait, &e);
            attempt += 1;
        }
    }

    /// MAVLink 2 signing with `key` (`None`: off); unsigned input dropped if `require`d.
    pub fn setup_signing(&mut self, key: Option<&SigningKey>, require: bool) {
        match self {
            Conn::Udp(u) => u.setup_signing(key.map(|k| *k.bytes()), signing::LINK_ID, require),
            Conn::Stream(s) => s.setup_signing(key.map(|k| *k.bytes()), signing::LINK_ID, require),
            Conn::Mav(c) => c.setup_signing(key.map(|k| signing::config(k, require))),
        }
    }
}

/// One message as the MAVLink 2 frame the bridge's own transports ([`udp`], [`stream`]) send:
/// `header` with the link's next sequence number (`seq`), signed if `signing` is on.
fn encode_v2(
    header: &MavHeader,
    seq: &AtomicU8,
    signing: Option<&SigningData>,
    msg: &MavMessage,
) -> MAVLinkV2MessageRaw {
    let header = MavHeader {
        sequence: seq.fetch_add(1, Ordering::Relaxed),
        ..*header
    };
    let mut raw = MAVLinkV2MessageRaw::new();
    match signing {
        Some(s) => {
            raw.serialize_message_for_signing(header, msg);
            s.sign_message(&mut raw);
        }
        None => raw.serialize_message(header, msg),
    }
    raw
}

fn configure(mut conn: mavlink::AsyncConnection<MavMessage>) -> Conn {
    conn.set_protocol_version(mavlink::MavlinkVersion::V2);
    // PX4/pymavlink may talk MAVLink 1 first: accept both.
    conn.set_allow_recv_any_version(true);
    Conn::Mav(conn)
}

/// Resolve `host:port` (tokio's resolver: the blocking lookup runs off the runtime's threads).
async fn resolve(addr: &str, norm: &str) -> Result<std::net::SocketAddr, LinkError> {
    let open = |source| LinkError::Open {
        address: norm.to_string(),
        source,
    };
    tokio::net::lookup_host(addr)
        .await
        .map_err(open)?
        .next()
        .ok_or_else(|| open(std::io::Error::other("the host resolves to no address")))
}

/// Open a connection from any accepted address spelling (see [`address::normalize`]).
pub async fn connect(addr: &str) -> Result<Conn, LinkError> {
    let norm = address::normalize(addr)?;
    let open = |source| LinkError::Open {
        address: norm.clone(),
        source,
    };
    if let Some(hp) = norm.strip_prefix("udpin:") {
        let sock = std::net::UdpSocket::bind(resolve(hp, &norm).await?).map_err(open)?;
        return udp::UdpLink::listen(sock).map(Conn::Udp).map_err(open);
    }
    if let Some(hp) = norm.strip_prefix("udpout:") {
        let dest = resolve(hp, &norm).await?;
        let any: std::net::SocketAddr = if dest.is_ipv4() {
            (std::net::Ipv4Addr::UNSPECIFIED, 0).into()
        } else {
            (std::net::Ipv6Addr::UNSPECIFIED, 0).into()
        };
        let sock = std::net::UdpSocket::bind(any).map_err(open)?;
        return udp::UdpLink::to(sock, dest).map(Conn::Udp).map_err(open);
    }
    if let Some(hp) = norm.strip_prefix("tcpout:") {
        let a = resolve(hp, &norm).await?;
        return stream::StreamLink::tcp_out(a, &norm)
            .await
            .map(Conn::Stream)
            .map_err(open);
    }
    if let Some(hp) = norm.strip_prefix("tcpin:") {
        let a = resolve(hp, &norm).await?;
        return stream::StreamLink::tcp_in(a, &norm)
            .await
            .map(Conn::Stream)
            .map_err(open);
    }
    if let Some(rest) = norm.strip_prefix("serial:") {
        let (path, baud) = rest
            .rsplit_once(':')
            .and_then(|(p, b)| Some((p, b.parse::<u32>().ok()?)))
            .ok_or_else(|| LinkError::Address {
                address: addr.to_string(),
                reason: "expected serial:DEVICE:BAUD",
            })?;
        return stream::StreamLink::serial(path, baud, &norm)
            .await
            .map(Conn::Stream)
            .map_err(open);
    }
    let conn = mavlink::connect_async::<MavMessage>(&norm)
        .await
        .map_err(open)?;
    Ok(configure(conn))
}

/// Open a `udpin` connection on an already bound socket (tests and the demo bind
/// `127.0.0.1:0` first so the port is known before the vehicle starts).
pub async fn connect_udp_socket(socket: std::net::UdpSocket) -> Result<Conn, LinkError> {
    let address = socket
        .local_addr()
        .map(|a| a.to_string())
        .unwrap_or_default();
    udp::UdpLink::listen(socket)
        .map(Conn::Udp)
        .map_err(|source| LinkError::Open { address, source })
}
