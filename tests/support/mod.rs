//! Helpers shared by the end-to-end tests: the real binary, run and checked.
// Each test crate uses its own subset of these helpers.
#![allow(dead_code)]

use std::process::{Command, Output};

pub fn hoi() -> Command {
    Command::new(env!("CARGO_BIN_EXE_hoi"))
}

/// An example of this package run as test support (`examples/NAME.rs`).
pub fn example(name: &str) -> Command {
    Command::new(build_example(name))
}

/// Builds `examples/NAME.rs` at `target/<profile>/examples/NAME`, once per
/// test binary, with the profile and features of the tests (a no-op when it
/// is up to date): `cargo test` builds the examples, a run of one test
/// target (`cargo test --test robot`) does not.
pub fn build_example(name: &str) -> std::path::PathBuf {
    static BUILT: std::sync::Mutex<Vec<String>> = std::sync::Mutex::new(Vec::new());
    let hoi = std::path::Path::new(env!("CARGO_BIN_EXE_hoi"));
    let profile_dir = hoi.parent().expect("the binary's profile folder");
    let path = profile_dir.join("examples").join(name);
    let mut built = BUILT.lock().unwrap_or_else(|e| e.into_inner());
    if !built.iter().any(|b| b == name) {
        let profile = match profile_dir.file_name().and_then(|p| p.to_str()) {
            Some("debug") => "dev",
            Some(p) => p,
            None => panic!("{}: no profile folder", hoi.display()),
        };
        // The tests' own feature set, `default` included (a set that differs
        // in `default` alone would build the library a second time).
        let features: Vec<&str> = [
            ("default", cfg!(feature = "default")),
            ("wgpu", cfg!(feature = "wgpu")),
            ("robot", cfg!(feature = "robot")),
            ("ros2", cfg!(feature = "ros2")),
        ]
        .into_iter()
        .filter_map(|(f, on)| on.then_some(f))
        .collect();
        let mut cargo = Command::new(env!("CARGO"));
        // Not the variables cargo sets for a test (CARGO_PKG_NAME, …): build
        // scripts that watch them (ring's) would see another environment and
        // build again, the library and the tests with them.
        for (var, _) in std::env::vars_os() {
            let var = var.to_string_lossy();
            if var == "OUT_DIR"
                || var == "CARGO_PRIMARY_PACKAGE"
                || var == "CARGO_TARGET_TMPDIR"
                || var == "CARGO_RUSTC_CURRENT_DIR"
                || ["PKG_", "MANIFEST_", "CRATE_", "BIN_", "CFG_", "FEATURE_"]
                    .iter()
                    .any(|p| var.starts_with(&format!("CARGO_{p}")))
            {
                cargo.env_remove(&*var);
            }
        }
        let out = cargo
            .args(["build", "--quiet", "--example", name, "--profile", profile])
            .args(["--no-default-features", "--features", &features.join(",")])
            .arg("--manifest-path")
            .arg(concat!(env!("CARGO_MANIFEST_DIR"), "/Cargo.toml"))
            .arg("--target-dir")
            .arg(profile_dir.parent().expect("the target folder"))
            .output()
            .expect("cargo runs");
        assert!(
            out.status.success(),
            "cargo build --example {name} failed:\n{}",
            String::from_utf8_lossy(&out.stderr)
        );
        built.push(name.to_string());
    }
    path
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
