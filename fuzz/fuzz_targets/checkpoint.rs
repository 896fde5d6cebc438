//! The checkpoint loader (`checkpoint::from_bytes`: safetensors, the card, its
//! format version and checksum) and the networks built from what it accepts:
//! any bytes give a model or an error, never a panic or an allocation the
//! file's size does not justify.
#![no_main]

use std::path::Path;

use burn::tensor::Device;
use hoi::checkpoint;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|bytes: &[u8]| {
    let Ok(ck) = checkpoint::from_bytes(bytes, Path::new("fuzz.safetensors")) else {
        return;
    };
    let device = Device::flex();
    if ck.card.architecture.ecc().is_ok() {
        let _ = ck.network(&device);
    } else {
        let _ = ck.gcn_gru(&device);
    }
});
