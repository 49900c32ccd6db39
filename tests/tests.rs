//! The one integration-test binary (ripgrep's layout): each module below was a test binary of
//! its own; helpers live in [`util`]. Flights on the wall clock (adp-sim, the binary) hold
//! `util::rig::flight_slot` so they never run at the same time; the fake-vehicle flights run
//! on tokio's paused clock and need no slot.

mod util;

mod bridge_cli;
mod bridge_e2e;
mod bridge_safety;
mod closed_loop;
mod configs;
mod faults_link;
mod faults_restart;
mod faults_signing;
mod fuzz_flood;
mod fuzz_telemetry;
