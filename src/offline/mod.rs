//! What runs on a flight log rather than on a vehicle, together in one room:
//!
//! - [`flightlog`]: the flight log's format, one CSV row per control step. The daemon writes it
//!   (a background thread, so the control loop only hands over a row); [`report`] and the
//!   tests read it.
//! - [`plot`]: the PNG plots (plotters with an embedded font), also the font and axis padding of
//!   the reproduction's figures.
//! - [`report`]: `adp-bridge report LOG`: a log's paper-style figures, its tracking numbers,
//!   estimator resets and `--json`.
//! - [`diagnose`]: the oscillation diagnosis of the track phase (pure; the in-flight guard runs
//!   the same pieces, [`crate::control::oscillation`]).
//!
//! Built in every feature set, without tokio or MAVLink: the layer "offline" of ARCHITECTURE.md,
//! beside the reproduction (`crate::reproduce`).

pub mod diagnose;
pub mod flightlog;
pub mod plot;
pub mod report;
