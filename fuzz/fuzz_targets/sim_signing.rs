//! The sim's signature check on arbitrary bytes: nothing can pass without the key (a fuzzer
//! cannot forge SHA-256), nothing panics.
#![no_main]

use adp_sim::signing::{Verifier, parse_key};
use libfuzzer_sys::fuzz_target;

const KEY: &str = "8f3c1a0b5e6d7f8091a2b3c4d5e6f708192a3b4c5d6e7f8091a2b3c4d5e6f7a8";

fuzz_target!(|data: &[u8]| {
    let mut v = Verifier::new(parse_key(KEY, "fuzz").expect("key"));
    assert!(
        v.filter(data).is_empty(),
        "accepted a frame without the key"
    );
    let mut lax = Verifier::new(parse_key(KEY, "fuzz").expect("key")).allowing_unsigned(true);
    let _ = lax.filter(data);
    assert_eq!(lax.stats().accepted, 0);
});
