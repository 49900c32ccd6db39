//! adp-bridge: the ESO + critic-only ADP controller of Gao & Liu, a MAVLink offboard bridge, and
//! the reproduction of the paper's Section IV.

#[cfg(feature = "daemon")]
pub mod app;
pub mod control;
pub mod diagnose;
pub mod flightlog;
#[cfg(feature = "daemon")]
pub mod link;
pub mod plot;
pub mod report;
pub mod reproduce;
