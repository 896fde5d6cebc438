//! `hoi baseline`: what the objects alone, without positions, say.

use std::path::PathBuf;

use anyhow::Result;

#[derive(clap::Args, Debug)]
pub struct BaselineArgs {
    #[arg(long)]
    config: Option<PathBuf>,
    #[arg(long)]
    data: Option<PathBuf>,
}

pub fn run(args: BaselineArgs) -> Result<()> {
    println!(
        "{}",
        crate::eval::baseline(args.config.as_deref(), args.data.as_deref())?
    );
    Ok(())
}
