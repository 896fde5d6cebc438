//! The command line: argument parsing and dispatch, nothing else.

use std::path::PathBuf;

use anyhow::Result;
use clap::{Parser, Subcommand};

use crate::config::Backend;
use crate::data::{self, LabelPolicy};
use crate::eval::Report;
use crate::infer::{self, Format, InferOptions, Predictor};
use crate::train::{self, TrainOptions};
use crate::{bench, device, export, synth};

#[derive(Parser, Debug)]
#[command(
    name = "hoi",
    version,
    about = "Recognise what a person is doing from where things are: positional scene graphs and graph neural networks"
)]
pub struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Train a model; writes a run directory.
    Train(TrainOptions),
    /// Evaluate a run's model on labelled data: accuracy, per-class scores, confusion matrix.
    Eval {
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
        #[arg(long, default_value = "best")]
        checkpoint: String,
        #[arg(long, value_enum, default_value = "flex")]
        device: Backend,
    },
    /// Predict the activity of each graph in a file, or of rows streamed on stdin (`-`).
    Infer {
        #[arg(long)]
        run: PathBuf,
        /// A canonical CSV file, a seed wide-format folder, or `-` for standard input.
        #[arg(long)]
        input: PathBuf,
        #[arg(long, value_enum, default_value = "csv")]
        format: Format,
        #[arg(long, default_value = "best")]
        checkpoint: String,
        #[arg(long, value_enum, default_value = "flex")]
        device: Backend,
    },
    /// Each object's effect on a prediction: the drop in probability when it is removed.
    Explain(crate::explain::ExplainOptions),
    /// Write every combination of removable objects of each graph (the seed's augmentation).
    Augment(crate::augment::AugmentOptions),
    /// Export a run's weights under PyTorch names, with a JSON model card.
    Export {
        #[arg(long)]
        run: PathBuf,
        #[arg(long, default_value = "safetensors")]
        format: ExportFormat,
        #[arg(long)]
        out: PathBuf,
        #[arg(long, default_value = "best")]
        checkpoint: String,
    },
    /// Generate a dataset.
    Synth {
        #[command(subcommand)]
        kind: SynthKind,
    },
    /// Measure training and inference speed; prints one JSON line per case.
    Bench(bench::BenchOptions),
    #[command(name = device::PROBE_COMMAND, hide = true)]
    ProbeWgpu,
}

#[derive(Debug, Clone, Copy, clap::ValueEnum)]
enum ExportFormat {
    Safetensors,
}

#[derive(Subcommand, Debug)]
enum SynthKind {
    /// Homecare scenes after the seed's Table 1 (eating / reading / working).
    Homecare {
        #[arg(long)]
        out: PathBuf,
        #[arg(long, default_value_t = 1000)]
        per_scenario: usize,
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Comma-separated activities: eating, reading, working (Table 1), studying.
        #[arg(long, value_delimiter = ',', default_value = "eating,reading,working")]
        activities: Vec<String>,
    },
}

pub fn run(cli: Cli) -> Result<()> {
    match cli.command {
        Command::Train(opts) => {
            train::run(&opts)?;
        }
        Command::Eval {
            run,
            data,
            json,
            out,
            checkpoint,
            device,
        } => {
            let mut predictor = Predictor::load(&run, &checkpoint, device)?;
            let camera = predictor.checkpoint.card.config.camera()?;
            let dataset = data::load(&data, LabelPolicy::Required, camera.as_ref())?;
            predictor.learn_classes(&dataset.graphs)?;
            let encoder = predictor.encoder();
            let graphs = dataset
                .graphs
                .iter()
                .map(|g| encoder.encode(g, &data))
                .collect::<Result<Vec<_>, _>>()?;
            let probs = predictor.predict(&graphs);
            let truth: Vec<usize> = graphs
                .iter()
                .map(|g| g.label.expect("labels required"))
                .collect();
            let report =
                Report::from_probabilities(&predictor.checkpoint.card.labels, &truth, &probs);
            let stem = data
                .file_stem()
                .and_then(|s| s.to_str())
                .unwrap_or("data")
                .to_string();
            let dir = out.unwrap_or_else(|| run.join("eval").join(&stem));
            report.write(&dir, &format!("{stem} ({} graphs)", report.graphs))?;
            if json {
                println!("{}", serde_json::to_string(&report)?);
            } else {
                print!("{}", report.table());
                eprintln!(
                    "\nwrote {}/confusion.csv, report.json, confusion.svg",
                    dir.display()
                );
            }
        }
        Command::Infer {
            run,
            input,
            format,
            checkpoint,
            device,
        } => {
            let opts = InferOptions {
                run,
                input,
                format,
                checkpoint,
            };
            infer::run(&opts, device, &mut std::io::stdout().lock())?;
        }
        Command::Export {
            run,
            format: ExportFormat::Safetensors,
            out,
            checkpoint,
        } => {
            export::run(&run, &checkpoint, &out)?;
            eprintln!(
                "wrote {}/model.safetensors and model_card.json",
                out.display()
            );
        }
        Command::Synth {
            kind:
                SynthKind::Homecare {
                    out,
                    per_scenario,
                    seed,
                    activities,
                },
        } => {
            let names: Vec<&str> = activities.iter().map(String::as_str).collect();
            let graphs = synth::homecare_of(&names, per_scenario, seed)?;
            let mut bytes = Vec::new();
            data::write_canonical(&mut bytes, &graphs)?;
            crate::fsutil::write_atomic(&out, &bytes)?;
            eprintln!(
                "wrote {} graphs ({} per scenario × {}) to {}",
                graphs.len(),
                per_scenario,
                graphs.len() / per_scenario.max(1),
                out.display()
            );
        }
        Command::Bench(opts) => bench::run(&opts)?,
        Command::Augment(opts) => crate::augment::run(&opts)?,
        Command::Explain(opts) => crate::explain::run(&opts)?,
        Command::ProbeWgpu => device::probe_wgpu()?,
    }
    Ok(())
}
