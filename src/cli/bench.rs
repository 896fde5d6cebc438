//! `hoi bench`: training and inference speed, one JSON line per case.

use std::path::PathBuf;

use anyhow::Result;

use super::flags::at_least_one;
use crate::bench::{self, BenchOptions, FleetMode};
use crate::config::Backend;

#[derive(clap::Args, Debug, Clone)]
pub struct BenchArgs {
    /// Canonical CSV to measure on [default: `synth homecare` with seed 0, 6000 graphs].
    #[arg(long)]
    data: Option<PathBuf>,
    /// Training graphs (the rest are the test / inference set).
    #[arg(long, default_value_t = 4000, value_parser = at_least_one)]
    train: usize,
    #[arg(long, default_value_t = 3, value_parser = at_least_one)]
    epochs: usize,
    #[arg(long, default_value_t = 1000, value_parser = at_least_one)]
    batch: usize,
    /// Single-graph inference calls to time.
    #[arg(long, default_value_t = 500, value_parser = at_least_one)]
    calls: usize,
    #[arg(long, value_enum, default_value = "flex")]
    device: Backend,
    /// A JSON line printed by a PyTorch reference (`scripts/bench/pyg_ecc.py`,
    /// `scripts/bench/torch_ecc.py`), to print hoi's ratios to it; once per reference.
    #[arg(long)]
    compare: Vec<PathBuf>,
    /// `ecc` (the homecare seed's model), `gcn-gru` (the industrial seed's, on
    /// `synth factory` data with 5 robots unless --data is given), `robots`
    /// (2-5 `hoi robot` processes on loopback: publish-to-consensus latency) or
    /// `live` (`hoi infer --input -` through a pipe: a graph's last byte in to
    /// its answer out).
    #[arg(long, default_value = "ecc", value_parser = clap::builder::PossibleValuesParser::new(bench::cases()))]
    case: String,
    /// Sequences to generate for the gcn-gru case.
    #[arg(long, default_value_t = 200, value_parser = at_least_one)]
    sequences: usize,
    /// Fleet sizes of the robots case.
    #[arg(long, value_delimiter = ',', default_value = "2,3,4,5", value_parser = fleet_size)]
    fleet: Vec<usize>,
    /// How the robots case's fleet connects: `peer` (every robot to every
    /// other) or `router` (robot 0's session routes, the others are its
    /// clients).
    #[arg(long, value_enum, default_value = "peer")]
    fleet_mode: FleetMode,
}

/// 2 to 32 robots: a fleet of one shares nothing.
fn fleet_size(text: &str) -> Result<usize, String> {
    match text.parse::<usize>() {
        Ok(n) if (2..=32).contains(&n) => Ok(n),
        _ => Err(format!(
            "expected a fleet of 2 to 32 robots, found {text:?}"
        )),
    }
}

pub fn run(a: BenchArgs) -> Result<()> {
    bench::run(&BenchOptions {
        data: a.data,
        train: a.train,
        epochs: a.epochs,
        batch: a.batch,
        calls: a.calls,
        device: a.device,
        compare: a.compare,
        case: a.case,
        sequences: a.sequences,
        fleet: a.fleet,
        fleet_mode: a.fleet_mode,
    })
}
