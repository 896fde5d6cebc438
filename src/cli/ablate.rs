//! `hoi ablate`: the industrial seed's Table II on generated data.

use std::path::PathBuf;

use anyhow::Result;

use super::flags::{at_least_one, at_least_one_u64};
use crate::models::gcn_gru::ablate::{self, AblateOptions};

#[derive(Debug, Clone, clap::Args)]
pub struct AblateArgs {
    /// A gcn-gru config (its data.path is replaced by the generated data).
    #[arg(long)]
    config: PathBuf,
    /// Use this sequence file instead of generating one.
    #[arg(long)]
    data: Option<PathBuf>,
    /// Where the runs, the data and the tables go.
    #[arg(long, default_value = "runs/ablate")]
    out: PathBuf,
    /// Generated training sequences (without --data).
    #[arg(long, default_value_t = 300, value_parser = at_least_one)]
    sequences: usize,
    /// Generated test sequences (another seed, the same floor layout): one
    /// test set for every cell, larger than a split would give.
    #[arg(long, default_value_t = 300, value_parser = at_least_one)]
    test_sequences: usize,
    /// Keep every k-th generated frame (3 = 10 fps).
    #[arg(long, default_value_t = 3, value_parser = at_least_one_u64)]
    frame_step: u64,
    /// Up to this many robots.
    #[arg(long, default_value_t = 5, value_parser = at_least_one)]
    robots: usize,
    /// The histories T to compare.
    #[arg(long, value_delimiter = ',', default_value = "1,2,3")]
    histories: Vec<usize>,
    /// Epochs per run (default: the config's).
    #[arg(long, value_parser = at_least_one)]
    epochs: Option<usize>,
    #[arg(long, short)]
    quiet: bool,
}

pub fn run(a: AblateArgs) -> Result<()> {
    ablate::run(&AblateOptions {
        config: a.config,
        data: a.data,
        out: a.out,
        sequences: a.sequences,
        test_sequences: a.test_sequences,
        frame_step: a.frame_step,
        robots: a.robots,
        histories: a.histories,
        epochs: a.epochs,
        quiet: a.quiet,
    })
}
