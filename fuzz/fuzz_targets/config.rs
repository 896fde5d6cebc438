//! The config parser (`Config::parse`: TOML, key check, validation): any text
//! gives a config or an error, never a panic; a config it accepts survives
//! `to_toml` (what a run directory and a checkpoint card store) unchanged.
#![no_main]

use hoi::config::Config;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|input: &[u8]| {
    hoi::models::install();
    let Ok(text) = std::str::from_utf8(input) else {
        return;
    };
    let Ok(config) = Config::parse(text) else {
        return;
    };
    let written = config.to_toml();
    let again = Config::parse(&written)
        .unwrap_or_else(|e| panic!("hoi must read the config it writes: {e:#}\n{written}"));
    assert_eq!(again, config);
});
