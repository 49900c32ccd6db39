//! The one integration-test binary (ripgrep's layout): each module below was a test binary of
//! its own; helpers live in [`util`]. Flights on the wall clock (adp-sim, the binary) hold a
//! share of `util::rig::FLIGHT` (two flights side by side at most), CPU-heavy tests all of it;
//! the fake-vehicle flights run on tokio's paused clock and need no share.

mod util;

mod bridge_ardupilot;
mod bridge_cli;
mod bridge_e2e;
mod bridge_safety;
mod closed_loop;
mod config_keys;
mod configs;
mod critic_io;
mod delay_loop;
mod faults_delay;
mod faults_delay_models;
mod faults_link;
mod faults_reset;
mod faults_restart;
mod faults_signing;
mod fuzz_flood;
mod fuzz_telemetry;
mod guard;
mod inner_loop;
mod link_budget;
mod other_clients;
mod service;

/// Every `tests/*.rs` is a module here: a file left out would silently never run.
#[test]
fn every_test_file_is_a_module_of_this_binary() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests");
    let this = std::fs::read_to_string(dir.join("tests.rs")).unwrap();
    for e in std::fs::read_dir(&dir).unwrap() {
        let p = e.unwrap().path();
        let Some(stem) = p.file_stem().and_then(|s| s.to_str()) else {
            continue;
        };
        if p.extension().is_some_and(|x| x == "rs") && stem != "tests" {
            assert!(
                this.contains(&format!("\nmod {stem};\n")),
                "tests/{stem}.rs is not a module of tests/tests.rs (add `mod {stem};`)"
            );
        }
    }
}
