//! `hoi ablate`: the industrial seed's Table II on generated data
//! (`--case table-ii`), or what the body adds to a scene-graph model
//! (`--case skeleton`).

use std::path::PathBuf;

use anyhow::Result;

use super::flags::{at_least_one, at_least_one_u64};
use crate::models::gcn_gru::ablate::{self, AblateOptions};
use crate::models::scene::ablate::{self as skeleton, SkeletonOptions};

/// What `hoi ablate` compares.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum AblateCase {
    /// The multi-robot seed's Table II: robots sharing, history T and pose
    /// (a gcn-gru config).
    TableIi,
    /// Objects only / + face / + skeleton / all three on one split of
    /// `synth homecare --skeleton` scenes (an ecc or gat config).
    Skeleton,
}

#[derive(Debug, Clone, clap::Args)]
pub struct AblateArgs {
    /// What to compare.
    #[arg(long, value_enum, default_value = "table-ii")]
    case: AblateCase,
    /// A gcn-gru config (table-ii) or an ecc / gat config (skeleton); its
    /// data.path is replaced by the generated data.
    #[arg(long)]
    config: PathBuf,
    /// Use this file (sequences, or scenes with keypoints) instead of
    /// generating one.
    #[arg(long)]
    data: Option<PathBuf>,
    /// Where the runs, the data and the tables go.
    #[arg(long, default_value = "runs/ablate")]
    out: PathBuf,
    /// skeleton: generated scenes per scenario of each activity (without --data).
    #[arg(long, default_value_t = 300, value_parser = at_least_one)]
    per_scenario: usize,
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
    if a.case == AblateCase::Skeleton {
        return skeleton::run(&SkeletonOptions {
            config: a.config,
            data: a.data,
            out: a.out,
            per_scenario: a.per_scenario,
            epochs: a.epochs,
            quiet: a.quiet,
        });
    }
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
