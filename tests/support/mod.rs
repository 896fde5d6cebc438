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
