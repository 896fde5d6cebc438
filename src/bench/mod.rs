//! `hoi bench`: speed measurements, one JSON line per case. The `ecc` case
//! measures the seed's ECC architecture on `synth homecare` data the way the
//! PyTorch Geometric reference (`scripts/bench/pyg_ecc.py`) measures it, so
//! that the two print comparable JSON lines; with `--compare FILE` (the
//! reference's JSON line) it also prints the ratios, which travel between
//! machines better than the absolute numbers.
//!
//! One file per case. The model cases (`ecc.rs`, `gcn_gru.rs`) name their
//! model: each times that model's own paths (ECC's tensor, host and fused
//! passes against the references, GCN-GRU's tracker), on the learner `hoi
//! train` builds, through the one epoch loop (`train::time_epochs`). The
//! `robots.rs` and `live.rs` cases train through [`crate::train::train_config`],
//! with the families the layer above gives it ([`crate::models::DISPATCH`]).
//! A new model family needs no change here unless it wants a case of its own.

use std::path::PathBuf;

use anyhow::{Context, Result, bail};

use crate::config::Backend;
// Where `ecc.rs` and `gcn_gru.rs` take it from (a robot reports it too).
pub use crate::device::peak_rss_mb;

mod ecc;
mod gcn_gru;
mod live;
mod robots;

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
    pub case: BenchCase,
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

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum BenchCase {
    Ecc,
    GcnGru,
    /// 2-5 `hoi robot` processes on loopback: publish-to-consensus latency.
    Robots,
    /// `hoi infer --input -` through a real pipe: last byte of a graph in →
    /// its answer out, for each way a graph can end, at 2, 10 and 30 graphs/s.
    Live,
}

/// The JSON line a PyTorch reference printed (`--compare`), read before any
/// measuring so that a wrong path fails at once.
fn read_reference(path: &std::path::Path) -> Result<serde_json::Value> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?;
    serde_json::from_str(text.lines().last().unwrap_or("")).with_context(|| {
        format!(
            "{}: expected the JSON line scripts/bench/pyg_ecc.py or torch_ecc.py prints",
            path.display()
        )
    })
}

pub fn run(opts: &BenchOptions) -> Result<()> {
    // epochs, batch, calls, train and sequences are at least 1 (BenchOptions).
    let references = opts
        .compare
        .iter()
        .map(|p| read_reference(p).and_then(|r| like_with_like(p, &r, opts).map(|()| r)))
        .collect::<Result<Vec<_>>>()?;
    match opts.case {
        BenchCase::GcnGru => gcn_gru::run(opts),
        BenchCase::Robots => robots::run(opts),
        BenchCase::Live => live::run(),
        BenchCase::Ecc => ecc::run(opts, &references),
    }
}

/// Refuses a reference measured on another thread count, batch, split or
/// data file than this run's: its ratios would compare unlike with unlike. A
/// key the reference does not print is not checked; the references of
/// scripts/bench/ print them all, the data file as `data_sha256`.
fn like_with_like(
    path: &std::path::Path,
    reference: &serde_json::Value,
    opts: &BenchOptions,
) -> Result<()> {
    let threads = crate::device::threads() as u64;
    let test = |key: &str, ours: u64, flag: &str| -> Result<()> {
        match reference.get(key).and_then(serde_json::Value::as_u64) {
            Some(theirs) if theirs != ours => bail!(
                "{}: the reference ran with {key} = {theirs}, this run with {ours}: ratios between them would compare unlike with unlike; pass {flag} {theirs} (or rerun the reference with {ours})",
                path.display()
            ),
            _ => Ok(()),
        }
    };
    test("threads", threads, "--threads")?;
    test("batch", opts.batch as u64, "--batch")?;
    test("train_graphs", opts.train as u64, "--train")?;
    let Some(theirs) = reference
        .get("data_sha256")
        .and_then(serde_json::Value::as_str)
    else {
        return Ok(());
    };
    let ours = match &opts.data {
        Some(data) => file_sha256(data)?,
        None => bail!(
            "{}: the reference ran on a data file (sha256 {theirs}), this run on generated graphs: pass --data with the reference's file",
            path.display()
        ),
    };
    if ours != theirs {
        bail!(
            "{}: the reference ran on a data file with sha256 {theirs}, this run's --data has sha256 {ours}: ratios between them would compare unlike with unlike; pass the reference's file",
            path.display()
        );
    }
    Ok(())
}

/// The hex SHA-256 of a file's bytes, as scripts/bench/common.py's `sha256`.
fn file_sha256(path: &std::path::Path) -> Result<String> {
    let bytes = std::fs::read(path).with_context(|| format!("cannot read {}", path.display()))?;
    Ok(crate::files::sha256_hex(&bytes))
}

/// Sorted measurements and their quantiles.
struct Quantiles(Vec<f64>);

impl Quantiles {
    fn new(mut values: Vec<f64>) -> Self {
        values.sort_by(f64::total_cmp);
        Self(values)
    }

    /// The `q` quantile (nearest rank), NaN when nothing was measured.
    fn at(&self, q: f64) -> f64 {
        let i = ((self.0.len().max(1) as f64 - 1.0) * q).round() as usize;
        self.0.get(i).copied().unwrap_or(f64::NAN)
    }
}

/// A new folder of this benchmark's own under the temp dir (`create_dir`
/// fails on one that exists), so removing it at the end removes only what
/// the benchmark wrote.
fn scratch_dir(case: &str) -> Result<PathBuf> {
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

fn round(v: f64, digits: i32) -> f64 {
    let m = 10f64.powi(digits);
    (v * m).round() / m
}
