//! The integration tests' helpers (one module for the one test binary, `tests/tests.rs`):
//! [`fake`], a scripted PX4-like vehicle for faults adp-sim cannot produce; [`rig`], the
//! bridge + adp-sim rig with the [`fault_proxy`] between them; [`junk`], malformed-frame makers.

pub mod fake;
pub mod fault_proxy;
pub mod junk;
pub mod rig;
