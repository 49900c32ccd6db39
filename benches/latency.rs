//! Reaction latency and sustained rate of the offboard daemon over UDP loopback.
//!
//! A blocking fake vehicle (own threads, std UDP) takes the bridge through its whole
//! pre-flight (HEARTBEAT, SET_MESSAGE_INTERVAL, MPC_THR_HOVER, setpoint warm-up, OFFBOARD, arm),
//! then
//! 1. latency: sends one LOCAL_POSITION_NED at a time and times, on its receive thread, the
//!    SET_ATTITUDE_TARGET the bridge answers with (send → receive, so both kernel hops are
//!    included: an upper bound of the bridge's internal latency); p50, p99, max;
//! 2. rate: streams positions at R Hz for `BENCH_SECONDS` (default 30) s and counts missed
//!    cycles (a setpoint that did not come back before the next position was sent, or never);
//!    slots the generator thread itself is late for are skipped, not sent in a burst;
//!    R = 1000, 2000, 4000 Hz until one misses (500, 250 Hz if 1 kHz already misses).
//!
//! First, the machine's own baseline: how often a thread sleeping to a 1 kHz schedule wakes
//! more than 1 ms late (on this 2-core VM, a few times in 30 s under default scheduling;
//! never under `chrt -f 50`).
//!
//! Prints the figures and the process's peak RSS (VmHWM: bridge + fake vehicle).
//!
//! `cargo bench --bench latency` (env `BENCH_SECONDS=5` for a quick run); real-time
//! scheduling, as a companion computer would run the daemon:
//! `chrt -f 50 cargo bench --bench latency` (or `chrt -f 50 target/release/deps/latency-*`).

use std::net::UdpSocket;
use std::sync::atomic::{AtomicBool, AtomicU32, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use adp_bridge::app::{self, RawConfig};
use mavlink::dialects::common::{self as mav, MavMessage};
use mavlink::{Connectable, MavConnection, MavHeader, UdpConfig, UdpMode};

const OFFBOARD: u32 = 6 << 16;
const LAND: u32 = (4 << 16) | (6 << 24);
const HOLD: u32 = (4 << 16) | (3 << 24);

struct State {
    mode: AtomicU32,
    armed: AtomicBool,
    stop: AtomicBool,
    /// Setpoints received while armed in OFFBOARD.
    count: AtomicU64,
    /// Arrival time of each such setpoint.
    arrivals: Mutex<Vec<Instant>>,
}

type Conn = mavlink::Connection<MavMessage>;

const H: MavHeader = MavHeader {
    system_id: 1,
    component_id: 1,
    sequence: 0,
};

fn heartbeat(st: &State) -> MavMessage {
    let armed = st.armed.load(Ordering::Relaxed);
    let mut base = mav::MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED;
    if armed {
        base |= mav::MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED;
    }
    MavMessage::HEARTBEAT(mav::HEARTBEAT_DATA {
        custom_mode: st.mode.load(Ordering::Relaxed),
        mavtype: mav::MavType::MAV_TYPE_QUADROTOR,
        autopilot: mav::MavAutopilot::MAV_AUTOPILOT_PX4,
        base_mode: base,
        system_status: mav::MavState::MAV_STATE_STANDBY,
        mavlink_version: 3,
    })
}

fn ack(c: mav::MavCmd) -> MavMessage {
    MavMessage::COMMAND_ACK(mav::COMMAND_ACK_DATA {
        command: c,
        result: mav::MavResult::MAV_RESULT_ACCEPTED,
        progress: 0,
        result_param2: 0,
        target_system: 0,
        target_component: 0,
    })
}

fn position(ms: u32) -> MavMessage {
    MavMessage::LOCAL_POSITION_NED(mav::LOCAL_POSITION_NED_DATA {
        time_boot_ms: ms,
        x: 0.0,
        y: 0.0,
        z: -3.0,
        vx: 0.0,
        vy: 0.0,
        vz: 0.0,
    })
}

fn receiver(conn: Arc<Conn>, st: Arc<State>) {
    while !st.stop.load(Ordering::Relaxed) {
        let Ok((_, msg)) = conn.recv() else { continue };
        let now = Instant::now();
        match msg {
            MavMessage::SET_ATTITUDE_TARGET(_)
                if st.armed.load(Ordering::Relaxed)
                    && st.mode.load(Ordering::Relaxed) == OFFBOARD =>
            {
                st.arrivals.lock().unwrap().push(now);
                st.count.fetch_add(1, Ordering::Release);
            }
            MavMessage::COMMAND_LONG(c) => {
                match c.command {
                    mav::MavCmd::MAV_CMD_DO_SET_MODE => {
                        let m = ((c.param2 as u32) << 16) | ((c.param3 as u32) << 24);
                        st.mode.store(m, Ordering::Relaxed);
                    }
                    mav::MavCmd::MAV_CMD_COMPONENT_ARM_DISARM => {
                        st.armed.store(c.param1 == 1.0, Ordering::Relaxed);
                    }
                    mav::MavCmd::MAV_CMD_NAV_LAND => st.mode.store(LAND, Ordering::Relaxed),
                    _ => {}
                }
                conn.send(&H, &ack(c.command)).ok();
                conn.send(&H, &heartbeat(&st)).ok();
            }
            MavMessage::PARAM_REQUEST_READ(p) => {
                conn.send(
                    &H,
                    &MavMessage::PARAM_VALUE(mav::PARAM_VALUE_DATA {
                        param_value: 0.5,
                        param_count: 1,
                        param_index: 0,
                        param_id: p.param_id,
                        param_type: mav::MavParamType::MAV_PARAM_TYPE_REAL32,
                    }),
                )
                .ok();
            }
            _ => {}
        }
    }
}

fn pct(sorted: &[f64], p: f64) -> f64 {
    sorted[((sorted.len() as f64 - 1.0) * p).round() as usize]
}

/// Wait until `t`: sleep to ~150 µs before it, then spin (precise slots), unless
/// `BENCH_NO_SPIN` is set (sleep only: the generator then leaves the bridge more CPU on a
/// 2-core machine, at the cost of ~50–100 µs of send jitter).
fn spin_until(t: Instant) {
    static NO_SPIN: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
    let no_spin = *NO_SPIN.get_or_init(|| std::env::var_os("BENCH_NO_SPIN").is_some());
    loop {
        let now = Instant::now();
        if now >= t {
            return;
        }
        let left = t - now;
        if no_spin {
            std::thread::sleep(left);
        } else if left > Duration::from_micros(200) {
            std::thread::sleep(left - Duration::from_micros(150));
        } else {
            std::hint::spin_loop();
        }
    }
}

/// The machine's own baseline, cyclictest-style: a thread sleeping to a 1 kHz schedule for
/// `secs`, counting wake-ups more than 1 ms late. A control loop on this thread's scheduling
/// class cannot do better than this.
fn os_wakeup_baseline(secs: f64) {
    let end = Instant::now() + Duration::from_secs_f64(secs);
    let (mut n, mut over_1ms, mut max) = (0u64, 0u64, Duration::ZERO);
    let mut next = Instant::now();
    while Instant::now() < end {
        next += Duration::from_millis(1);
        let now = Instant::now();
        if next > now {
            std::thread::sleep(next - now);
        }
        let late = Instant::now().saturating_duration_since(next);
        n += 1;
        over_1ms += u64::from(late > Duration::from_millis(1));
        max = max.max(late);
        if late > Duration::from_millis(5) {
            next = Instant::now();
        }
    }
    println!(
        "OS baseline: a thread sleeping to a 1 kHz schedule for {secs:.0} s woke > 1 ms late \
         {over_1ms} times in {n} (max {:.0} µs)",
        max.as_secs_f64() * 1e6
    );
}

fn main() {
    let secs: f64 = std::env::var("BENCH_SECONDS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(30.0);
    os_wakeup_baseline(secs);
    // The bridge, on its own runtime thread.
    let sock = UdpSocket::bind("127.0.0.1:0").unwrap();
    let port = sock.local_addr().unwrap().port();
    let mut cfg = RawConfig::default();
    cfg.mission.trajectory = "hover".into();
    cfg.mission.altitude = 3.0;
    cfg.mission.climb_s = 1.0;
    cfg.mission.duration_s = Some(36_000.0);
    cfg.geofence.enabled = false;
    cfg.link.dt_min_ms = 0.1;
    let (stop_tx, stop_rx) = tokio::sync::oneshot::channel::<()>();
    let bridge = std::thread::spawn(move || {
        // The same runtime `adp-bridge fly` uses.
        let rt = adp_bridge::app::runtime::runtime().unwrap();
        rt.block_on(async move {
            let conn = adp_bridge::transport::connect_udp_socket(sock)
                .await
                .unwrap();
            app::run_on(cfg.try_into().unwrap(), conn, async {
                stop_rx.await.ok();
            })
            .await
        })
    });

    // The fake vehicle.
    let conn = Arc::new(
        UdpConfig::new(format!("127.0.0.1:{port}"), UdpMode::Udpout)
            .read_timeout(Duration::from_millis(50))
            .connect::<MavMessage>()
            .unwrap(),
    );
    let st = Arc::new(State {
        mode: AtomicU32::new(HOLD),
        armed: AtomicBool::new(false),
        stop: AtomicBool::new(false),
        count: AtomicU64::new(0),
        arrivals: Mutex::new(Vec::with_capacity(1 << 20)),
    });
    let rx = {
        let (c, s) = (conn.clone(), st.clone());
        std::thread::spawn(move || receiver(c, s))
    };
    let t0 = Instant::now();
    let mut ms: u32 = 1000;
    let mut last_hb = Instant::now() - Duration::from_secs(2);
    let hb = |conn: &Conn, st: &State, last: &mut Instant| {
        if last.elapsed() >= Duration::from_secs(1) {
            conn.send(&H, &heartbeat(st)).ok();
            *last = Instant::now();
        }
    };
    // Pre-flight at 100 Hz until armed in OFFBOARD, then let the controller engage.
    let deadline = Instant::now() + Duration::from_secs(20);
    let mut ready_at: Option<Instant> = None;
    while ready_at.is_none_or(|r| r.elapsed() < Duration::from_millis(500)) {
        assert!(Instant::now() < deadline, "pre-flight did not complete");
        hb(&conn, &st, &mut last_hb);
        ms += 10;
        conn.send(&H, &position(ms)).ok();
        if ready_at.is_none()
            && st.armed.load(Ordering::Relaxed)
            && st.mode.load(Ordering::Relaxed) == OFFBOARD
        {
            ready_at = Some(Instant::now());
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    println!(
        "pre-flight (heartbeat → rates → hover thrust → warm-up → OFFBOARD → armed): {:.2} s",
        t0.elapsed().as_secs_f64()
    );

    // 1. Ping-pong latency.
    let n = 20_000;
    let mut lat = Vec::with_capacity(n);
    let mut lost = 0;
    for _ in 0..n {
        hb(&conn, &st, &mut last_hb);
        let base = st.count.load(Ordering::Acquire);
        ms += 1;
        let sent = Instant::now();
        conn.send(&H, &position(ms)).ok();
        let wait_until = sent + Duration::from_millis(20);
        while st.count.load(Ordering::Acquire) == base {
            if Instant::now() > wait_until {
                break;
            }
            std::thread::yield_now();
        }
        if st.count.load(Ordering::Acquire) == base {
            lost += 1;
            continue;
        }
        let arr = *st.arrivals.lock().unwrap().last().unwrap();
        lat.push((arr - sent).as_secs_f64() * 1e6);
        spin_until(sent + Duration::from_micros(500));
    }
    lat.sort_by(|a, b| a.partial_cmp(b).unwrap());
    println!(
        "latency LOCAL_POSITION_NED → SET_ATTITUDE_TARGET over UDP loopback ({} samples, {lost} lost): p50 {:.1} µs, p90 {:.1} µs, p99 {:.1} µs, max {:.1} µs",
        lat.len(),
        pct(&lat, 0.5),
        pct(&lat, 0.9),
        pct(&lat, 0.99),
        lat.last().unwrap()
    );

    // 2. Sustained rate.
    let mut best = 0.0;
    // Up from 1 kHz while it holds; if 1 kHz misses, down (500, 250 Hz) until one holds.
    let mut ladder = vec![1000.0, 2000.0, 4000.0];
    let mut i = 0;
    let mut going_up = true;
    while i < ladder.len() {
        let rate: f64 = ladder[i];
        i += 1;
        let period = Duration::from_secs_f64(1.0 / rate);
        let base = st.count.load(Ordering::Acquire) as usize;
        let total = (rate * secs) as usize;
        let start = Instant::now();
        // Absolute schedule; a slot the generator itself is late for by more than half a
        // period is skipped (never sent in a burst), so every position is sent ≥ period/2
        // after the previous one. Before each send, every earlier position must have been
        // answered; each shortfall is a missed cycle (the answer was late or never came).
        let (mut sent, mut expected, mut missed, mut skipped_slots) =
            (0usize, 0usize, 0usize, 0usize);
        for k in 0..total {
            hb(&conn, &st, &mut last_hb);
            let slot = start + period * k as u32;
            if Instant::now() > slot + period / 2 {
                skipped_slots += 1;
                continue;
            }
            spin_until(slot);
            let answered = st.count.load(Ordering::Acquire) as usize - base;
            if answered < expected {
                missed += expected - answered;
                expected = answered;
            }
            ms += 1;
            conn.send(&H, &position(ms)).ok();
            sent += 1;
            expected += 1;
        }
        std::thread::sleep(Duration::from_millis(50));
        let got = st.count.load(Ordering::Acquire) as usize - base;
        missed += expected.saturating_sub(got);
        println!(
            "rate {rate:.0} Hz for {secs:.0} s: {sent} positions sent ({skipped_slots} slots skipped: the generator thread was late), {got} setpoints: {missed} missed cycles"
        );
        if missed == 0 {
            best = f64::max(best, rate);
            if !going_up {
                break;
            }
        } else if going_up && best == 0.0 {
            going_up = false;
            ladder = vec![500.0, 250.0];
            i = 0;
        } else if going_up {
            break;
        }
    }
    println!("highest setpoint rate held without a missed cycle: {best:.0} Hz");
    let rss = std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("VmHWM:"))
                .and_then(|l| l.split_whitespace().nth(1)?.parse::<u64>().ok())
        })
        .unwrap_or(0);
    println!(
        "peak RSS (VmHWM, bridge + fake vehicle in one process): {:.1} MB",
        rss as f64 / 1024.0
    );

    // Ctrl-C equivalent: the bridge lands and exits.
    stop_tx.send(()).ok();
    for _ in 0..300 {
        hb(&conn, &st, &mut last_hb);
        ms += 10;
        conn.send(&H, &position(ms)).ok();
        if bridge.is_finished() {
            break;
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    let summary = bridge.join().unwrap().expect("bridge run");
    println!(
        "bridge exit: {:?}; positions the bridge skipped because a newer one was already queued: {}",
        summary.outcome, summary.metrics.skipped_positions
    );
    st.stop.store(true, Ordering::Relaxed);
    rx.join().ok();
}
