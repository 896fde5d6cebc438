//! The robot wire format (`wire::decode`): any payload is a message or a
//! counted drop reason, never a panic; a message it accepts encodes and decodes
//! to itself.
#![no_main]

use hoi::serve::robot::wire::{self, Expect};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|bytes: &[u8]| {
    let robots = ["r0", "r1", "r2"].map(String::from);
    // What the seeds in fuzz/seeds/wire were written for (`wire::tests`).
    let expect = Expect {
        model: "fuzz-model",
        robots: &robots,
        embedding: 4,
        classes: 3,
        max_feature: None,
    };
    let Ok(message) = wire::decode(bytes, &expect) else {
        return;
    };
    let again = wire::decode(&wire::encode(&message), &expect)
        .unwrap_or_else(|why| panic!("hoi must read the messages it writes: {why:?}"));
    assert_eq!(again, message);
});
