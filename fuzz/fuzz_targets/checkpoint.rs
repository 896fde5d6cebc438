//! The checkpoint loader (`checkpoint::from_bytes`: safetensors, the card, its
//! format version and checksum) and the networks built from what it accepts:
//! any bytes give a model or an error, never a panic or an allocation the
//! file's size does not justify.
#![no_main]

use std::path::Path;

use hoi::checkpoint;
use hoi::config::Backend;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|bytes: &[u8]| {
    hoi::models::install();
    let Ok(ck) = checkpoint::from_bytes(
        bytes,
        Path::new("fuzz.safetensors"),
        hoi::models::check_architecture,
    ) else {
        return;
    };
    let _ = hoi::models::family(ck.card.config.model).load(ck, Backend::Flex);
});
