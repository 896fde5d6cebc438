//! The command line: argument parsing and dispatch, nothing else.

use std::path::PathBuf;

use anyhow::Result;
use clap::{Parser, Subcommand};

use crate::config::{Backend, ModelKind};
use crate::data::{self, LabelPolicy};
use crate::eval::Report;
use crate::infer::{self, Format, InferOptions, Predictor};
use crate::synth::factory::{self, FactoryOptions, Starts};
use crate::track::SequenceModel;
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
    /// Table II of the industrial seed on generated data: train and test GCN-GRU
    /// models for robots 1..5 × history T × pose on / off.
    Ablate(crate::ablate::AblateOptions),
    /// Run one robot of a fleet: share GCN embeddings over Zenoh, fuse, predict,
    /// agree; one JSON line per frame.
    #[cfg(feature = "robot")]
    Robot {
        #[command(flatten)]
        opts: crate::robot::RobotOptions,
        #[arg(long, value_enum, default_value = "flex")]
        device: Backend,
    },
    #[cfg(feature = "robot")]
    #[command(name = "__robot-inject", hide = true)]
    RobotInject(crate::robot::InjectOptions),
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
    /// A worker walking to one of four factory stations, seen by 1-5 robots
    /// (the industrial seed): sequences with frame, robot and pose columns.
    Factory {
        #[arg(long)]
        out: PathBuf,
        #[arg(long, default_value_t = 200)]
        sequences: usize,
        /// Robots watching (1-5 in the seed; any number works).
        #[arg(long, default_value_t = 5)]
        robots: usize,
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Seeds where the standing robots are: keep it for a test set of the
        /// same floor.
        #[arg(long, default_value_t = 0)]
        layout_seed: u64,
        /// Robots start anywhere and drive at a constant velocity (the seed's
        /// "real-time" rows).
        #[arg(long)]
        moving_robots: bool,
        /// Start positions: all, or one half of the floor's cells (seen) or the
        /// other (unseen), to hold start positions out of training.
        #[arg(long, value_enum, default_value = "all")]
        starts: Starts,
        /// Keep every k-th frame (1 = 30 fps; 3 = 10 fps, a third of the rows).
        #[arg(long, default_value_t = 1)]
        frame_step: u64,
    },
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
            let report = if infer::model_kind(&run, &checkpoint)? == ModelKind::GcnGru {
                let model = SequenceModel::load(&run, &checkpoint, device)?;
                let camera = model.checkpoint.card.config.camera()?;
                let limits = data::Limits::of(&model.checkpoint.card.config.data);
                let dataset = data::load(&data, LabelPolicy::Required, camera.as_ref(), limits)?;
                let (truth, probs) = model.evaluate(&dataset.graphs, &data)?;
                if truth.is_empty() {
                    anyhow::bail!(
                        "{}: no evaluation windows: the sequences are shorter than the model's {} steps of {} frames",
                        data.display(),
                        model.arch.steps,
                        model.arch.stride
                    );
                }
                Report::from_probabilities(model.labels(), &truth, &probs)
            } else {
                let mut predictor = Predictor::load(&run, &checkpoint, device)?;
                let camera = predictor.checkpoint.card.config.camera()?;
                let limits = data::Limits::of(&predictor.checkpoint.card.config.data);
                let dataset = data::load(&data, LabelPolicy::Required, camera.as_ref(), limits)?;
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
                Report::from_probabilities(&predictor.checkpoint.card.labels, &truth, &probs)
            };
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
            crate::fsutil::write_data(&out, &bytes)?;
            eprintln!(
                "wrote {} graphs ({} per scenario × {}) to {}",
                graphs.len(),
                per_scenario,
                graphs.len() / per_scenario.max(1),
                out.display()
            );
        }
        Command::Synth {
            kind:
                SynthKind::Factory {
                    out,
                    sequences,
                    robots,
                    seed,
                    layout_seed,
                    moving_robots,
                    starts,
                    frame_step,
                },
        } => {
            if robots == 0 || frame_step == 0 {
                anyhow::bail!("--robots and --frame-step must be at least 1");
            }
            let graphs = factory::factory(&FactoryOptions {
                sequences,
                robots,
                seed,
                layout_seed,
                moving: moving_robots,
                starts,
                frame_step,
            });
            let mut bytes = Vec::new();
            data::write_canonical(&mut bytes, &graphs)?;
            crate::fsutil::write_data(&out, &bytes)?;
            eprintln!(
                "wrote {} sequences ({} robot graphs, goals {}) to {}",
                sequences,
                graphs.len(),
                factory::labels().join(", "),
                out.display()
            );
        }
        Command::Bench(opts) => bench::run(&opts)?,
        Command::Ablate(opts) => crate::ablate::run(&opts)?,
        #[cfg(feature = "robot")]
        Command::Robot { opts, device } => crate::robot::run(&opts, device)?,
        #[cfg(feature = "robot")]
        Command::RobotInject(opts) => crate::robot::inject(&opts)?,
        Command::Augment(opts) => crate::augment::run(&opts)?,
        Command::Explain(opts) => crate::explain::run(&opts)?,
        Command::ProbeWgpu => device::probe_wgpu()?,
    }
    Ok(())
}
