//! `hoi report`: one self-contained HTML page of a run.

use std::path::PathBuf;

use anyhow::Result;

use crate::config::Backend;

#[derive(clap::Args, Debug)]
pub struct ReportArgs {
    #[arg(long)]
    run: PathBuf,
    /// Where the page goes [default: RUN/report.html].
    #[arg(long)]
    out: Option<PathBuf>,
    #[arg(long, value_enum, default_value = "flex")]
    device: Backend,
}

pub fn run(args: ReportArgs) -> Result<()> {
    let ReportArgs { run, out, device } = args;
    let page = crate::models::report::run_page(&run, device)?;
    let out = out.unwrap_or_else(|| run.join("report.html"));
    crate::files::write_atomic(&out, page.as_bytes())?;
    eprintln!("wrote {}", out.display());
    Ok(())
}
