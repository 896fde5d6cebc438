//! `hoi export`: a run's weights under PyTorch names, with a model card.

use std::path::PathBuf;

use anyhow::Result;

#[derive(clap::Args, Debug)]
pub struct ExportArgs {
    #[arg(long)]
    run: PathBuf,
    #[arg(long, value_enum, default_value = "safetensors")]
    format: ExportFormat,
    #[arg(long)]
    out: PathBuf,
    /// Which checkpoint: best, last, or a checkpoint file.
    #[arg(long, default_value = "best", value_name = "best|last|FILE")]
    checkpoint: String,
}

#[derive(Debug, Clone, Copy, clap::ValueEnum)]
enum ExportFormat {
    Safetensors,
}

pub fn run(args: ExportArgs) -> Result<()> {
    let ExportFormat::Safetensors = args.format;
    crate::models::export(&args.run, &args.checkpoint, &args.out)?;
    eprintln!(
        "wrote {}/model.safetensors and model_card.json",
        args.out.display()
    );
    Ok(())
}
