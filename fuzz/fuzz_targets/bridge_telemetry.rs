//! The bridge's receive path on arbitrary bytes: rust-mavlink's frame decoder (any version)
//! → `VehicleFilter` → `messages::decode`. Must never panic.
#![no_main]

use adp_bridge::link::VehicleFilter;
use adp_bridge::link::messages::decode;
use libfuzzer_sys::fuzz_target;
use mavlink::MavlinkReader;
use mavlink::dialects::common::MavMessage;
use mavlink::error::MessageReadError;

fuzz_target!(|data: &[u8]| {
    let mut filter = VehicleFilter::new(None);
    let mut reader = MavlinkReader::new(data);
    for _ in 0..=data.len() {
        match reader.read_any_message::<MavMessage>() {
            Ok((h, m)) => {
                if filter.accept(h.system_id as u8, h.component_id, &m) {
                    let _ = decode(&m);
                }
            }
            Err(MessageReadError::Parse(_)) => {}
            Err(MessageReadError::Io(_)) => break,
        }
    }
});
