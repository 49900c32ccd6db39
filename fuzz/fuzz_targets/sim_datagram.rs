//! The sim's datagram handling (every command and setpoint path) on arbitrary bytes, on a
//! vehicle flying in OFFBOARD: must never panic, and the state must stay finite.
#![no_main]

use adp_sim::config::{InitialMode, SimConfig};
use adp_sim::vehicle::Vehicle;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let cfg = SimConfig {
        mode: InitialMode::Offboard,
        ..SimConfig::paper()
    };
    let mut v = Vehicle::new(cfg).expect("vehicle");
    // Split the input into up to 8 datagrams at 0xFD bytes, 2 ms apart.
    let mut t = 0.0;
    for chunk in data.split_inclusive(|b| *b == 0xFD).take(8) {
        t += 0.002;
        v.handle_datagram(t, chunk);
    }
    v.tick(t + 0.05);
    let s = v.truth();
    assert!(s.p.iter().chain(s.v.iter()).all(|c| c.is_finite()));
});
