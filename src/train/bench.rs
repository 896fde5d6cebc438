//! The seam of `hoi bench` between the command and the families' own
//! cases (`models/*/bench.rs`): what a case is asked for, and the tools
//! every case measures with. A case times its family's training through
//! the one epoch loop ([`super::time_epochs`]), on the learner `hoi train`
//! builds, so that what is measured is what a user runs.

use std::path::PathBuf;

use anyhow::{Context, Result};

use crate::config::Backend;

/// A family's benchmark: `hoi bench --case NAME` with the family's name
/// ([`crate::models::Family::bench`]). It prints one JSON line, and its
/// ratios to the PyTorch references' lines it is given (`--compare`,
/// already checked to be like with like).
pub type BenchCase = fn(&BenchOptions, &[serde_json::Value]) -> Result<()>;

/// What `hoi bench` is asked for (its flags, in `cli/bench.rs`); every
/// count is at least 1.
#[derive(Debug, Clone)]
pub struct BenchOptions {
    /// Canonical CSV to measure on [default: `synth homecare`, seed 0].
    pub data: Option<PathBuf>,
    /// Training graphs (the rest are the test / inference set).
    pub train: usize,
    pub epochs: usize,
    pub batch: usize,
    /// Single-graph inference calls to time.
    pub calls: usize,
    pub device: Backend,
    /// JSON lines of PyTorch references, to print hoi's ratios to.
    pub compare: Vec<PathBuf>,
    /// A family's name (its case, [`BenchCase`]), `robots` or `live`.
    pub case: String,
    /// Sequences to generate for the gcn-gru case.
    pub sequences: usize,
    /// Fleet sizes of the robots case (2 to 32 each).
    pub fleet: Vec<usize>,
    pub fleet_mode: FleetMode,
}

/// How the robots case's fleet connects (`--fleet-mode`'s help says how;
/// its values carry no doc comment, which clap would add to the help).
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum FleetMode {
    Peer,
    Router,
}

/// What a case's `training` field says it timed.
pub fn training_path(fused: bool) -> &'static str {
    if fused { "fused step" } else { "burn autodiff" }
}

/// The hex SHA-256 of a file's bytes, as scripts/bench/common.py's `sha256`.
pub fn file_sha256(path: &std::path::Path) -> Result<String> {
    let bytes = std::fs::read(path).with_context(|| format!("cannot read {}", path.display()))?;
    Ok(crate::files::sha256_hex(&bytes))
}

/// Sorted measurements and their quantiles.
pub struct Quantiles(Vec<f64>);

impl Quantiles {
    pub fn new(mut values: Vec<f64>) -> Self {
        values.sort_by(f64::total_cmp);
        Self(values)
    }

    /// The `q` quantile (nearest rank), NaN when nothing was measured.
    pub fn at(&self, q: f64) -> f64 {
        let i = ((self.0.len().max(1) as f64 - 1.0) * q).round() as usize;
        self.0.get(i).copied().unwrap_or(f64::NAN)
    }
}

/// A new folder of this benchmark's own under the temp dir (`create_dir`
/// fails on one that exists), so removing it at the end removes only what
/// the benchmark wrote.
pub fn scratch_dir(case: &str) -> Result<PathBuf> {
    let dir = std::env::temp_dir().join(format!(
        "hoi-bench-{case}-{}-{}",
        std::process::id(),
        std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_nanos())
    ));
    std::fs::create_dir(&dir).with_context(|| format!("cannot create {}", dir.display()))?;
    Ok(dir)
}

/// `v` rounded to `digits` decimals, for the JSON lines.
pub fn round(v: f64, digits: i32) -> f64 {
    let m = 10f64.powi(digits);
    (v * m).round() / m
}
