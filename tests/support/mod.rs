//! Helpers shared by the end-to-end tests: the real binary, run and checked.
// Each test crate uses its own subset of these helpers.
#![allow(dead_code)]

use std::process::{Command, Output};

pub fn hoi() -> Command {
    Command::new(env!("CARGO_BIN_EXE_hoi"))
}

/// Runs `cmd` and fails the test, with its output, unless it succeeds.
pub fn run_ok(cmd: &mut Command) -> Output {
    let out = cmd.output().expect("hoi runs");
    assert!(
        out.status.success(),
        "{cmd:?} failed:\nstdout: {}\nstderr: {}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

/// Runs `cmd`, expects exit status 1 and no panic; returns standard error.
pub fn run_fails(cmd: &mut Command) -> String {
    let out = cmd.output().expect("hoi runs");
    let err = String::from_utf8_lossy(&out.stderr).into_owned();
    assert_eq!(out.status.code(), Some(1), "{cmd:?}: {err}");
    assert!(!err.contains("panicked"), "{err}");
    err
}

pub fn stdout(o: &Output) -> String {
    String::from_utf8(o.stdout.clone()).unwrap()
}

/// `hoi synth homecare --per-scenario N --seed S --out FILE`.
pub fn synth_homecare(file: &std::path::Path, per_scenario: usize, seed: u64) {
    run_ok(
        hoi()
            .args(["synth", "homecare", "--per-scenario"])
            .arg(per_scenario.to_string())
            .args(["--seed", &seed.to_string(), "--out"])
            .arg(file),
    );
}

/// `hoi synth factory --sequences N --robots 3 --frame-step 3 --seed S --out FILE`.
pub fn synth_factory(file: &std::path::Path, sequences: usize, seed: u64) {
    run_ok(
        hoi()
            .args(["synth", "factory", "--sequences", &sequences.to_string()])
            .args([
                "--robots",
                "3",
                "--frame-step",
                "3",
                "--seed",
                &seed.to_string(),
            ])
            .arg("--out")
            .arg(file),
    );
}

/// `hoi train --quiet` on `data` into `out`, with `config` written beside the
/// run as its config file.
pub fn train_quietly(config: &str, data: &std::path::Path, out: &std::path::Path) {
    let file = out.with_extension("toml");
    std::fs::write(&file, config).unwrap();
    run_ok(
        hoi()
            .args(["train", "--quiet", "--config"])
            .arg(&file)
            .arg("--data")
            .arg(data)
            .arg("--out")
            .arg(out),
    );
}
