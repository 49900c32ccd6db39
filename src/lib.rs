//! adp-bridge: the ESO + critic-only ADP controller of Gao & Liu, a MAVLink offboard bridge, and
//! the reproduction of the paper's Section IV.

pub mod control;
#[cfg(feature = "daemon")]
pub mod link;
#[cfg(feature = "daemon")]
pub mod app;
pub mod flightlog;
pub mod report;
