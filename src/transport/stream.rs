//! The bridge's TCP and serial transport (`tcpout:`, `tcpin:`, `serial:`): a byte stream fed to
//! the frame walker ([`crate::link::parser::parse_stream`]), like the UDP one
//! ([`super::udp`]), so on every transport
//!
//! - every frame not returned is counted ([`Rejection`]: rust-mavlink's stream readers skip
//!   bad frames without a trace), and ArduPilot's EKF_STATUS_REPORT, which the `common`
//!   dialect lacks, is decoded ([`crate::link::extra`]);
//! - **a dead link is named at once**: the peer closing the connection (end of file), a reset,
//!   a write into a broken pipe or a serial port that went away end [`StreamLink::recv`] /
//!   [`StreamLink::send`] with an error that says which link and what happened, e.g.
//!   "tcpout:127.0.0.1:5760: the autopilot closed the connection"; after that every send
//!   fails at once with the same error instead of writing into the void;
//! - [`StreamLink::reopen`] connects again (a new TCP connection, the next client on a
//!   `tcpin` listener, the serial device opened again), for the optional reconnect.

use std::collections::VecDeque;
use std::io;
use std::net::SocketAddr;
use std::sync::Mutex;
use std::sync::atomic::AtomicU8;

use mavlink::dialects::common::MavMessage;
use mavlink::{MavHeader, SigningConfig, SigningData};
use tokio::io::{AsyncRead, AsyncReadExt, AsyncWrite, AsyncWriteExt};

use crate::link::parser::{Received, parse_stream};

/// Bytes read per `read()`.
const READ_CHUNK: usize = 4096;

type Reader = Box<dyn AsyncRead + Send + Unpin>;
type Writer = Box<dyn AsyncWrite + Send + Unpin>;

/// Where the stream comes from, to open it (again).
enum Endpoint {
    /// Connect to this address.
    TcpOut(SocketAddr),
    /// Accept the next client of this listener.
    TcpIn(tokio::net::TcpListener),
    /// Open this device at this baud rate.
    Serial { path: String, baud: u32 },
}

struct RxState {
    reader: Option<Reader>,
    buf: Vec<u8>,
    queue: VecDeque<Received>,
}

/// A MAVLink link over a byte stream. See the module docs.
pub struct StreamLink {
    /// The address as given (normalized), for messages.
    address: String,
    endpoint: Endpoint,
    rx: tokio::sync::Mutex<RxState>,
    tx: tokio::sync::Mutex<Option<Writer>>,
    /// Why the link died, once it did (until [`StreamLink::reopen`]).
    dead: Mutex<Option<(io::ErrorKind, String)>>,
    signing: Option<SigningData>,
    require_signed: bool,
    seq: AtomicU8,
}

impl StreamLink {
    /// Connect to `addr` (TCP client); `address` names the link in messages.
    pub async fn tcp_out(addr: SocketAddr, address: &str) -> io::Result<Self> {
        let link = Self::new(address, Endpoint::TcpOut(addr));
        link.reopen().await?;
        Ok(link)
    }

    /// Listen on `addr` and wait for one client (TCP server).
    pub async fn tcp_in(addr: SocketAddr, address: &str) -> io::Result<Self> {
        let listener = tokio::net::TcpListener::bind(addr).await?;
        let link = Self::new(address, Endpoint::TcpIn(listener));
        link.reopen().await?;
        Ok(link)
    }

    /// Open serial device `path` at `baud` (8N1, no flow control).
    pub async fn serial(path: &str, baud: u32, address: &str) -> io::Result<Self> {
        let link = Self::new(
            address,
            Endpoint::Serial {
                path: path.to_string(),
                baud,
            },
        );
        link.reopen().await?;
        Ok(link)
    }

    fn new(address: &str, endpoint: Endpoint) -> Self {
        StreamLink {
            address: address.to_string(),
            endpoint,
            rx: tokio::sync::Mutex::new(RxState {
                reader: None,
                buf: Vec::with_capacity(2 * READ_CHUNK),
                queue: VecDeque::new(),
            }),
            tx: tokio::sync::Mutex::new(None),
            dead: Mutex::new(None),
            signing: None,
            require_signed: false,
            seq: AtomicU8::new(0),
        }
    }

    /// The address this link was opened with.
    pub fn address(&self) -> &str {
        &self.address
    }

    /// MAVLink 2 signing, as [`super::udp::UdpLink::setup_signing`].
    pub fn setup_signing(&mut self, key: Option<[u8; 32]>, link_id: u8, require: bool) {
        self.require_signed = key.is_some() && require;
        self.signing =
            key.map(|k| SigningData::from_config(SigningConfig::new(k, link_id, true, !require)));
    }

    /// Open the stream (again): connect, accept the next client, or open the device. Clears
    /// the dead state and any partial frame of the old stream.
    pub async fn reopen(&self) -> io::Result<()> {
        let (r, w): (Reader, Writer) = match &self.endpoint {
            Endpoint::TcpOut(a) => {
                let s = tokio::net::TcpStream::connect(a).await?;
                s.set_nodelay(true)?;
                let (r, w) = s.into_split();
                (Box::new(r), Box::new(w))
            }
            Endpoint::TcpIn(l) => {
                let (s, _) = l.accept().await?;
                s.set_nodelay(true)?;
                let (r, w) = s.into_split();
                (Box::new(r), Box::new(w))
            }
            Endpoint::Serial { path, baud } => {
                use tokio_serial::SerialPortBuilderExt;
                let port = tokio_serial::new(path, *baud)
                    .data_bits(tokio_serial::DataBits::Eight)
                    .parity(tokio_serial::Parity::None)
                    .stop_bits(tokio_serial::StopBits::One)
                    .flow_control(tokio_serial::FlowControl::None)
                    .open_native_async()
                    .map_err(io::Error::from)?;
                let (r, w) = tokio::io::split(port);
                (Box::new(r), Box::new(w))
            }
        };
        {
            let mut rx = self.rx.lock().await;
            rx.reader = Some(r);
            rx.buf.clear();
            rx.queue.clear();
        }
        *self.tx.lock().await = Some(w);
        *self.dead.lock().unwrap_or_else(|e| e.into_inner()) = None;
        Ok(())
    }

    /// Why the link is dead, if it is.
    pub fn dead(&self) -> Option<String> {
        self.dead
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .as_ref()
            .map(|(_, m)| m.clone())
    }

    /// Record that the link died of `e` (the first cause wins) and return the named error.
    fn die(&self, e: &io::Error, reading: bool) -> io::Error {
        let mut d = self.dead.lock().unwrap_or_else(|e| e.into_inner());
        if d.is_none() {
            *d = Some((e.kind(), self.describe(e, reading)));
        }
        let (kind, msg) = d.as_ref().expect("just set");
        io::Error::new(*kind, msg.clone())
    }

    fn describe(&self, e: &io::Error, reading: bool) -> String {
        use io::ErrorKind as K;
        let serial = matches!(self.endpoint, Endpoint::Serial { .. });
        let what = match e.kind() {
            K::UnexpectedEof if serial => "the serial port closed (device unplugged?)".into(),
            K::UnexpectedEof => "the autopilot closed the connection".into(),
            K::ConnectionReset => "the connection was reset by the autopilot".into(),
            K::BrokenPipe => "the connection is broken (the autopilot went away)".into(),
            K::ConnectionAborted => "the connection was aborted".into(),
            _ if reading => format!("read failed: {e}"),
            _ => format!("write failed: {e}"),
        };
        format!("{}: {what}", self.address)
    }

    fn dead_error(&self) -> Option<io::Error> {
        self.dead
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .as_ref()
            .map(|(k, m)| io::Error::new(*k, m.clone()))
    }

    /// Send one message as MAVLink 2 (signed if signing is on). Fails at once on a dead link.
    pub async fn send(&self, header: &MavHeader, msg: &MavMessage) -> io::Result<usize> {
        if let Some(e) = self.dead_error() {
            return Err(e);
        }
        let raw = super::encode_v2(header, &self.seq, self.signing.as_ref(), msg);
        let bytes = raw.raw_bytes();
        let mut tx = self.tx.lock().await;
        let Some(w) = tx.as_mut() else {
            return Err(self.die(&io::Error::from(io::ErrorKind::NotConnected), false));
        };
        match w.write_all(bytes).await {
            Ok(()) => Ok(bytes.len()),
            Err(e) => {
                *tx = None;
                Err(self.die(&e, false))
            }
        }
    }

    /// The next frame or rejection; `Err` when the link dies (named, see the module docs).
    pub async fn recv(&self) -> io::Result<Received> {
        let mut rx = self.rx.lock().await;
        let mut chunk = [0u8; READ_CHUNK];
        loop {
            if let Some(r) = rx.queue.pop_front() {
                return Ok(r);
            }
            if let Some(e) = self.dead_error() {
                return Err(e);
            }
            let RxState { reader, buf, queue } = &mut *rx;
            let Some(rd) = reader.as_mut() else {
                return Err(self.die(&io::Error::from(io::ErrorKind::NotConnected), true));
            };
            let n = match rd.read(&mut chunk).await {
                Ok(0) => {
                    *reader = None;
                    return Err(self.die(&io::Error::from(io::ErrorKind::UnexpectedEof), true));
                }
                Ok(n) => n,
                Err(e) if e.kind() == io::ErrorKind::Interrupted => continue,
                Err(e) => {
                    *reader = None;
                    // A pty or USB serial device that went away reads EIO: the port is gone.
                    let e = if e.raw_os_error() == Some(5) {
                        io::Error::from(io::ErrorKind::UnexpectedEof)
                    } else {
                        e
                    };
                    return Err(self.die(&e, true));
                }
            };
            buf.extend_from_slice(&chunk[..n]);
            let used = parse_stream(buf, self.signing.as_ref(), self.require_signed, |r| {
                queue.push_back(Received::of(r, None))
            });
            buf.drain(..used);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::link::parser::Rejection;
    use crate::link::parser::testutil::{frame, h, pos};
    use mavlink::MavlinkVersion;
    use tokio::io::AsyncWriteExt;

    async fn pair() -> (StreamLink, tokio::net::TcpStream) {
        let l = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
        let a = l.local_addr().unwrap();
        let name = format!("tcpout:{a}");
        let (link, peer) = tokio::join!(StreamLink::tcp_out(a, &name), async {
            l.accept().await.unwrap().0
        });
        (link.unwrap(), peer)
    }

    #[tokio::test]
    async fn frames_split_across_writes_come_out_whole_and_junk_is_counted() {
        let (link, mut peer) = pair().await;
        let mut bytes = frame(MavlinkVersion::V2, 1, &pos(1));
        bytes.extend(b"junk");
        bytes.extend(frame(MavlinkVersion::V1, 1, &pos(2)));
        for b in bytes.chunks(7) {
            peer.write_all(b).await.unwrap();
            peer.flush().await.unwrap();
        }
        let mut got = Vec::new();
        while got
            .iter()
            .filter(|r| matches!(r, Received::Message { .. }))
            .count()
            < 2
        {
            got.push(link.recv().await.unwrap());
        }
        let times: Vec<u32> = got
            .iter()
            .filter_map(|r| match r {
                Received::Message {
                    msg: MavMessage::LOCAL_POSITION_NED(p),
                    ..
                } => Some(p.time_boot_ms),
                _ => None,
            })
            .collect();
        assert_eq!(times, vec![1, 2]);
        assert!(
            got.iter()
                .any(|r| matches!(r, Received::Rejected(Rejection::Malformed)))
        );
        // What we send arrives as one MAVLink 2 frame.
        let n = link.send(&h(1), &pos(3)).await.unwrap();
        let mut buf = vec![0u8; n];
        tokio::io::AsyncReadExt::read_exact(&mut peer, &mut buf)
            .await
            .unwrap();
        assert_eq!(buf[0], 0xFD);
    }

    #[tokio::test]
    async fn a_closed_connection_is_named_at_once_and_sends_fail_after_it() {
        let (link, peer) = pair().await;
        let addr = link.address().to_string();
        drop(peer);
        let e = link.recv().await.unwrap_err();
        assert_eq!(e.kind(), io::ErrorKind::UnexpectedEof);
        assert_eq!(
            e.to_string(),
            format!("{addr}: the autopilot closed the connection")
        );
        assert_eq!(link.dead().as_deref(), Some(e.to_string().as_str()));
        let e2 = link.send(&h(1), &pos(1)).await.unwrap_err();
        assert_eq!(e2.to_string(), e.to_string());
    }

    #[tokio::test]
    async fn a_tcp_server_link_takes_the_next_client_after_reopen() {
        let l = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
        let a = l.local_addr().unwrap();
        drop(l);
        let server = tokio::spawn(async move { StreamLink::tcp_in(a, "tcpin").await });
        let mut c1 = loop {
            match tokio::net::TcpStream::connect(a).await {
                Ok(s) => break s,
                Err(_) => tokio::task::yield_now().await,
            }
        };
        let link = server.await.unwrap().unwrap();
        c1.write_all(&frame(MavlinkVersion::V2, 1, &pos(5)))
            .await
            .unwrap();
        assert!(matches!(
            link.recv().await.unwrap(),
            Received::Message { .. }
        ));
        drop(c1);
        assert!(link.recv().await.is_err());
        let (r, c2) = tokio::join!(link.reopen(), tokio::net::TcpStream::connect(a));
        r.unwrap();
        let mut c2 = c2.unwrap();
        assert!(link.dead().is_none());
        c2.write_all(&frame(MavlinkVersion::V2, 1, &pos(6)))
            .await
            .unwrap();
        assert!(matches!(
            link.recv().await.unwrap(),
            Received::Message { msg: MavMessage::LOCAL_POSITION_NED(p), .. } if p.time_boot_ms == 6
        ));
    }

    #[tokio::test]
    async fn a_serial_port_that_goes_away_is_named() {
        // A pseudo-terminal pair: the bridge opens the slave by its path; closing the master
        // is a device going away.
        let (master, slave) = tokio_serial::SerialStream::pair().expect("pty pair");
        let path = tokio_serial::SerialPort::name(&slave).expect("pty name");
        drop(slave);
        let address = format!("serial:{path}:57600");
        let link = StreamLink::serial(&path, 57600, &address).await.unwrap();
        let mut master = master;
        master
            .write_all(&frame(MavlinkVersion::V2, 1, &pos(9)))
            .await
            .unwrap();
        assert!(matches!(
            link.recv().await.unwrap(),
            Received::Message { .. }
        ));
        drop(master);
        let e = link.recv().await.unwrap_err();
        assert_eq!(
            e.to_string(),
            format!("{address}: the serial port closed (device unplugged?)")
        );
    }
}
