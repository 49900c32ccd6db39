//! The bridge's receive path on arbitrary datagrams: `link::parser::parse_datagram` (its UDP
//! transport's frame walker: v1 + v2, signed or not, with and without a key) →
//! `VehicleFilter` → `messages::decode`, plus the vehicle clock on every position. Must never
//! panic, and every frame must come out as a message or a counted rejection.
#![no_main]

use adp_bridge::link::{Discovery, VehicleFilter};
use adp_bridge::link::clock::VehicleClock;
use adp_bridge::link::messages::{Telemetry, decode};
use adp_bridge::link::parser::{Inbound, parse_datagram};
use libfuzzer_sys::fuzz_target;
use mavlink::{SigningConfig, SigningData};

fuzz_target!(|data: &[u8]| {
    let signing = SigningData::from_config(SigningConfig::new([7; 32], 1, true, false));
    for (s, require) in [(None, false), (Some(&signing), true), (Some(&signing), false)] {
        let mut filter = VehicleFilter::new(None, Discovery::default());
        let mut clock = VehicleClock::default();
        let mut events = 0usize;
        parse_datagram(data, s, require, |r| {
            events += 1;
            let now = events as f64 * 0.5; // discovery decides within the datagram too
            if let Ok((h, Inbound::Mav(m))) = r
                && let Ok(sysid) = u8::try_from(h.system_id)
                && filter.accept(sysid, h.component_id, &m, now)
                && let Some(Telemetry::Position { time_boot_ms, .. }) = decode(&m)
            {
                let _ = clock.observe(time_boot_ms);
            }
        });
        // Each output consumes at least one byte.
        assert!(events <= data.len());
    }
});
