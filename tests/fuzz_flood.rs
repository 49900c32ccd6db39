//! Flood while flying: 50 000 messages/s of junk (random bytes, bad CRCs, truncated and
//! oversized frames, unknown ids and flags) and of valid traffic from foreign systems and
//! components (every message id, random fields), injected on the link next to the sim's
//! telemetry (same source address, as behind a MAVLink router or a shared radio). The control
//! loop must keep its rate and the tracking must hold.
//!
//! Also: a rogue sender on *another* address aiming at the bridge's UDP port.

use crate::util::rig as support;

use std::io::BufRead;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::{Duration, Instant};

use crate::util::fault_proxy::{Dir, Injector, Rng};
use crate::util::junk::{self, KINDS, Kind, Spec};
use adp_bridge::app::EndAction;
use support::{Rig, bridge_config, demo_sim, fly_with, ids, init_tracing, wall};

const SPEED: f64 = 4.0;
const PAPER_S: f64 = 10.0;
/// Messages per second injected (wall clock).
const RATE: u64 = 50_000;
/// Frames per datagram.
const PER_DATAGRAM: usize = 10;
/// Flood length (wall), bounded. It must end before the flight's last control step, so that the
/// flight log's last row has seen every injected frame: from `z > 1 m` in the climb the flight
/// has ≈ 18 vehicle s (climb 8 s, track `PAPER_S`, end hover 3 s) ≈ 4.5 s wall left at `SPEED`
/// (more on a loaded machine, where the sim runs slower than the wall clock); 3 s leaves ≥ 1 s.
const FLOOD: Duration = Duration::from_secs(3);

/// A pool of junk datagrams: never a valid frame from the autopilot (1, 1).
fn pool(seed: u64, n: usize) -> Vec<Vec<u8>> {
    let mut rng = Rng::new(seed);
    (0..n)
        .map(|_| {
            let mut d = Vec::new();
            for _ in 0..PER_DATAGRAM {
                let kind = KINDS[(rng.next_u64() % KINDS.len() as u64) as usize];
                let foreign = rng.chance(0.5);
                let (sysid, compid) = if foreign {
                    (2 + (rng.next_u64() % 254) as u8, rng.next_u64() as u8)
                } else if kind == Kind::Valid {
                    // The target system but another component (camera, gimbal, GCS bridge).
                    (1, 2 + (rng.next_u64() % 250) as u8)
                } else {
                    (1, 1)
                };
                let len = (rng.next_u64() % 120) as usize;
                let s = Spec {
                    v2: rng.chance(0.7),
                    sysid,
                    compid,
                    id_index: rng.next_u64() as usize,
                    payload: (0..len).map(|_| rng.next_u64() as u8).collect(),
                    kind,
                    cut: rng.next_u64() as usize,
                };
                d.extend(s.bytes());
            }
            d
        })
        .collect()
}

/// Inject `RATE` msg/s from a std thread until `stop` or `FLOOD` elapses. Returns messages sent.
fn flood(proxy: &Injector, stop: &AtomicBool, sent: &AtomicU64) {
    let pool = pool(42, 4000);
    let per_tick = (RATE / 100) as usize / PER_DATAGRAM; // datagrams per 10 ms
    let start = Instant::now();
    let mut k = 0usize;
    let mut tick = 0u32;
    while !stop.load(Ordering::Relaxed) && start.elapsed() < FLOOD {
        for _ in 0..per_tick {
            if proxy.inject(&pool[k % pool.len()]) {
                sent.fetch_add(PER_DATAGRAM as u64, Ordering::Relaxed);
            }
            k += 1;
        }
        tick += 1;
        // Pace to the rate (a rate limiter, not synchronisation).
        let next = start + Duration::from_millis(10) * tick;
        if let Some(d) = next.checked_duration_since(Instant::now()) {
            std::thread::sleep(d);
        }
    }
}

struct Flight {
    rms: f64,
    max_err: f64,
    failsafes: u64,
    /// Setpoints per vehicle second while the flood ran (or over the same window).
    sp_rate: f64,
    injected: u64,
    /// The flight log's last row.
    last: LastRow,
    /// Vehicle time (ms) when the flood (or the clean flight's same window) ended.
    flood_end_ms: u32,
    /// The bridge's link counters at the end.
    link: adp_bridge::app::state::LinkCounts,
}

/// The flight log's last row: its vehicle time (ms) and its `rx_msgs`, `rx_errors` counters.
fn last_log_counters(path: &std::path::Path) -> LastRow {
    let Ok(f) = std::fs::File::open(path) else {
        return LastRow::default();
    };
    let mut lines = std::io::BufReader::new(f).lines().map_while(Result::ok);
    let Some(header) = lines.next() else {
        return LastRow::default();
    };
    let cols: Vec<&str> = header.split(',').collect();
    let col = |name: &str| cols.iter().position(|c| *c == name);
    let (i_ms, i_msg, i_err) = (col("vehicle_time_ms"), col("rx_msgs"), col("rx_errors"));
    let Some(last) = lines.last() else {
        return LastRow::default();
    };
    let v: Vec<&str> = last.split(',').collect();
    let get = |i: Option<usize>| i.and_then(|i| v.get(i)).and_then(|s| s.parse().ok());
    LastRow {
        vehicle_ms: get(i_ms),
        rx_msgs: get(i_msg),
        rx_errors: get(i_err),
    }
}

#[derive(Clone, Copy, Debug, Default)]
struct LastRow {
    vehicle_ms: Option<u64>,
    rx_msgs: Option<u64>,
    rx_errors: Option<u64>,
}

async fn fly(with_flood: bool) -> Flight {
    init_tracing();
    // The flood keeps a core busy: that flight flies alone, the clean one beside another.
    let _slot = if with_flood {
        support::flight_alone_slot().await
    } else {
        support::flight_slot().await
    };
    let mut rig = Rig::start(SPEED, 11, demo_sim());
    let mut cfg = bridge_config("paper", PAPER_S, EndAction::Hold, SPEED);
    // See tests/faults_link.rs RIG_STALE_MS: the rig, not the link, must not trip it.
    cfg.link.stale_telemetry_ms = 500.0;
    static RUN: AtomicU64 = AtomicU64::new(0);
    let log = std::env::temp_dir().join(format!(
        "adp-flood-{}-{}.csv",
        std::process::id(),
        RUN.fetch_add(1, Ordering::Relaxed)
    ));
    cfg.log = Some(log.clone());
    let conn = rig.connect().await;
    let stop = Arc::new(AtomicBool::new(false));
    let sent = Arc::new(AtomicU64::new(0));
    let window = std::sync::Mutex::new(None);
    let r = fly_with(cfg, conn, Duration::from_secs(60), async {
        rig.wait_truth(Duration::from_secs(30), |t| {
            t.armed && t.mode.name() == "OFFBOARD" && t.p.z > 1.0
        })
        .await
        .expect("never reached offboard flight");
        let t0 = Instant::now();
        let v0 = rig.truth().expect("truth").time_boot_ms;
        if with_flood {
            let (s, n, inj) = (stop.clone(), sent.clone(), rig.proxy.injector());
            tokio::task::spawn_blocking(move || flood(&inj, &s, &n))
                .await
                .expect("flood thread");
        } else {
            tokio::time::sleep(FLOOD).await;
        }
        let v1 = rig.truth().expect("truth").time_boot_ms;
        *window.lock().unwrap() = Some((t0, Instant::now(), v1, f64::from(v1 - v0) / 1000.0));
    })
    .await;
    stop.store(true, Ordering::Relaxed);
    let sim = rig.stop_sim();
    let (t0, t1, flood_end_ms, vehicle_s) = window.lock().unwrap().expect("window");
    let sp = rig
        .proxy
        .events()
        .iter()
        .filter(|e| {
            e.dir == Dir::ToSim
                && e.at >= t0
                && e.at <= t1
                && e.msg_ids.contains(&ids::SET_ATTITUDE_TARGET)
        })
        .count();
    let s = r.unwrap_or_else(|e| panic!("flight failed: {e:#}; {}", rig.proxy.report()));
    let last = last_log_counters(&log);
    std::fs::remove_file(&log).ok();
    Flight {
        rms: s.metrics.rms(),
        max_err: s.metrics.max_err,
        failsafes: sim.failsafes,
        sp_rate: sp as f64 / vehicle_s,
        injected: sent.load(Ordering::Relaxed),
        last,
        flood_end_ms,
        link: s.link,
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn flood_50k_msgs_per_s_while_flying() {
    let rss0 = adp_bridge::app::summary::peak_rss_kb();
    let clean = fly(false).await;
    let rss_clean = adp_bridge::app::summary::peak_rss_kb();
    let f = fly(true).await;
    let rss1 = adp_bridge::app::summary::peak_rss_kb();
    let rate = f.injected as f64 / FLOOD.as_secs_f64();
    let d = adp_bridge::app::state::LinkCounts {
        rx_errors: f.link.rx_errors - clean.link.rx_errors,
        rx_unknown: f.link.rx_unknown - clean.link.rx_unknown,
        rx_ignored: f.link.rx_ignored - clean.link.rx_ignored,
        ..Default::default()
    };
    let accounted = d.rx_errors + d.rx_unknown + d.rx_ignored;
    println!(
        "clean: RMS {:.3} m, setpoints {:.1}/s (vehicle); flood: {} messages injected \
         ({rate:.0}/s wall, {} datagrams of {PER_DATAGRAM}), RMS {:.3} m ({:.2}× clean), max \
         {:.3} m, setpoints {:.1}/s, failsafes {}; bridge counted (flood − clean flight): \
         {} malformed, {} unknown id, {} foreign system/component = {accounted} for {} \
         injected frames; log's last row: rx_msgs {:?}, rx_errors {:?}; peak RSS (VmHWM) {:?} → {:?} \
         (after the clean flight) → {:?} kB (a panicking test in the same process inflates \
         this: backtrace symbolisation)",
        clean.rms,
        clean.sp_rate,
        f.injected,
        f.injected / PER_DATAGRAM as u64,
        f.rms,
        f.rms / clean.rms,
        f.max_err,
        f.sp_rate,
        f.failsafes,
        d.rx_errors,
        d.rx_unknown,
        d.rx_ignored,
        f.injected,
        f.last.rx_msgs,
        f.last.rx_errors,
        rss0,
        rss_clean,
        rss1
    );
    assert!(rate > 0.8 * RATE as f64, "flood too slow: {rate:.0}/s");
    assert_eq!(f.failsafes, 0);
    assert!(
        f.sp_rate >= 0.9 * clean.sp_rate,
        "control rate dropped: {:.1}/s vs {:.1}/s",
        f.sp_rate,
        clean.sp_rate
    );
    assert!(
        f.rms <= 1.5 * clean.rms,
        "tracking degraded: {:.3} vs {:.3} m",
        f.rms,
        clean.rms
    );
    // Every rejection is counted: each injected frame ends in one counter (a junk frame right
    // after another junk frame merges into one malformed run; junk bytes that look like a
    // start byte split one), and the flight log carries the counters.
    assert!(
        d.rx_errors > 0 && d.rx_unknown > 0 && d.rx_ignored > 0,
        "{d:?}"
    );
    let share = accounted as f64 / f.injected as f64;
    assert!(
        (0.8..=1.5).contains(&share),
        "{accounted} counted for {} injected",
        f.injected
    );
    // The flight log carries the counters: its last row, written after the flood ended,
    // has counted every malformed and unknown frame of the flood (malformed + unknown are the
    // log's `rx_errors`), and no more than the bridge counted by the end of the run.
    let last_ms = f.last.vehicle_ms.expect("the flight log has rows");
    assert!(
        last_ms > u64::from(f.flood_end_ms),
        "the flight's last step (vehicle {last_ms} ms) came before the flood ended \
         (vehicle {} ms): FLOOD is too long for the flight",
        f.flood_end_ms
    );
    let logged = f.last.rx_errors.expect("rx_errors column");
    assert!(
        logged >= d.rx_errors + d.rx_unknown && logged <= f.link.errors(),
        "log's last rx_errors {logged}: flood's malformed + unknown {}, final {}",
        d.rx_errors + d.rx_unknown,
        f.link.errors()
    );
}

/// Another host sends one datagram of junk every millisecond (wall) to the bridge's own port.
/// rust-mavlink's `udpin` would reply to it (it replies to the last sender) and the vehicle
/// would fall into its offboard-loss failsafe; the bridge's own UDP link is pinned to the
/// autopilot's address (src/link/udp.rs) and counts the rogue's datagrams.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn rogue_sender_on_the_bridge_port_does_not_steal_the_stream() {
    init_tracing();
    let _slot = support::flight_slot().await;
    let mut rig = Rig::start(SPEED, 12, demo_sim());
    let cfg = bridge_config("hover", 8.0, EndAction::Hold, SPEED);
    let bridge_addr = rig.bridge_addr;
    let conn = rig.connect().await;
    let rogue = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    // Non-blocking: a receive timeout would block this runtime thread for a scheduler tick
    // (≈ 4 ms) on every pass, and the rogue would send a fifth of what it should.
    rogue.set_nonblocking(true).unwrap();
    let stolen = AtomicU64::new(0);
    let rogue_sent = AtomicU64::new(0);
    let r = fly_with(cfg, conn, Duration::from_secs(60), async {
        rig.wait_truth(Duration::from_secs(30), |t| {
            t.armed && t.mode.name() == "OFFBOARD" && t.p.z > 1.0
        })
        .await
        .expect("never reached offboard flight");
        let end = Instant::now() + wall(4.0, SPEED);
        let mut buf = [0u8; 2048];
        while Instant::now() < end {
            if rogue.send_to(b"\x00junk", bridge_addr).is_ok() {
                rogue_sent.fetch_add(1, Ordering::Relaxed);
            }
            while let Ok((n, _)) = rogue.recv_from(&mut buf) {
                if junk_has(&buf[..n], ids::SET_ATTITUDE_TARGET) {
                    stolen.fetch_add(1, Ordering::Relaxed);
                }
            }
            tokio::time::sleep(Duration::from_millis(1)).await;
        }
    })
    .await;
    let sim = rig.stop_sim();
    println!(
        "rogue on the bridge port: {} datagrams sent, {:?} counted by the bridge as from a \
         foreign address; setpoints received by the rogue {}, sim failsafes {}, bridge: {:?}, \
         peak RSS {:?} kB",
        rogue_sent.load(Ordering::Relaxed),
        r.as_ref().map(|s| s.link.rx_foreign_addr),
        stolen.load(Ordering::Relaxed),
        sim.failsafes,
        r.as_ref()
            .map(|s| s.metrics.rms())
            .map_err(|e| format!("{e:#}")),
        adp_bridge::app::summary::peak_rss_kb()
    );
    assert_eq!(
        stolen.load(Ordering::Relaxed),
        0,
        "setpoints went to the rogue"
    );
    assert_eq!(sim.failsafes, 0);
    let s = r.expect("flight");
    // Every rogue datagram is counted (loopback loses none; the last few may still be queued
    // when the flight ends).
    let sent = rogue_sent.load(Ordering::Relaxed);
    assert!(sent > 100);
    assert!(
        s.link.rx_foreign_addr as f64 >= 0.95 * sent as f64 && s.link.rx_foreign_addr <= sent,
        "{} counted for {sent} sent",
        s.link.rx_foreign_addr
    );
}

fn junk_has(buf: &[u8], id: u32) -> bool {
    crate::util::fault_proxy::msg_ids(buf).contains(&id)
}

#[test]
fn junk_pool_is_what_it_claims() {
    // Sanity of the generator: no valid frame from the autopilot (1, 1).
    use mavlink::MavlinkReader;
    use mavlink::dialects::common::MavMessage;
    let mut from_autopilot = 0;
    let mut frames = 0;
    for d in pool(42, 500) {
        let mut r = MavlinkReader::new(&d[..]);
        for _ in 0..PER_DATAGRAM * 4 {
            match r.read_any_message::<MavMessage>() {
                Ok((h, _)) => {
                    frames += 1;
                    from_autopilot += u32::from(h.system_id == 1 && h.component_id == 1);
                }
                Err(mavlink::error::MessageReadError::Io(_)) => break,
                Err(_) => {}
            }
        }
    }
    println!("junk pool: {frames} decodable frames in 500 datagrams, {from_autopilot} from (1, 1)");
    assert!(frames > 500);
    assert!(
        from_autopilot <= 2,
        "{from_autopilot} frames pass as the autopilot"
    );
    let _ = junk::known_ids();
}
