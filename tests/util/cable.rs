//! A cable that can be pulled out: a TCP server for the bridge (`tcpout:127.0.0.1:PORT`, as a
//! serial port or ArduPilot SITL's SERIAL0 looks to it) wired to a fake vehicle on UDP. Pulled
//! out ([`Cable::unplug`]), the bridge's connection is closed (its read fails, as an unplugged
//! USB adapter's does) and whatever either side sends is lost; plugged back in, the next
//! connection is served. The vehicle flies on meanwhile.

use std::net::SocketAddr;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::{TcpListener, TcpStream, UdpSocket};
use tokio::sync::mpsc;

/// What the cable carried.
#[derive(Clone, Debug, Default)]
pub struct CableLog {
    /// Connections served (the first one and every reconnection).
    pub connections: u32,
    /// Times it was pulled out.
    pub unplugs: u32,
    /// Frames lost while it was out (both ways).
    pub lost_frames: u64,
}

/// The running cable; dropping it stops it.
pub struct Cable {
    /// The bridge's TCP port.
    pub port: u16,
    /// The UDP port the fake vehicle sends to ([`super::fake::Fake::start`]'s `bridge_port`).
    pub vehicle_port: u16,
    pub log: Arc<Mutex<CableLog>>,
    unplug: mpsc::UnboundedSender<Duration>,
    task: tokio::task::JoinHandle<()>,
}

impl Drop for Cable {
    fn drop(&mut self) {
        self.task.abort();
    }
}

/// Whole MAVLink frames (v1 or v2, signed or not) off the front of `buf`; a partial frame
/// stays for the next read (the vehicle's UDP side takes one frame per datagram).
fn frames(buf: &mut Vec<u8>) -> Vec<Vec<u8>> {
    let mut out = Vec::new();
    loop {
        let Some(start) = buf.iter().position(|&b| b == 0xFD || b == 0xFE) else {
            buf.clear();
            return out;
        };
        buf.drain(..start);
        if buf.len() < 3 {
            return out;
        }
        let len = buf[1] as usize;
        let n = if buf[0] == 0xFE {
            8 + len
        } else {
            12 + len + if buf[2] & 1 != 0 { 13 } else { 0 }
        };
        if buf.len() < n {
            return out;
        }
        out.push(buf.drain(..n).collect());
    }
}

impl Cable {
    /// Bind both ends on 127.0.0.1 (free ports) and serve.
    pub async fn start() -> Cable {
        let listener = TcpListener::bind("127.0.0.1:0")
            .await
            .expect("cable TCP end");
        let udp = UdpSocket::bind("127.0.0.1:0").await.expect("cable UDP end");
        let (port, vehicle_port) = (
            listener.local_addr().unwrap().port(),
            udp.local_addr().unwrap().port(),
        );
        let log = Arc::new(Mutex::new(CableLog::default()));
        let (unplug, rx) = mpsc::unbounded_channel();
        let task = tokio::spawn(serve(listener, port, udp, rx, log.clone()));
        Cable {
            port,
            vehicle_port,
            log,
            unplug,
            task,
        }
    }

    /// Pull it out for `out`, then plug it back in.
    pub fn unplug(&self, out: Duration) {
        self.unplug.send(out).ok();
    }
}

async fn serve(
    mut listener: TcpListener,
    port: u16,
    udp: UdpSocket,
    mut unplug: mpsc::UnboundedReceiver<Duration>,
    log: Arc<Mutex<CableLog>>,
) {
    let mut vehicle: Option<SocketAddr> = None;
    let mut dgram = vec![0u8; 4096];
    loop {
        // Plugged in, waiting for the bridge: the vehicle's frames go nowhere.
        let mut stream: TcpStream = loop {
            tokio::select! {
                a = listener.accept() => break a.expect("cable accept").0,
                r = udp.recv_from(&mut dgram) => if let Ok((_, from)) = r { vehicle = Some(from) },
            }
        };
        stream.set_nodelay(true).ok();
        log.lock().unwrap().connections += 1;
        let mut pending = Vec::new();
        let mut chunk = vec![0u8; 4096];
        let out = loop {
            tokio::select! {
                r = udp.recv_from(&mut dgram) => if let Ok((n, from)) = r {
                    vehicle = Some(from);
                    if stream.write_all(&dgram[..n]).await.is_err() { break None; }
                },
                r = stream.read(&mut chunk) => match r {
                    Ok(0) | Err(_) => break None, // the bridge closed it
                    Ok(n) => {
                        pending.extend_from_slice(&chunk[..n]);
                        for f in frames(&mut pending) {
                            if let Some(v) = vehicle { udp.send_to(&f, v).await.ok(); }
                        }
                    }
                },
                d = unplug.recv() => break d,
            }
        };
        drop(stream);
        let Some(out) = out else { continue };
        log.lock().unwrap().unplugs += 1;
        // Out: no port to open (the listener is gone: a connection is refused, as opening an
        // unplugged adapter's device fails); what the vehicle sends is lost.
        drop(listener);
        let back = tokio::time::Instant::now() + out;
        loop {
            tokio::select! {
                r = udp.recv_from(&mut dgram) => if r.is_ok() { log.lock().unwrap().lost_frames += 1 },
                () = tokio::time::sleep_until(back) => break,
            }
        }
        listener = TcpListener::bind(("127.0.0.1", port))
            .await
            .expect("cable TCP end, plugged back in");
    }
}
