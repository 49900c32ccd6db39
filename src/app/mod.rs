//! The offboard daemon (tokio): `app::run(cfg, shutdown)`.
//!
//! Rooms: [`config`] (raw → checked config), [`mission`] (the plan), [`state`] (what the tasks
//! share), [`run`] (starts and stops the tasks), [`runtime`] (the tokio runtime, signals),
//! [`cli`] (`fly`, `serve`), [`service`] (`serve`: idle until a trigger, then a mission),
//! [`critic_file`] (`--critic-in` / `--critic-out`: the IRL critic's snapshot file), and one
//! module per task:
//!
//! Tasks, one per concern, under a `CancellationToken` + `TaskTracker`:
//! - [`rx`]: the only `recv()` caller; filters to the target autopilot, decodes telemetry
//!   into `watch` channels (vehicle view, latest position) and events (ACKs, params);
//! - [`control_loop`]: one controller step per fresh LOCAL_POSITION_NED (dt from the
//!   vehicle's `time_boot_ms`, clamped), allocation, frames, SET_ATTITUDE_TARGET sent
//!   directly (the hot path), one flight-log row per step;
//! - [`tx`]: every other outgoing message (commands, params) and the 1 Hz HEARTBEAT;
//! - [`watchdog`]: stale telemetry and heartbeat loss (rust-mavlink's UDP never reports
//!   link loss);
//! - [`supervisor`]: the mission state machine, run in the caller's task, raced against the
//!   shutdown future.
//!
//! Time: mission time and dt come from the vehicle's clock. Wall-clock timeouts are the
//! configured (vehicle-time) durations divided by `time_scale` (explicit; the demo passes its
//! `--speed`), see [`config`].

pub mod cli;
pub mod config;
pub mod control_loop;
pub mod critic_file;
#[cfg(feature = "demo")]
pub mod demo;
pub mod mission;
pub mod run;
pub mod runtime;
pub mod rx;
pub mod service;
pub mod state;
pub mod summary;
pub mod supervisor;
pub mod trajectory;
pub mod tx;
pub mod watchdog;

pub use config::{Config, EndAction, RawConfig};
pub use run::{FlightFailed, run, run_on};
// What a run returns, named where callers of `run` look; every other type of the tasks and the
// summary is named by its module (`state::Shared`, `summary::Timeline`).
pub use summary::{EXIT_HANDED_OVER, EXIT_UNSTABLE, Outcome, Summary};
