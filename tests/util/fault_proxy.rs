//! A UDP fault proxy for loopback tests: sits between the bridge and the sim and, in each
//! direction, drops (seeded loss %), delays (fixed + uniform jitter, in order or not),
//! duplicates and reorders datagrams, and blacks the link out on demand. Everything it does
//! is counted, and every datagram is logged (arrival time, message ids, fate) so a test can
//! check what crossed the link and when.
//!
//! Topology (all 127.0.0.1, free ports):
//! ```text
//! bridge (udpin B) <-> [bridge_side socket]  proxy  [sim_side socket] <-> sim (bind S, peer = sim_side)
//! ```
//! The bridge answers whoever sent to it last (rust-mavlink `udpin`), i.e. `bridge_side`.
//! The sim is given `sim_side_addr()` as its peer; [`FaultProxy::set_sim`] retargets the proxy
//! (sim restarted on a new port) and datagrams from any other sim address are dropped.

#![allow(dead_code)] // each test binary uses a different part

use std::collections::BinaryHeap;
use std::net::{SocketAddr, UdpSocket};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// A direction through the proxy.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Dir {
    /// Sim → bridge (telemetry, ACKs).
    ToBridge,
    /// Bridge → sim (setpoints, commands, heartbeats).
    ToSim,
}

/// Faults for one direction. Probabilities are per datagram, in `0..=1`.
#[derive(Clone, Copy, Debug, Default)]
pub struct Faults {
    /// Drop probability.
    pub loss: f64,
    /// Fixed one-way delay (wall).
    pub delay: Duration,
    /// Uniform jitter added to `delay`: `delay ± jitter` (wall).
    pub jitter: Duration,
    /// Keep FIFO order under jitter (a radio link) instead of letting datagrams overtake.
    pub in_order: bool,
    /// Probability of sending a datagram twice.
    pub duplicate: f64,
    /// Probability of holding a datagram back by `reorder_by` so later ones overtake it.
    pub reorder: f64,
    /// How long a reordered datagram is held back (wall).
    pub reorder_by: Duration,
}

/// What happened to one datagram.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Fate {
    /// Forwarded (possibly delayed / duplicated / reordered).
    Forwarded,
    /// Dropped by the loss model.
    Lost,
    /// Dropped by a blackout.
    Blackout,
    /// From an address that is not the current peer (old sim after a restart).
    Foreign,
}

/// One logged datagram.
#[derive(Clone, Debug)]
pub struct Event {
    /// Arrival at the proxy.
    pub at: Instant,
    /// Direction.
    pub dir: Dir,
    /// MAVLink message ids in it (v1/v2 frames, CRC not checked).
    pub msg_ids: Vec<u32>,
    /// What the proxy did.
    pub fate: Fate,
    /// The raw bytes (kept only for bridge → sim, for replay tests).
    pub bytes: Option<Vec<u8>>,
    /// The delay the proxy gave it (its first copy; jitter and FIFO order included).
    pub delay: Option<Duration>,
}

/// Counters for one direction.
#[derive(Debug, Default)]
pub struct Counters {
    /// Datagrams received.
    pub received: AtomicU64,
    /// Datagrams sent on (duplicates included).
    pub sent: AtomicU64,
    /// Lost (loss model).
    pub lost: AtomicU64,
    /// Dropped by blackout.
    pub blackout: AtomicU64,
    /// Extra copies sent.
    pub duplicated: AtomicU64,
    /// Held back so that later datagrams overtook them.
    pub reordered: AtomicU64,
    /// From an unexpected source.
    pub foreign: AtomicU64,
}

impl Counters {
    /// Plain snapshot `(received, sent, lost, blackout, duplicated, reordered, foreign)`.
    pub fn snapshot(&self) -> [u64; 7] {
        [
            self.received.load(Ordering::Relaxed),
            self.sent.load(Ordering::Relaxed),
            self.lost.load(Ordering::Relaxed),
            self.blackout.load(Ordering::Relaxed),
            self.duplicated.load(Ordering::Relaxed),
            self.reordered.load(Ordering::Relaxed),
            self.foreign.load(Ordering::Relaxed),
        ]
    }
}

/// Deterministic small PRNG (splitmix64): seeded faults without extra dependencies.
#[derive(Clone, Debug)]
pub struct Rng(u64);

impl Rng {
    /// Seeded.
    pub fn new(seed: u64) -> Self {
        Rng(seed ^ 0x9E37_79B9_7F4A_7C15)
    }
    /// Next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    /// Uniform in `[0, 1)`.
    pub fn unit(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }
    /// True with probability `p`.
    pub fn chance(&mut self, p: f64) -> bool {
        p > 0.0 && self.unit() < p
    }
}

struct Shared {
    stop: AtomicBool,
    faults: Mutex<[Faults; 2]>,
    blackout: [AtomicBool; 2],
    counters: [Counters; 2],
    bridge: Mutex<Option<SocketAddr>>,
    sim: Mutex<SocketAddr>,
    log: Mutex<Vec<Event>>,
}

fn idx(d: Dir) -> usize {
    match d {
        Dir::ToBridge => 0,
        Dir::ToSim => 1,
    }
}

/// The running proxy. Dropping it stops its threads.
pub struct FaultProxy {
    shared: Arc<Shared>,
    bridge_side: SocketAddr,
    sim_side: SocketAddr,
    to_bridge: Arc<UdpSocket>,
    injected: AtomicU64,
    threads: Vec<JoinHandle<()>>,
}

/// Message ids of every MAVLink frame in a datagram (framing only; CRC not checked).
pub fn msg_ids(buf: &[u8]) -> Vec<u32> {
    let mut ids = Vec::new();
    let mut i = 0;
    while i + 8 <= buf.len() {
        match buf[i] {
            0xFE => {
                let len = buf[i + 1] as usize;
                ids.push(u32::from(buf[i + 5]));
                i += 8 + len;
            }
            0xFD if i + 12 <= buf.len() => {
                let len = buf[i + 1] as usize;
                let sig = if buf[i + 2] & 1 != 0 { 13 } else { 0 };
                ids.push(u32::from_le_bytes([buf[i + 7], buf[i + 8], buf[i + 9], 0]));
                i += 12 + len + sig;
            }
            _ => i += 1,
        }
    }
    ids
}

#[derive(PartialEq, Eq)]
struct Due {
    at: Instant,
    seq: u64,
    bytes: Vec<u8>,
}

impl Ord for Due {
    fn cmp(&self, o: &Self) -> std::cmp::Ordering {
        // min-heap on (at, seq)
        (o.at, o.seq).cmp(&(self.at, self.seq))
    }
}
impl PartialOrd for Due {
    fn partial_cmp(&self, o: &Self) -> Option<std::cmp::Ordering> {
        Some(self.cmp(o))
    }
}

impl FaultProxy {
    /// Bind both sides on 127.0.0.1 (free ports). `bridge` is the bridge's udpin address;
    /// the sim address is set with [`FaultProxy::set_sim`] once the sim is bound (its peer
    /// must be [`FaultProxy::sim_side_addr`]). `seed` seeds both directions.
    pub fn start(bridge: SocketAddr, seed: u64) -> std::io::Result<FaultProxy> {
        let a = UdpSocket::bind("127.0.0.1:0")?;
        let b = UdpSocket::bind("127.0.0.1:0")?;
        for s in [&a, &b] {
            s.set_read_timeout(Some(Duration::from_millis(1)))?;
        }
        let bridge_side = a.local_addr()?;
        let sim_side = b.local_addr()?;
        let shared = Arc::new(Shared {
            stop: AtomicBool::new(false),
            faults: Mutex::new([Faults::default(); 2]),
            blackout: [AtomicBool::new(false), AtomicBool::new(false)],
            counters: [Counters::default(), Counters::default()],
            bridge: Mutex::new(Some(bridge)),
            sim: Mutex::new(SocketAddr::from(([127, 0, 0, 1], 9))),
            log: Mutex::new(Vec::new()),
        });
        let (a, b) = (Arc::new(a), Arc::new(b));
        let mut threads = Vec::new();
        // sim → bridge: receive on sim_side, send from bridge_side.
        {
            let (sh, rx, tx) = (shared.clone(), b.clone(), a.clone());
            threads.push(std::thread::spawn(move || {
                pump(&sh, Dir::ToBridge, &rx, &tx, Rng::new(seed))
            }));
        }
        let to_bridge = a.clone();
        {
            let (sh, rx, tx) = (shared.clone(), a, b);
            threads.push(std::thread::spawn(move || {
                pump(&sh, Dir::ToSim, &rx, &tx, Rng::new(seed.wrapping_add(1)))
            }));
        }
        Ok(FaultProxy {
            shared,
            bridge_side,
            sim_side,
            to_bridge,
            injected: AtomicU64::new(0),
            threads,
        })
    }

    /// The address the sim must send to (its `peer`).
    pub fn sim_side_addr(&self) -> SocketAddr {
        self.sim_side
    }

    /// The address the bridge sees traffic coming from.
    pub fn bridge_side_addr(&self) -> SocketAddr {
        self.bridge_side
    }

    /// Point the proxy at the (new) sim.
    pub fn set_sim(&self, sim: SocketAddr) {
        *self.shared.sim.lock().unwrap() = sim;
    }

    /// Send `bytes` to the bridge from the proxy's bridge-side socket, i.e. from the same
    /// address as the sim's traffic (other systems behind the same router or radio).
    pub fn inject(&self, bytes: &[u8]) -> bool {
        let ok = self.to_bridge.send_to(bytes, self.shared_bridge()).is_ok();
        if ok {
            self.injected.fetch_add(1, Ordering::Relaxed);
        }
        ok
    }

    /// A `'static` handle that injects like [`FaultProxy::inject`] (for other threads).
    pub fn injector(&self) -> Injector {
        Injector {
            sock: self.to_bridge.clone(),
            to: self.shared_bridge(),
        }
    }

    /// Datagrams injected so far.
    pub fn injected(&self) -> u64 {
        self.injected.load(Ordering::Relaxed)
    }

    fn shared_bridge(&self) -> SocketAddr {
        self.shared.bridge.lock().unwrap().expect("bridge address")
    }

    /// Set the faults of one direction.
    pub fn set_faults(&self, dir: Dir, f: Faults) {
        self.shared.faults.lock().unwrap()[idx(dir)] = f;
    }

    /// Same faults both ways.
    pub fn set_faults_both(&self, f: Faults) {
        *self.shared.faults.lock().unwrap() = [f, f];
    }

    /// Start (`true`) or end a blackout of one direction.
    pub fn blackout(&self, dir: Dir, on: bool) {
        self.shared.blackout[idx(dir)].store(on, Ordering::SeqCst);
    }

    /// Blackout both directions.
    pub fn blackout_both(&self, on: bool) {
        self.blackout(Dir::ToBridge, on);
        self.blackout(Dir::ToSim, on);
    }

    /// Counters of one direction.
    pub fn counters(&self, dir: Dir) -> [u64; 7] {
        self.shared.counters[idx(dir)].snapshot()
    }

    /// Median delay (wall) the proxy gave the datagrams it forwarded in direction `dir`.
    pub fn median_delay(&self, dir: Dir) -> Option<Duration> {
        let mut d: Vec<Duration> = self
            .shared
            .log
            .lock()
            .unwrap()
            .iter()
            .filter(|e| e.dir == dir)
            .filter_map(|e| e.delay)
            .collect();
        d.sort();
        d.get(d.len() / 2).copied()
    }

    /// A copy of the datagram log.
    pub fn events(&self) -> Vec<Event> {
        self.shared.log.lock().unwrap().clone()
    }

    /// Human-readable counters.
    pub fn report(&self) -> String {
        let f = |d| {
            let [r, s, l, b, du, re, fo] = self.counters(d);
            format!(
                "received {r}, sent {s}, lost {l}, blackout {b}, duplicated {du}, reordered {re}, foreign {fo}"
            )
        };
        format!(
            "proxy sim→bridge: {}; bridge→sim: {}",
            f(Dir::ToBridge),
            f(Dir::ToSim)
        )
    }
}

/// See [`FaultProxy::injector`].
#[derive(Clone, Debug)]
pub struct Injector {
    sock: Arc<UdpSocket>,
    to: SocketAddr,
}

impl Injector {
    /// Send `bytes` to the bridge from the proxy's bridge-side address.
    pub fn inject(&self, bytes: &[u8]) -> bool {
        self.sock.send_to(bytes, self.to).is_ok()
    }
}

impl Drop for FaultProxy {
    fn drop(&mut self) {
        self.shared.stop.store(true, Ordering::SeqCst);
        for t in self.threads.drain(..) {
            t.join().ok();
        }
    }
}

fn pump(sh: &Shared, dir: Dir, rx: &UdpSocket, tx: &UdpSocket, mut rng: Rng) {
    let c = &sh.counters[idx(dir)];
    let mut heap: BinaryHeap<Due> = BinaryHeap::new();
    let mut seq = 0u64;
    let mut last_due = Instant::now();
    let mut applied: Option<Duration> = None;
    let mut buf = vec![0u8; 65536];
    while !sh.stop.load(Ordering::SeqCst) {
        // Send what is due.
        let now = Instant::now();
        while heap.peek().is_some_and(|d| d.at <= now) {
            let d = heap.pop().expect("peeked");
            let to = match dir {
                Dir::ToBridge => *sh.bridge.lock().unwrap(),
                Dir::ToSim => Some(*sh.sim.lock().unwrap()),
            };
            if let Some(to) = to
                && tx.send_to(&d.bytes, to).is_ok()
            {
                c.sent.fetch_add(1, Ordering::Relaxed);
            }
        }
        let (n, from) = match rx.recv_from(&mut buf) {
            Ok(v) => v,
            Err(_) => continue, // timeout (1 ms) or ICMP noise
        };
        let bytes = buf[..n].to_vec();
        let now = Instant::now();
        c.received.fetch_add(1, Ordering::Relaxed);
        let fate = if dir == Dir::ToBridge && from != *sh.sim.lock().unwrap() {
            c.foreign.fetch_add(1, Ordering::Relaxed);
            Fate::Foreign
        } else if sh.blackout[idx(dir)].load(Ordering::SeqCst) {
            c.blackout.fetch_add(1, Ordering::Relaxed);
            Fate::Blackout
        } else {
            let f = sh.faults.lock().unwrap()[idx(dir)];
            applied = None;
            if rng.chance(f.loss) {
                c.lost.fetch_add(1, Ordering::Relaxed);
                Fate::Lost
            } else {
                let copies = if rng.chance(f.duplicate) {
                    c.duplicated.fetch_add(1, Ordering::Relaxed);
                    2
                } else {
                    1
                };
                for _ in 0..copies {
                    let jitter = f.jitter.as_secs_f64() * (2.0 * rng.unit() - 1.0);
                    let d = (f.delay.as_secs_f64() + jitter).max(0.0);
                    let mut at = now + Duration::from_secs_f64(d);
                    if f.in_order && at < last_due {
                        at = last_due;
                    }
                    last_due = last_due.max(at);
                    applied.get_or_insert(at - now);
                    // Reorder: this one is held back (outside the FIFO), later ones overtake.
                    if rng.chance(f.reorder) {
                        c.reordered.fetch_add(1, Ordering::Relaxed);
                        at += f.reorder_by;
                    }
                    seq += 1;
                    heap.push(Due {
                        at,
                        seq,
                        bytes: bytes.clone(),
                    });
                }
                Fate::Forwarded
            }
        };
        sh.log.lock().unwrap().push(Event {
            at: now,
            dir,
            msg_ids: msg_ids(&bytes),
            fate,
            bytes: (dir == Dir::ToSim).then_some(bytes),
            delay: if fate == Fate::Forwarded {
                applied
            } else {
                None
            },
        });
    }
}
