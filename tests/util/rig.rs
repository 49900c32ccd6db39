//! The bridge + in-process adp-sim rig of the fault, fuzz and security tests, on loopback
//! (free ports, every wait bounded), with the [`super::fault_proxy`] in between.

use std::net::{SocketAddr, UdpSocket};
use std::time::{Duration, Instant};

use adp_bridge::app::{Config, EndAction, RawConfig, Summary};
use adp_sim::config::SimConfig;
use adp_sim::server::{ServerConfig, SimHandle, SimStats};
use adp_sim::vehicle::TruthRow;

use super::fault_proxy::FaultProxy;

/// The load budget of the test binary, in flights: a flight runs a sim, the proxy and a
/// bridge on the wall clock (at speed 4 the stale-telemetry limit is 50 ms of wall time) and
/// keeps ≈ 0.2 of a core busy; a CPU-heavy test (the proptests, the closed-loop simulations)
/// keeps one core busy and takes one share too. So at most [`FLIGHT_SLOTS`] of them run side
/// by side on a 2-core machine, and a flight never shares the machine with more than one
/// busy core. Hold the permit for the whole flight (a proptest: for each case). The semaphore
/// is fair (first come, first served): a test waiting for two shares is not starved by single
/// flights that queue after it. `ADP_TEST_FLIGHTS=1` flies one at a time, as before.
static FLIGHT: std::sync::LazyLock<tokio::sync::Semaphore> =
    std::sync::LazyLock::new(|| tokio::sync::Semaphore::new(flight_slots() as usize));

/// Flights side by side (`ADP_TEST_FLIGHTS`, default 2).
pub const FLIGHT_SLOTS: u32 = 2;

fn flight_slots() -> u32 {
    std::env::var("ADP_TEST_FLIGHTS")
        .ok()
        .and_then(|v| v.parse::<u32>().ok())
        .filter(|&n| n >= 1)
        .unwrap_or(FLIGHT_SLOTS)
}

/// A share of [`FLIGHT`]: released on drop.
pub type Slot = tokio::sync::SemaphorePermit<'static>;

/// `n` flights' worth of [`FLIGHT`] (at most all of it).
async fn slots(n: u32) -> Slot {
    FLIGHT
        .acquire_many(n.min(flight_slots()))
        .await
        .expect("the flight semaphore is never closed")
}

/// `n` flights' worth of [`FLIGHT`] outside any runtime.
fn slots_blocking(n: u32) -> Slot {
    if let Ok(p) = FLIGHT.try_acquire_many(n.min(flight_slots())) {
        return p;
    }
    tokio::runtime::Builder::new_current_thread()
        .build()
        .expect("a current-thread runtime")
        .block_on(slots(n))
}

/// One wall-clock flight's share of [`FLIGHT`] (async tests).
pub async fn flight_slot() -> Slot {
    slots(1).await
}

/// Two flights' share of [`FLIGHT`]: two flights flown side by side by one test.
pub async fn flight_pair_slot() -> Slot {
    slots(2).await
}

/// All of [`FLIGHT`]: a flight that loads the machine itself (a flood of frames) flies alone.
pub async fn flight_alone_slot() -> Slot {
    slots(u32::MAX).await
}

/// One wall-clock flight's share of [`FLIGHT`] (plain tests, outside any runtime).
pub fn flight_slot_blocking() -> Slot {
    slots_blocking(1)
}

/// A CPU-heavy test's share of [`FLIGHT`] (one core's worth; plain tests).
pub fn cpu_slot_blocking() -> Slot {
    slots_blocking(1)
}

/// Quiet logging by default (`RUST_LOG=info` to see the bridge).
pub fn init_tracing() {
    let _ = tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env().unwrap_or_else(|_| "off".into()),
        )
        .with_test_writer()
        .try_init();
}

/// A bridge config for `speed` × real time: `trajectory` for `duration_s`, ending with `end`.
pub fn bridge_config(trajectory: &str, duration_s: f64, end: EndAction, speed: f64) -> RawConfig {
    let mut cfg = RawConfig::default();
    cfg.mission.trajectory = trajectory.into();
    cfg.mission.duration_s = Some(duration_s);
    cfg.mission.end = end;
    cfg.mission.on_shutdown = EndAction::Hold;
    cfg.time_scale = speed;
    cfg
}

/// The demo's sim (first-order attitude, Table 1 disturbance, on the ground at the origin).
pub fn demo_sim() -> SimConfig {
    adp_bridge::app::demo::demo_sim("first-order", "table1").expect("demo sim")
}

/// Spawn an adp-sim on a free port sending to `peer`.
pub fn spawn_sim(peer: SocketAddr, speed: f64, sim: SimConfig) -> SimHandle {
    adp_sim::server::spawn(ServerConfig {
        bind: SocketAddr::from(([127, 0, 0, 1], 0)),
        peer,
        speed,
        log: None,
        log_rate_hz: 50.0,
        sim,
    })
    .expect("spawning adp-sim")
}

/// Bridge socket + proxy + sim.
pub struct Rig {
    /// The bridge's socket (take it with [`Rig::take_socket`]).
    pub socket: Option<UdpSocket>,
    /// Its address.
    pub bridge_addr: SocketAddr,
    /// The proxy.
    pub proxy: FaultProxy,
    /// The sim (None once stopped).
    pub sim: Option<SimHandle>,
}

impl Rig {
    /// Bind the bridge socket, start the proxy (`seed`) and a sim behind it.
    pub fn start(speed: f64, seed: u64, sim: SimConfig) -> Rig {
        Rig::start_signed(speed, seed, sim, adp_sim::server::SigningSetup::default())
    }

    /// [`Rig::start`] with MAVLink 2 signing on the sim.
    pub fn start_signed(
        speed: f64,
        seed: u64,
        sim: SimConfig,
        signing: adp_sim::server::SigningSetup,
    ) -> Rig {
        let socket = UdpSocket::bind("127.0.0.1:0").expect("bind bridge socket");
        let bridge_addr = socket.local_addr().unwrap();
        let proxy = FaultProxy::start(bridge_addr, seed).expect("proxy");
        let handle = adp_sim::server::spawn_signed(
            ServerConfig {
                bind: SocketAddr::from(([127, 0, 0, 1], 0)),
                peer: proxy.sim_side_addr(),
                speed,
                log: None,
                log_rate_hz: 50.0,
                sim,
            },
            signing,
        )
        .expect("spawning adp-sim");
        proxy.set_sim(handle.local_addr());
        Rig {
            socket: Some(socket),
            bridge_addr,
            proxy,
            sim: Some(handle),
        }
    }

    /// The bridge's connection.
    pub async fn connect(&mut self) -> adp_bridge::transport::Conn {
        let s = self.socket.take().expect("socket already taken");
        adp_bridge::transport::connect_udp_socket(s)
            .await
            .expect("bridge connection")
    }

    /// Latest sim truth.
    pub fn truth(&self) -> Option<TruthRow> {
        self.sim.as_ref().and_then(|s| s.truth())
    }

    /// Wait (polling every 5 ms, at most `timeout` wall) until `pred(truth)`.
    pub async fn wait_truth(
        &self,
        timeout: Duration,
        mut pred: impl FnMut(&TruthRow) -> bool,
    ) -> Option<TruthRow> {
        let deadline = Instant::now() + timeout;
        while Instant::now() < deadline {
            if let Some(t) = self.truth()
                && pred(&t)
            {
                return Some(t);
            }
            tokio::time::sleep(Duration::from_millis(5)).await;
        }
        None
    }

    /// Stop the sim, return its stats.
    pub fn stop_sim(&mut self) -> SimStats {
        self.sim
            .take()
            .expect("sim running")
            .stop()
            .expect("sim stop")
    }
}

/// Run the bridge on `conn` with `cfg`, concurrently with `scenario`, both bounded by
/// `limit` (wall). Returns the bridge's result.
pub async fn fly_with<F: std::future::Future<Output = ()>>(
    cfg: RawConfig,
    conn: adp_bridge::transport::Conn,
    limit: Duration,
    scenario: F,
) -> anyhow::Result<Summary> {
    let cfg = Config::try_from(cfg)?;
    let bridge = adp_bridge::app::run_on(cfg, conn, std::future::pending::<()>());
    let both = async { tokio::join!(bridge, scenario).0 };
    match tokio::time::timeout(limit, both).await {
        Ok(r) => r,
        Err(_) => Err(anyhow::anyhow!("test flight exceeded {limit:?}")),
    }
}

/// Vehicle-time seconds → wall duration at `speed`.
pub fn wall(secs: f64, speed: f64) -> Duration {
    Duration::from_secs_f64(secs / speed)
}

/// MAVLink ids used by the checks.
pub mod ids {
    /// LOCAL_POSITION_NED.
    pub const LOCAL_POSITION_NED: u32 = 32;
    /// SET_ATTITUDE_TARGET.
    pub const SET_ATTITUDE_TARGET: u32 = 82;
    /// COMMAND_LONG.
    pub const COMMAND_LONG: u32 = 76;
}
