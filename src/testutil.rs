//! A temporary directory removed on drop, for unit tests (std only: the tests
//! build with exactly the features of the binary, so CI compiles burn once).

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};

pub(crate) struct TempDir(PathBuf);

static NEXT: AtomicUsize = AtomicUsize::new(0);

pub(crate) fn tempdir() -> TempDir {
    let n = NEXT.fetch_add(1, Ordering::Relaxed);
    let dir = std::env::temp_dir().join(format!("hoi-test-{}-{n}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("create a temporary directory");
    TempDir(dir)
}

impl TempDir {
    pub fn path(&self) -> &Path {
        &self.0
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// The proptest settings of hoi's property tests: `cases` cases, drawn from a
/// fixed seed under `CI` (so a CI run passes or fails on the code, never on
/// the draw) and from a fresh one elsewhere (so local runs keep exploring;
/// failures are kept in `proptest-regressions/` and replayed first).
/// `HOI_PROPTEST_SCALE=K` runs K times the cases, for a soak run that counts
/// rare failures (`HOI_PROPTEST_SCALE=1000 cargo test --release --lib` is
/// 1000 fresh-seed runs of each property).
#[allow(dead_code)]
pub(crate) fn proptest_config(cases: u32) -> proptest::test_runner::Config {
    let scale = std::env::var("HOI_PROPTEST_SCALE")
        .ok()
        .and_then(|s| s.parse::<u32>().ok())
        .unwrap_or(1)
        .max(1);
    let mut config = proptest::test_runner::Config::with_cases(cases.saturating_mul(scale));
    config.max_global_rejects = config.max_global_rejects.saturating_mul(scale);
    if std::env::var_os("CI").is_some() {
        config.rng_seed = proptest::test_runner::RngSeed::Fixed(0x686f_6900);
    }
    config
}
