//! The integration tests' helpers (one module for the one test binary, `tests/tests.rs`):
//! [`fake`], a scripted PX4-like vehicle for faults adp-sim cannot produce; [`rig`], the
//! bridge + adp-sim rig with the [`fault_proxy`] between them; [`junk`], malformed-frame makers;
//! [`doc_keys`], the config keys a documented TOML file names; [`cable`], a link between the
//! bridge and the fake that can be pulled out.

pub mod cable;
pub mod doc_keys;
pub mod fake;
pub mod fault_proxy;
pub mod junk;
pub mod rig;

/// The allocation limits the in-process flight tests (`delay_loop`, `inner_loop`) fly adp-sim's
/// vehicle `cfg` with: its mass, gravity and thrust range, and a 35° tilt limit.
pub fn sim_limits(cfg: &adp_sim::quadrotor::QuadConfig) -> adp_bridge::control::AllocationLimits {
    adp_bridge::control::AllocationLimits {
        mass: cfg.params.mass,
        gravity: cfg.params.gravity,
        max_tilt_rad: 35f64.to_radians(),
        min_thrust_n: 0.0,
        max_thrust_n: cfg.max_thrust_n(),
    }
}
