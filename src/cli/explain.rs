//! `hoi explain`: each object's effect on a prediction.

use std::path::PathBuf;

use anyhow::Result;

use crate::config::Backend;
use crate::models::scene::explain::{self, ExplainOptions};

#[derive(clap::Args, Debug, Clone)]
pub struct ExplainArgs {
    #[arg(long)]
    run: PathBuf,
    /// A canonical CSV file or a seed wide-format folder.
    #[arg(long)]
    input: PathBuf,
    /// One JSON object per graph instead of tables.
    #[arg(long)]
    json: bool,
    /// Draw the graph of this sample (its first frame / robot) as an SVG image.
    #[arg(long, value_name = "SAMPLE")]
    image: Option<String>,
    /// Where the image goes [default: RUN/explain/<sample>.svg].
    #[arg(long, requires = "image")]
    image_out: Option<PathBuf>,
    /// Which checkpoint: best, last, or a checkpoint file.
    #[arg(long, default_value = "best", value_name = "best|last|FILE")]
    checkpoint: String,
    #[arg(long, value_enum, default_value = "flex")]
    device: Backend,
}

pub fn run(a: ExplainArgs) -> Result<()> {
    explain::run(&ExplainOptions {
        run: a.run,
        input: a.input,
        json: a.json,
        image: a.image,
        image_out: a.image_out,
        checkpoint: a.checkpoint,
        device: a.device,
    })
}
