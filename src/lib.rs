//! adp-bridge: the ESO + critic-only ADP controller of Gao & Liu, a MAVLink offboard bridge, and
//! the reproduction of the paper's Section IV. See ARCHITECTURE.md for the layers and who may
//! import whom.

#[cfg(feature = "daemon")]
pub mod app;
pub mod control;
#[cfg(feature = "link")]
pub mod link;
pub mod offline;
#[cfg(feature = "reproduce")]
pub mod reproduce;
#[cfg(feature = "daemon")]
pub mod transport;
