//! The UDP shell around [`Vehicle`]: one std thread owns a UDP socket and the vehicle, steps the
//! sim against the wall clock (× `speed`), sends telemetry to the configured peer and to every
//! client seen, answers requests to whoever sent them, and writes the truth log.
//!
//! Like PX4 SITL it binds 14580 and talks to 127.0.0.1:14540 from the start, so
//! `mavutil.mavlink_connection('udpin:0.0.0.0:14540')` and MAVSDK `udpin://0.0.0.0:14540`
//! find it. MAVLink 1 and 2 are accepted; everything is sent as MAVLink 2.

use crate::codec::{encode_v2, encode_v2_ack_with_command};
use crate::config::{FileConfig, SimConfig};
use crate::error::SimError;
use crate::signing::{Signer, SigningKey, SigningStats, Verifier};
use crate::vehicle::{Outgoing, Route, TruthLog, TruthRow, Vehicle};
use std::io;
use std::net::{SocketAddr, UdpSocket};
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// Maximum number of client addresses remembered for telemetry (oldest dropped first).
const MAX_CLIENTS: usize = 16;

/// How the server runs.
#[derive(Clone, Debug)]
pub struct ServerConfig {
    /// Local address to bind (PX4 SITL: 127.0.0.1:14580). Port 0 picks a free port.
    pub bind: SocketAddr,
    /// Where telemetry goes from the start (PX4 SITL: 127.0.0.1:14540).
    pub peer: SocketAddr,
    /// Sim-clock speed relative to the wall clock (1.0 = real time). Must be > 0.
    pub speed: f64,
    /// Truth-log CSV path (None = no log).
    pub log: Option<PathBuf>,
    /// Truth-log rows per second of sim time.
    pub log_rate_hz: f64,
    /// The simulated vehicle.
    pub sim: SimConfig,
}

impl Default for ServerConfig {
    fn default() -> Self {
        ServerConfig {
            bind: SocketAddr::from(([127, 0, 0, 1], 14580)),
            peer: SocketAddr::from(([127, 0, 0, 1], 14540)),
            speed: 1.0,
            log: None,
            log_rate_hz: 50.0,
            sim: SimConfig::default(),
        }
    }
}

impl From<&FileConfig> for ServerConfig {
    /// The server a config file describes.
    fn from(f: &FileConfig) -> Self {
        ServerConfig {
            bind: f.server.bind,
            peer: f.server.peer,
            speed: f.server.speed,
            log: f.server.log.clone(),
            log_rate_hz: f.server.log_rate_hz,
            sim: f.sim.clone(),
        }
    }
}

/// What happened during a run.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct SimStats {
    /// UDP datagrams received.
    pub rx_datagrams: u64,
    /// Valid MAVLink messages decoded.
    pub rx_messages: u64,
    /// Malformed frames (bad CRC, truncated, junk).
    pub rx_malformed: u64,
    /// Messages addressed to another system (ignored).
    pub rx_foreign: u64,
    /// Unknown or unhandled messages (ignored).
    pub rx_unknown: u64,
    /// Setpoints accepted.
    pub rx_setpoints: u64,
    /// Setpoints rejected.
    pub rx_invalid_setpoints: u64,
    /// COMMAND_ACKs sent.
    pub commands_acked: u64,
    /// Datagrams sent.
    pub tx_datagrams: u64,
    /// Send errors (e.g. nobody listening on the peer port).
    pub tx_errors: u64,
    /// Offboard-loss failsafes.
    pub failsafes: u64,
    /// Sim time at stop, s.
    pub sim_time_s: f64,
    /// Armed at stop.
    pub final_armed: bool,
    /// Landed at stop.
    pub final_landed: bool,
    /// Mode at stop (PX4 name).
    pub final_mode: String,
    /// Position at stop, m, ENU.
    pub final_position_enu: [f64; 3],
    /// Truth-log rows written.
    pub log_rows: u64,
    /// MAVLink 2 signing: what was accepted and dropped (all zero when signing is off).
    pub signing: SigningStats,
}

/// MAVLink 2 signing of the link ([`spawn_signed`]).
#[derive(Clone, Debug, Default)]
pub struct SigningSetup {
    /// Key: sign everything sent, verify signed input (bad signatures and replays dropped).
    pub key: Option<SigningKey>,
    /// Drop unsigned input too (`--require-signing`); needs a key.
    pub require: bool,
}

/// A running simulator. Dropping it stops it (and completes the truth log).
#[derive(Debug)]
pub struct SimHandle {
    addr: SocketAddr,
    stop: Arc<AtomicBool>,
    latest: Arc<Mutex<Option<TruthRow>>>,
    thread: Option<JoinHandle<Result<SimStats, SimError>>>,
}

impl SimHandle {
    /// The bound address (useful with port 0).
    pub fn local_addr(&self) -> SocketAddr {
        self.addr
    }

    /// The latest true state (updated every loop iteration).
    pub fn truth(&self) -> Option<TruthRow> {
        self.latest.lock().ok().and_then(|g| *g)
    }

    /// True once the sim thread has ended (it only ends by itself on an IO error).
    pub fn is_finished(&self) -> bool {
        self.thread.as_ref().is_none_or(|t| t.is_finished())
    }

    /// Stops the sim, completes the log, and returns the run's statistics.
    pub fn stop(mut self) -> Result<SimStats, SimError> {
        self.stop_inner()
    }

    fn stop_inner(&mut self) -> Result<SimStats, SimError> {
        self.stop.store(true, Ordering::SeqCst);
        let thread_error = |what: &str| SimError::Io {
            context: "adp-sim thread",
            source: io::Error::other(what.to_string()),
        };
        match self.thread.take() {
            Some(t) => t.join().map_err(|_| thread_error("panicked"))?,
            None => Err(thread_error("already stopped")),
        }
    }
}

impl Drop for SimHandle {
    fn drop(&mut self) {
        if self.thread.is_some() {
            let _ = self.stop_inner();
        }
    }
}

/// Binds the socket, opens the log, and starts the sim on its own thread. Returns once bound.
pub fn spawn(cfg: ServerConfig) -> Result<SimHandle, SimError> {
    spawn_signed(cfg, SigningSetup::default())
}

/// [`spawn`] with MAVLink 2 signing. Fails closed: `require` without a key is an error.
/// Everything is checked (config, log path, address) before the thread starts.
pub fn spawn_signed(cfg: ServerConfig, signing: SigningSetup) -> Result<SimHandle, SimError> {
    if signing.require && signing.key.is_none() {
        return Err(crate::signing::KeyError::Missing.into());
    }
    if !(cfg.speed.is_finite() && cfg.speed > 0.0) {
        return Err(SimError::invalid(
            "speed",
            format!("must be > 0, got {}", cfg.speed),
        ));
    }
    if !(cfg.log_rate_hz.is_finite() && cfg.log_rate_hz > 0.0) {
        return Err(SimError::invalid("log_rate_hz", "must be > 0"));
    }
    let vehicle = Vehicle::new(cfg.sim.clone())?;
    let bind_err = |source| SimError::Bind {
        addr: cfg.bind,
        source,
    };
    let sock = UdpSocket::bind(cfg.bind).map_err(bind_err)?;
    sock.set_nonblocking(true).map_err(bind_err)?;
    let addr = sock.local_addr().map_err(bind_err)?;
    let log = cfg.log.as_deref().map(TruthLog::create).transpose()?;
    let stop = Arc::new(AtomicBool::new(false));
    let latest = Arc::new(Mutex::new(None));
    let (s2, l2) = (stop.clone(), latest.clone());
    let thread = std::thread::Builder::new()
        .name("adp-sim".into())
        .spawn(move || run(sock, vehicle, cfg, signing, log, s2, l2))
        .map_err(|source| SimError::Io {
            context: "starting the adp-sim thread",
            source,
        })?;
    Ok(SimHandle {
        addr,
        stop,
        latest,
        thread: Some(thread),
    })
}

struct Link {
    sock: UdpSocket,
    peer: SocketAddr,
    clients: Vec<SocketAddr>,
    seq: u8,
    tx: u64,
    tx_err: u64,
    signer: Option<Signer>,
}

impl Link {
    fn send(&mut self, vehicle: &Vehicle, out: Vec<Outgoing>, from: Option<SocketAddr>) {
        for o in out {
            let mut h = vehicle.header();
            h.sequence = self.seq;
            self.seq = self.seq.wrapping_add(1);
            let bytes = match o.wire_command {
                Some(c) => encode_v2_ack_with_command(h, &o.msg, c),
                None => encode_v2(h, &o.msg),
            };
            let bytes = match &self.signer {
                Some(s) if !bytes.is_empty() => s.sign_frame(&bytes),
                _ => bytes,
            };
            if bytes.is_empty() {
                continue;
            }
            match (o.route, from) {
                (Route::Reply, Some(addr)) => self.send_to(&bytes, addr),
                _ => {
                    let peer = self.peer;
                    self.send_to(&bytes, peer);
                    for k in 0..self.clients.len() {
                        let c = self.clients[k];
                        if c != peer {
                            self.send_to(&bytes, c);
                        }
                    }
                }
            }
        }
    }

    fn send_to(&mut self, bytes: &[u8], addr: SocketAddr) {
        match self.sock.send_to(bytes, addr) {
            Ok(_) => self.tx += 1,
            Err(_) => self.tx_err += 1,
        }
    }

    fn remember(&mut self, addr: SocketAddr) {
        if !self.clients.contains(&addr) {
            if self.clients.len() >= MAX_CLIENTS {
                self.clients.remove(0);
            }
            self.clients.push(addr);
        }
    }
}

/// The server thread: serves until `stop`, then completes the log and reports the run.
fn run(
    sock: UdpSocket,
    vehicle: Vehicle,
    cfg: ServerConfig,
    signing: SigningSetup,
    log: Option<TruthLog>,
    stop: Arc<AtomicBool>,
    latest: Arc<Mutex<Option<TruthRow>>>,
) -> Result<SimStats, SimError> {
    let mut server = Server::new(sock, vehicle, &cfg, signing, log);
    server.serve(&stop, &latest)?;
    server.flush_log()?;
    Ok(server.stats())
}

/// Largest chunk of sim time stepped between two socket polls, s.
const MAX_CHUNK_S: f64 = 0.01;

/// Datagrams read from the socket per pass at most, so stepping the sim can't starve.
const MAX_DATAGRAMS_PER_PASS: usize = 256;

/// What the server thread owns: the vehicle, the link to its clients, the truth log and the
/// clocks that pace them.
struct Server {
    vehicle: Vehicle,
    link: Link,
    /// With a signing key: checks input before the vehicle sees it.
    verifier: Option<Verifier>,
    log: Option<TruthLog>,
    /// Sim seconds between truth-log rows.
    log_period: f64,
    /// Sim time of the next truth-log row.
    next_log: f64,
    rx_datagrams: u64,
    /// Sim-clock speed relative to the wall clock.
    speed: f64,
    /// Wall-clock time of the start (sim time 0).
    start: Instant,
    last_flush: Instant,
}

impl Server {
    /// The server for `vehicle` on `sock`, its clock starting now.
    fn new(
        sock: UdpSocket,
        vehicle: Vehicle,
        cfg: &ServerConfig,
        signing: SigningSetup,
        log: Option<TruthLog>,
    ) -> Self {
        let link = Link {
            sock,
            peer: cfg.peer,
            clients: Vec::new(),
            seq: 0,
            tx: 0,
            tx_err: 0,
            signer: signing.key.as_ref().map(|k| Signer::new(k, 0)),
        };
        let verifier = signing
            .key
            .map(|k| Verifier::new(k).allowing_unsigned(!signing.require));
        Server {
            vehicle,
            link,
            verifier,
            log,
            log_period: 1.0 / cfg.log_rate_hz,
            next_log: 0.0,
            rx_datagrams: 0,
            speed: cfg.speed,
            last_flush: Instant::now(),
            start: Instant::now(),
        }
    }

    /// Steps the sim against the wall clock and answers the socket until `stop`, publishing
    /// the truth to `latest` each pass. A truth-log write error ends it (after a flush, so the
    /// rows written are complete).
    fn serve(
        &mut self,
        stop: &AtomicBool,
        latest: &Mutex<Option<TruthRow>>,
    ) -> Result<(), SimError> {
        while !stop.load(Ordering::SeqCst) {
            let wall_target = self.wall_sim_time();
            let target = wall_target.min(self.vehicle.time() + MAX_CHUNK_S);
            if let Err(e) = self.step_until(target) {
                self.flush_log()?;
                return Err(e);
            }
            self.drain_socket();
            if let Ok(mut g) = latest.lock() {
                *g = Some(self.vehicle.truth());
            }
            self.flush_log_every_second()?;
            self.idle();
        }
        Ok(())
    }

    /// The sim time the wall clock says it is.
    fn wall_sim_time(&self) -> f64 {
        self.start.elapsed().as_secs_f64() * self.speed
    }

    /// Half the sim's step: a step is due once the clock is within it.
    fn half_dt(&self) -> f64 {
        0.5 * self.vehicle.quad().config().dt
    }

    /// Steps the sim to `target`, sending what it says and writing a log row whenever its time
    /// comes. Each pass either steps the sim or writes a row, so this terminates.
    fn step_until(&mut self, target: f64) -> Result<(), SimError> {
        let half_dt = self.half_dt();
        while self.vehicle.time() + half_dt <= target {
            let until = if self.log.is_some() {
                target.min(self.next_log)
            } else {
                target
            };
            let out = self.vehicle.tick(until);
            self.link.send(&self.vehicle, out, None);
            if let Some(w) = self.log.as_mut()
                && self.vehicle.time() + half_dt >= self.next_log
            {
                w.write(&self.vehicle.truth())?;
                self.next_log += self.log_period;
            }
        }
        Ok(())
    }

    /// Hands the datagrams waiting on the socket to the vehicle and sends its answers back.
    fn drain_socket(&mut self) {
        let mut buf = [0u8; 2048];
        for _ in 0..MAX_DATAGRAMS_PER_PASS {
            match self.link.sock.recv_from(&mut buf) {
                Ok((n, from)) => {
                    self.rx_datagrams += 1;
                    self.receive(&buf[..n], from);
                }
                Err(e) if e.kind() == io::ErrorKind::WouldBlock => break,
                Err(e) if e.kind() == io::ErrorKind::Interrupted => continue,
                // ICMP port-unreachable from an earlier send, etc.: transient for UDP.
                Err(_) => continue,
            }
        }
    }

    /// One datagram from `from`. With a key, only verified frames (and unsigned ones unless
    /// required) reach the vehicle, and only their senders get telemetry.
    fn receive(&mut self, datagram: &[u8], from: SocketAddr) {
        let verified;
        let data = match self.verifier.as_mut() {
            Some(v) => {
                verified = v.filter(datagram);
                if verified.is_empty() {
                    return;
                }
                &verified[..]
            }
            None => datagram,
        };
        self.link.remember(from);
        let out = self.vehicle.handle_datagram(self.vehicle.time(), data);
        self.link.send(&self.vehicle, out, Some(from));
    }

    /// Flushes the truth log once a (wall-clock) second, so a reader sees it grow.
    fn flush_log_every_second(&mut self) -> Result<(), SimError> {
        if self.last_flush.elapsed() >= Duration::from_secs(1) {
            self.flush_log()?;
            self.last_flush = Instant::now();
        }
        Ok(())
    }

    /// Writes out the truth log's buffered rows (nothing without a log).
    fn flush_log(&mut self) -> Result<(), SimError> {
        match self.log.as_mut() {
            Some(w) => w.flush(),
            None => Ok(()),
        }
    }

    /// Idles until the next sim step is due (it runs once the wall clock reaches
    /// time + dt/2), or returns at once when behind.
    fn idle(&self) {
        let due = self.vehicle.time() + self.half_dt() - self.wall_sim_time();
        if due > 0.0 {
            let wait = (due / self.speed).clamp(0.00005, 0.001);
            std::thread::sleep(Duration::from_secs_f64(wait));
        }
    }

    /// What happened during the run, and where the vehicle ended.
    fn stats(&self) -> SimStats {
        let st = self.vehicle.stats();
        let s = self.vehicle.quad().state();
        SimStats {
            rx_datagrams: self.rx_datagrams,
            rx_messages: st.rx_messages,
            rx_malformed: st.rx_malformed,
            rx_foreign: st.rx_foreign,
            rx_unknown: st.rx_unknown,
            rx_setpoints: st.rx_setpoints,
            rx_invalid_setpoints: st.rx_invalid_setpoints,
            commands_acked: st.commands_acked,
            tx_datagrams: self.link.tx,
            tx_errors: self.link.tx_err,
            failsafes: st.failsafes,
            sim_time_s: self.vehicle.time(),
            final_armed: self.vehicle.armed(),
            final_landed: s.landed,
            final_mode: self.vehicle.mode().name().to_string(),
            final_position_enu: [s.p.x, s.p.y, s.p.z],
            log_rows: self.log.as_ref().map_or(0, TruthLog::rows),
            signing: self
                .verifier
                .as_ref()
                .map(|v| v.stats().clone())
                .unwrap_or_default(),
        }
    }
}
