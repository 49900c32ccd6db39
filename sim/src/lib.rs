//! adp-sim: a quadrotor simulator that behaves like PX4 SITL where a MAVLink client can see it.
//!
//! The physics (this library's [`plant`] and [`disturbance`] modules) is sans-IO and stepped
//! with `dt`; the reproduction of the paper drives it in-process.

#[cfg(feature = "mavlink-shell")]
pub mod codec;
#[cfg(feature = "mavlink-shell")]
pub mod config;
pub mod disturbance;
pub mod frames;
pub mod plant;
pub mod poscontrol;
pub mod quadrotor;
#[cfg(feature = "mavlink-shell")]
pub mod server;
#[cfg(feature = "mavlink-shell")]
pub mod vehicle;
