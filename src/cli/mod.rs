//! The command line: argument parsing and dispatch, nothing else. Each
//! subcommand's arguments live beside it (`eval.rs`, `infer.rs`, …, or in the
//! module that runs it, such as [`crate::train::TrainOptions`]).

use anyhow::Result;
use clap::{Parser, Subcommand};

use crate::train::{self, TrainOptions};
use crate::{bench, device};

mod eval;
mod export;
mod infer;
mod synth;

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
    Eval(eval::EvalArgs),
    /// Predict the activity of each graph in a file, or of rows streamed on stdin (`-`).
    Infer(infer::InferArgs),
    /// Each object's effect on a prediction: the drop in probability when it is removed.
    Explain(crate::models::ecc::explain::ExplainOptions),
    /// Write every combination of removable objects of each graph (the seed's augmentation).
    Augment(crate::data::augment::AugmentOptions),
    /// Export a run's weights under PyTorch names, with a JSON model card.
    Export(export::ExportArgs),
    /// Generate a dataset.
    Synth {
        #[command(subcommand)]
        kind: synth::SynthKind,
    },
    /// Table II of the industrial seed on generated data: train and test GCN-GRU
    /// models for robots 1..5 × history T × pose on / off.
    Ablate(crate::models::gcn_gru::ablate::AblateOptions),
    /// Run one robot of a fleet: share GCN embeddings over Zenoh, fuse, predict,
    /// agree; one JSON line per frame.
    #[cfg(feature = "robot")]
    Robot {
        #[command(flatten)]
        opts: crate::serve::robot::RobotOptions,
        #[arg(long, value_enum, default_value = "flex")]
        device: crate::config::Backend,
    },
    #[cfg(feature = "robot")]
    #[command(name = "__robot-inject", hide = true)]
    RobotInject(crate::serve::robot::InjectOptions),
    /// Measure training and inference speed; prints one JSON line per case.
    Bench(bench::BenchOptions),
    #[command(name = device::PROBE_COMMAND, hide = true)]
    ProbeWgpu,
}

pub fn run(cli: Cli) -> Result<()> {
    match cli.command {
        Command::Train(opts) => {
            train::run(&opts)?;
        }
        Command::Eval(args) => eval::run(args)?,
        Command::Infer(args) => infer::run(args)?,
        Command::Export(args) => export::run(args)?,
        Command::Synth { kind } => synth::run(kind)?,
        Command::Bench(opts) => bench::run(&opts)?,
        Command::Ablate(opts) => crate::models::gcn_gru::ablate::run(&opts)?,
        #[cfg(feature = "robot")]
        Command::Robot { opts, device } => crate::serve::robot::run(&opts, device)?,
        #[cfg(feature = "robot")]
        Command::RobotInject(opts) => crate::serve::robot::inject(&opts)?,
        Command::Augment(opts) => crate::data::augment::run(&opts)?,
        Command::Explain(opts) => crate::models::ecc::explain::run(&opts)?,
        Command::ProbeWgpu => device::probe_wgpu()?,
    }
    Ok(())
}
