//! `hoi bench`: speed measurements, one JSON line per case. The `ecc` case
//! measures the seed's ECC architecture on `synth homecare` data the way the
//! PyTorch Geometric reference (`scripts/bench/pyg_ecc.py`) measures it, so
//! that the two print comparable JSON lines; with `--compare FILE` (the
//! reference's JSON line) it also prints the ratios, which travel between
//! machines better than the absolute numbers.
//!
//! A model family's case lives in its folder (`models/ecc/bench.rs`,
//! `models/gcn_gru/bench.rs`; [`crate::models::Family::bench`]): each times
//! that model's own paths (ECC's tensor, host and fused passes against the
//! references, GCN-GRU's tracker), on the learner `hoi train` builds,
//! through the one epoch loop. `--case` takes a family's name. The fleet's
//! and the live stream's cases are here (`robots.rs`, `live.rs`): they
//! train through [`crate::train::train_config`] with the families the layer
//! above gives it ([`crate::models::DISPATCH`]). So this module names no
//! model, and a new family's case is one method of its own.

use anyhow::{Context, Result, bail};

use crate::train::bench::file_sha256;
pub use crate::train::bench::{BenchOptions, FleetMode};

mod live;
mod robots;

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
    match opts.case.as_str() {
        "robots" => robots::run(opts),
        "live" => live::run(),
        name => match crate::models::FAMILIES
            .iter()
            .find(|f| f.name() == name)
            .and_then(|f| f.bench())
        {
            Some(case) => case(opts, &references),
            None => bail!("--case {name}: expected one of {}", cases().join(", ")),
        },
    }
}

/// Every case `--case` takes: each family's that has one, in the order
/// of their list, then the fleet's and the live stream's.
pub fn cases() -> Vec<&'static str> {
    crate::models::FAMILIES
        .iter()
        .filter(|f| f.bench().is_some())
        .map(|f| f.name())
        .chain(["robots", "live"])
        .collect()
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
