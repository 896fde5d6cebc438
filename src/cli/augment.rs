//! `hoi augment`: every combination of removable objects of each graph.

use std::path::PathBuf;

use anyhow::Result;

use crate::config::Config;
use crate::data::LabelPolicy;
use crate::data::augment::{self, AugmentOptions};

#[derive(clap::Args, Debug, Clone)]
pub struct AugmentArgs {
    /// A canonical CSV file or a seed wide-format folder.
    #[arg(long)]
    input: PathBuf,
    /// The expanded canonical CSV.
    #[arg(long)]
    out: PathBuf,
    /// Config giving data.anchor, augment.removable and data.min_nodes.
    #[arg(long)]
    config: Option<PathBuf>,
}

pub fn run(a: AugmentArgs) -> Result<()> {
    let config = match &a.config {
        Some(p) => Config::load(p)?,
        None => Config::default(),
    };
    let dataset = config.load_data(&a.input, LabelPolicy::Required)?;
    augment::run(
        &dataset,
        &AugmentOptions {
            input: a.input,
            out: a.out,
            removal: config.removal(),
            max_rows: config.data.max_rows,
            defaults: a.config.is_none(),
        },
    )
}
