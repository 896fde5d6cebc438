//! `hoi eval`: a run's model on labelled data.

use std::path::PathBuf;

use anyhow::Result;

use crate::config::Backend;

#[derive(clap::Args, Debug)]
pub struct EvalArgs {
    #[arg(long)]
    run: PathBuf,
    #[arg(long)]
    data: PathBuf,
    /// Print one JSON object on standard output instead of the table.
    #[arg(long)]
    json: bool,
    /// Where to write confusion.csv / report.json / confusion.svg [default: RUN/eval/<data name>].
    #[arg(long)]
    out: Option<PathBuf>,
    /// Which checkpoint: best, last, or a checkpoint file.
    #[arg(long, default_value = "best", value_name = "best|last|FILE")]
    checkpoint: String,
    /// Also write report.html: one self-contained page of the evaluation.
    #[arg(long)]
    html: bool,
    #[arg(long, value_enum, default_value = "flex")]
    device: Backend,
}

pub fn run(args: EvalArgs) -> Result<()> {
    let EvalArgs {
        run,
        data,
        json,
        out,
        checkpoint,
        html,
        device,
    } = args;
    let report = crate::eval::evaluate(&run, &checkpoint, &data, device)?;
    let stem = data
        .file_stem()
        .and_then(|s| s.to_str())
        .unwrap_or("data")
        .to_string();
    let dir = out.unwrap_or_else(|| run.join("eval").join(&stem));
    let mut written = report.write(&dir, &format!("{stem} ({})", report.examples()))?;
    if html {
        let title = format!("hoi eval: {} on {}", run.display(), data.display());
        let sections = crate::report::html::report_sections(&report, &stem);
        let page = crate::report::html::page(&title, &sections);
        crate::files::write_atomic(&dir.join("report.html"), page.as_bytes())?;
        written.push("report.html");
    }
    if json {
        println!("{}", serde_json::to_string(&report)?);
    } else {
        print!("{}", report.table());
    }
    eprintln!("\nwrote {}/{}", dir.display(), written.join(", "));
    Ok(())
}
