//! `hoi train`: a new run, a resumed one, or a trained run taught more
//! classes.

use std::path::PathBuf;

use anyhow::Result;

use super::flags::at_least_one;
use crate::config::{Backend, SplitRule};
use crate::train::{self, TrainOptions};

#[derive(Debug, Clone, clap::Args)]
pub struct TrainArgs {
    /// Config file (TOML); see the README's config reference.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Training data: a canonical CSV file or a seed wide-format folder.
    #[arg(long)]
    data: Option<PathBuf>,
    /// Separate test data (otherwise data.test_fraction of --data).
    #[arg(long)]
    test_data: Option<PathBuf>,
    /// Run directory [default: runs/<config name>].
    #[arg(long)]
    out: Option<PathBuf>,
    /// Epochs in all (train.epochs); with --resume, the run's new total.
    #[arg(long, value_parser = at_least_one)]
    epochs: Option<usize>,
    /// Where to train (train.device): flex (the CPU) or wgpu (a GPU).
    #[arg(long, value_enum)]
    device: Option<Backend>,
    /// The seed of the split, the weights and the batch order (seed).
    #[arg(long)]
    seed: Option<u64>,
    /// How to split (data.split): auto, sample, group or time.
    #[arg(long, value_enum)]
    split: Option<SplitRule>,
    /// Override one config key, as in the file: `--set train.learning_rate=3e-4
    /// --set ecc.widths=[32,64]` (repeatable; checked like the file; the run
    /// stores the resolved config).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    sets: Vec<String>,
    /// Continue the run in DIR from its `last` checkpoint.
    #[arg(long, value_name = "DIR", conflicts_with_all = ["config", "data", "test_data", "out", "seed", "split", "sets"])]
    resume: Option<PathBuf>,
    /// Start from the trained run DIR (its config and best weights) and add the
    /// labels and object classes of --data that it has not seen: the classifier
    /// head grows, the graph layers keep their weights [default --out: DIR-taught].
    #[arg(long, value_name = "DIR", conflicts_with_all = ["config", "resume"], requires = "data")]
    from: Option<PathBuf>,
    /// Replace the run in --out: removes that run's own files, never data and
    /// never a file hoi did not write.
    #[arg(long)]
    force: bool,
    /// Print only errors.
    #[arg(long, short)]
    quiet: bool,
}

pub fn run(a: TrainArgs) -> Result<()> {
    train::interrupt::install();
    train::run(
        &TrainOptions {
            config: a.config,
            data: a.data,
            test_data: a.test_data,
            out: a.out,
            epochs: a.epochs,
            device: a.device,
            seed: a.seed,
            split: a.split,
            sets: a.sets,
            resume: a.resume,
            from: a.from,
            force: a.force,
            quiet: a.quiet,
        },
        crate::models::DISPATCH,
    )?;
    Ok(())
}
