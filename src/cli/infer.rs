//! `hoi infer`: answers for graphs in a file or streamed on standard input.

use std::path::PathBuf;

use anyhow::Result;

use crate::config::Backend;
use crate::serve::infer::{self, Format, InferOptions};

#[derive(clap::Args, Debug)]
pub struct InferArgs {
    #[arg(long)]
    run: PathBuf,
    /// A canonical CSV file, a seed wide-format folder, or `-` for standard input.
    #[arg(long)]
    input: PathBuf,
    #[arg(long, value_enum, default_value = "csv")]
    format: Format,
    /// Which checkpoint: best, last, or a checkpoint file.
    #[arg(long, default_value = "best", value_name = "best|last|FILE")]
    checkpoint: String,
    #[arg(long, value_enum, default_value = "flex")]
    device: Backend,
    /// With `--input -`: answer a graph once no byte has arrived for this
    /// long, for a source that cannot end its graphs with an empty line.
    #[arg(long, value_name = "MS", value_parser = super::flags::at_least_one_u64)]
    graph_timeout_ms: Option<u64>,
    /// Set a `[smoothing]` key over the run's (`--set smoothing.method=hmm`):
    /// a stream's answers smoothed over time per sample and robot.
    #[arg(long = "set", value_name = "smoothing.KEY=VALUE")]
    sets: Vec<String>,
}

pub fn run(args: InferArgs) -> Result<()> {
    let opts = InferOptions {
        run: args.run,
        input: args.input,
        format: args.format,
        checkpoint: args.checkpoint,
        graph_timeout: args.graph_timeout_ms.map(std::time::Duration::from_millis),
        smoothing: args.sets,
    };
    infer::run(&opts, args.device, &mut std::io::stdout().lock())
}
