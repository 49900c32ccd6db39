//! Headless real-time factor of a 60 s flight at 1 kHz, per attitude model:
//! * `physics`: the quadrotor alone under a constant hover command;
//! * `vehicle`: the whole emulated PX4 (position controller at 250 Hz, mode logic, and every
//!   telemetry message built at PX4's rates, but not sent), armed and holding at 5 m in the
//!   Table 1 wind.
//!
//! `cargo bench -p adp-sim --bench realtime` prints one line per case: sim seconds per wall
//! second. Targets: ≥ 20,000× (ideal), ≥ 2,000× (rigid-body).

use adp_sim::config::{InitialMode, SimConfig};
use adp_sim::disturbance::Disturbance;
use adp_sim::frames::level_with_yaw;
use adp_sim::quadrotor::AttitudeModelKind;
use adp_sim::vehicle::Vehicle;
use std::hint::black_box;
use std::time::Instant;

mod common;

const FLIGHT_S: f64 = 60.0;

fn best_of<F: FnMut() -> f64>(n: usize, mut f: F) -> f64 {
    (0..n).map(|_| f()).fold(0.0, f64::max)
}

fn physics(kind: AttitudeModelKind, d: &Disturbance) -> f64 {
    let mut q = common::quad_under_command(kind, d, 2000.0, level_with_yaw(1.0));
    let t0 = Instant::now();
    q.run_until(FLIGHT_S);
    black_box(q.state());
    FLIGHT_S / t0.elapsed().as_secs_f64()
}

fn vehicle(kind: AttitudeModelKind) -> f64 {
    let mut cfg = SimConfig::default();
    cfg.vehicle.attitude = kind;
    cfg.disturbance = Disturbance::Table1;
    cfg.initial.position = [-5.0, 3.0, 5.0];
    cfg.armed = true;
    cfg.mode = InitialMode::Posctl;
    let mut v = Vehicle::new(cfg).unwrap();
    let t0 = Instant::now();
    let mut n = 0usize;
    // Tick in 10 ms chunks, as the UDP server does.
    for k in 1..=(FLIGHT_S * 100.0) as usize {
        n += v.tick(k as f64 * 0.01).len();
    }
    black_box(n);
    FLIGHT_S / t0.elapsed().as_secs_f64()
}

fn main() {
    // `cargo bench` passes --bench; `cargo test --benches` runs this with no flag: keep it short.
    let full = std::env::args().any(|a| a == "--bench");
    let reps = if full { 5 } else { 1 };
    println!("real-time factor of a {FLIGHT_S} s flight at 1 kHz (best of {reps}):");
    for kind in [
        AttitudeModelKind::Ideal,
        AttitudeModelKind::FirstOrder,
        AttitudeModelKind::RigidBody,
    ] {
        let none = best_of(reps, || physics(kind, &Disturbance::None));
        let t1 = best_of(reps, || physics(kind, &Disturbance::Table1));
        let veh = best_of(reps, || vehicle(kind));
        println!(
            "  {:<12} physics (d = 0) {:>9.0}x   physics (Table 1 d) {:>9.0}x   vehicle (PX4 emulation, Table 1 d) {:>8.0}x",
            kind.name(),
            none,
            t1,
            veh
        );
    }
}
