//! `hoi cv`: K-fold cross-validation into fold run directories.

use std::path::PathBuf;

use anyhow::Result;

use super::flags::at_least_one;
use crate::config::SplitRule;
use crate::train::{self, cv::CvOptions};

#[derive(Debug, Clone, clap::Args)]
pub struct CvArgs {
    /// Config file (TOML), as for `hoi train`.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Data: a canonical CSV file or a seed wide-format folder.
    #[arg(long)]
    data: Option<PathBuf>,
    /// Number of folds (at least 2).
    #[arg(long, default_value_t = 5, value_parser = folds)]
    folds: usize,
    /// Folder for the fold runs and the summary [default: runs/<config name>-cv].
    #[arg(long)]
    out: Option<PathBuf>,
    /// Epochs of each fold's training (train.epochs).
    #[arg(long, value_parser = at_least_one)]
    epochs: Option<usize>,
    /// The seed of the folds, the weights and the batch order (seed).
    #[arg(long)]
    seed: Option<u64>,
    /// How to split into folds (data.split): auto, sample, group or time.
    #[arg(long, value_enum)]
    split: Option<SplitRule>,
    /// Override one config key, as for `hoi train` (repeatable).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    sets: Vec<String>,
    /// Replace the cross-validation already in --out (its fold runs and
    /// summary: hoi's own files, never data or a file hoi did not write).
    #[arg(long, conflicts_with = "resume")]
    force: bool,
    /// Continue the cross-validation in --out: finished folds are kept, an
    /// interrupted fold resumes from its `last` checkpoint, missing ones train.
    #[arg(long)]
    resume: bool,
    /// Print only errors and the summary.
    #[arg(long, short)]
    quiet: bool,
}

/// K of at least 2: one fold trains on the others.
fn folds(text: &str) -> Result<usize, String> {
    match text.parse::<usize>() {
        Ok(k) if k >= 2 => Ok(k),
        _ => Err(format!(
            "expected a whole number of at least 2, found {text:?}"
        )),
    }
}

pub fn run(a: CvArgs) -> Result<()> {
    train::interrupt::install();
    train::cv::run(
        &CvOptions {
            config: a.config,
            data: a.data,
            folds: a.folds,
            out: a.out,
            epochs: a.epochs,
            seed: a.seed,
            split: a.split,
            sets: a.sets,
            force: a.force,
            resume: a.resume,
            quiet: a.quiet,
        },
        crate::models::DISPATCH,
    )
}
