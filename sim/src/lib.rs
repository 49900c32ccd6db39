//! adp-sim: a quadrotor simulator that behaves like PX4 SITL where a MAVLink client can see it.
//!
//! * Physics (sans-IO, no MAVLink, builds with `--no-default-features`): [`plant`] (the
//!   paper's translational model (42) with RK4), [`disturbance`] (d(t)), [`quadrotor`]
//!   (attitude models, thrust curve, ground contact), [`poscontrol`] (a PX4-like position
//!   cascade), [`frames`] (ENU/FLU ↔ NED/FRD, written independently of `adp-bridge`).
//! * Feature `mavlink-shell` (default): [`vehicle`] (the emulated PX4 flight stack as a sans-IO
//!   state machine), [`codec`] (MAVLink 1/2 framing), [`config`] (TOML), [`server`] (UDP
//!   shell on its own thread: [`server::spawn`]) and the `adp-sim` binary.

pub mod disturbance;
pub mod error;
pub mod frames;
pub mod plant;
pub mod poscontrol;
pub mod quadrotor;

#[cfg(feature = "mavlink-shell")]
pub mod codec;
#[cfg(feature = "mavlink-shell")]
pub mod config;
#[cfg(feature = "mavlink-shell")]
pub mod geo;
#[cfg(feature = "mavlink-shell")]
pub mod server;
#[cfg(feature = "mavlink-shell")]
pub mod signing;
pub mod streams;
#[cfg(feature = "mavlink-shell")]
pub mod vehicle;

pub use error::SimError;
