//! The command line: argument parsing and dispatch, nothing else. Each
//! subcommand has a file here (`eval.rs`, `ros2.rs`, `robot.rs`, …) with its
//! clap `Args` and a `run` that hands the library plain typed options; no
//! module outside `cli/` imports `cli`, and none derives clap `Args` (value
//! enums such as [`crate::config::Backend`] derive `clap::ValueEnum` where
//! they are defined).

use anyhow::Result;
use clap::{Parser, Subcommand};
use std::ffi::OsString;

use crate::device;

mod ablate;
mod augment;
mod baseline;
mod bench;
mod config;
mod cv;
mod eval;
mod explain;
mod export;
mod flags;
#[cfg(feature = "robot")]
mod fleet;
mod import;
mod infer;
#[cfg(feature = "ros2")]
mod record;
mod report;
#[cfg(feature = "robot")]
mod robot;
#[cfg(feature = "ros2")]
mod ros2;
mod synth;
mod train;

#[derive(Parser, Debug)]
#[command(
    name = "hoi",
    version,
    about = "Recognise what a person is doing from where things are: positional scene graphs and graph neural networks"
)]
pub struct Cli {
    #[command(subcommand)]
    command: Command,
    /// CPU threads to compute on: hoi's fused passes and burn's CPU
    /// backends [default: every core this process may use].
    #[arg(long, global = true, value_parser = clap::value_parser!(u16).range(1..=4096))]
    threads: Option<u16>,
    /// ROS 2's arguments after `--ros-args`, which clap never sees.
    #[arg(skip)]
    ros_args: crate::ros2::ros_args::RosArgs,
}

impl Cli {
    /// The command line, with ROS 2's `--ros-args … [--]` (as `ros2 launch`
    /// appends it) taken off before clap reads the rest; clap's own errors
    /// and `--help` exit as clap makes them.
    pub fn from_args(args: impl IntoIterator<Item = std::ffi::OsString>) -> Result<Self> {
        crate::models::install();
        let (args, ros_args) = crate::ros2::ros_args::split(args)?;
        let mut cli = Cli::parse_from(args);
        cli.ros_args = ros_args;
        Ok(cli)
    }
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Train a model; writes a run directory.
    #[command(after_help = "Example:\n  hoi train --config configs/ecc.toml --set train.epochs=20")]
    Train(train::TrainArgs),
    /// K-fold cross-validation by the data's split rule: each fold's test
    /// accuracy and macro-F1, and their mean ± sd (cv.md, cv.csv).
    #[command(after_help = "Example:\n  hoi cv --config configs/wide.toml --data wide --folds 5")]
    Cv(cv::CvArgs),
    /// The object-set baseline on the test split `hoi train` would make: what
    /// the objects alone, without positions, say.
    #[command(after_help = "Example:\n  hoi baseline --config configs/ecc.toml")]
    Baseline(baseline::BaselineArgs),
    /// The resolved config of a file and --set overrides, or every key's
    /// type, default and meaning.
    #[command(
        after_help = "Example:\n  hoi config show --config configs/ecc.toml --set ecc.widths=[32,64]"
    )]
    Config {
        #[command(subcommand)]
        command: config::ConfigCommand,
    },
    /// One self-contained HTML page of a run: config, data, curves, the test
    /// report, explained graphs or accuracy by robot.
    #[command(after_help = "Example:\n  hoi report --run runs/ecc   # writes runs/ecc/report.html")]
    Report(report::ReportArgs),
    /// Evaluate a run's model on labelled data: accuracy, per-class scores, confusion matrix.
    #[command(
        after_help = "Example:\n  hoi eval --run runs/ecc --data datasets/homecare-fresh.csv"
    )]
    Eval(eval::EvalArgs),
    /// Predict the activity of each graph in a file, or of rows streamed on stdin (`-`).
    #[command(
        after_help = "Example:\n  hoi infer --run runs/ecc --input datasets/homecare-fresh.csv --format jsonl"
    )]
    Infer(infer::InferArgs),
    /// Each object's effect on a prediction: the drop in probability when it is removed.
    #[command(
        after_help = "Example:\n  hoi explain --run runs/ecc --input datasets/homecare-fresh.csv --image s00000"
    )]
    Explain(explain::ExplainArgs),
    /// Write every combination of removable objects of each graph (the seed's augmentation).
    #[command(
        after_help = "Example:\n  hoi augment --input datasets/homecare.csv --out datasets/homecare-aug.csv"
    )]
    Augment(augment::AugmentArgs),
    /// Export a run's weights under PyTorch names, with a JSON model card.
    #[command(after_help = "Example:\n  hoi export --run runs/ecc --out exports/ecc")]
    Export(export::ExportArgs),
    /// Convert a recording to canonical rows.
    #[command(
        after_help = "Example:\n  hoi import rosbag recordings/kitchen --label-topic /activity --out datasets/kitchen.csv"
    )]
    Import {
        #[command(subcommand)]
        kind: import::ImportKind,
    },
    /// Generate a dataset.
    #[command(after_help = "Example:\n  hoi synth homecare --out datasets/homecare.csv")]
    Synth {
        #[command(subcommand)]
        kind: synth::SynthKind,
    },
    /// Table II of the industrial seed on generated data: train and test GCN-GRU
    /// models for robots 1..5 × history T × pose on / off.
    #[command(after_help = "Example:\n  hoi ablate --config configs/ablate.toml")]
    Ablate(ablate::AblateArgs),
    /// Run one robot of a fleet: share GCN embeddings over Zenoh, fuse, predict,
    /// agree; one JSON line per frame.
    #[cfg(feature = "robot")]
    #[command(
        after_help = "Example:\n  hoi robot --run runs/fleet --robot r0 --input datasets/replay.csv --fps 30 --listen tcp/127.0.0.1:17447"
    )]
    Robot(Box<robot::RobotArgs>),
    /// A ROS 2 node: answers each vision_msgs/Detection3DArray with a
    /// vision_msgs/Classification and a JSON line (ecc runs).
    #[cfg(feature = "ros2")]
    #[command(
        after_help = "Example:\n  ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST hoi ros2 --run runs/ecc --detections-topic /detections --answer-topic /activity"
    )]
    Ros2(ros2::Ros2Args),
    /// Record ROS 2 detections (and labels) as canonical rows, resumably.
    #[cfg(feature = "ros2")]
    #[command(
        after_help = "Example:\n  hoi record --out datasets/kitchen.csv --detections-topic /detections --label-topic /activity"
    )]
    Record(record::RecordArgs),
    /// The keys of a fleet that leaves loopback.
    #[cfg(feature = "robot")]
    Fleet {
        #[command(subcommand)]
        kind: fleet::FleetKind,
    },
    /// Measure training and inference speed; prints one JSON line per case.
    #[command(after_help = "Example:\n  hoi bench --case ecc --epochs 3")]
    Bench(bench::BenchArgs),
    /// Print a shell completion script: `hoi completions bash > ~/.local/share/bash-completion/completions/hoi`.
    #[command(after_help = "Example:\n  hoi completions zsh > ~/.zfunc/_hoi")]
    Completions {
        #[arg(value_enum)]
        shell: clap_complete::Shell,
    },
    /// Print the man page (roff): `hoi man > hoi.1; man ./hoi.1`.
    #[command(after_help = "Example:\n  hoi man > hoi.1 && man ./hoi.1")]
    Man,
    #[command(name = device::PROBE_COMMAND, hide = true)]
    ProbeWgpu,
    /// A command this build leaves out (`hoi ros2` built without the `ros2`
    /// feature, as `scripts/demo.sh` builds), so that it is named with the
    /// feature it needs rather than as a typo.
    #[cfg(not(all(feature = "robot", feature = "ros2")))]
    #[command(external_subcommand)]
    LeftOut(Vec<OsString>),
}

/// The refusal of a command this build leaves out, naming the feature that
/// builds it; any other unknown name as clap words it. (Compiled in every
/// build, so that the default build's tests hold it.)
#[cfg_attr(all(feature = "robot", feature = "ros2"), allow(dead_code))]
fn left_out(args: &[OsString]) -> anyhow::Error {
    let name = args
        .first()
        .map(|a| a.to_string_lossy())
        .unwrap_or_default();
    let feature = match &*name {
        "robot" | "fleet" => Some("robot"),
        "ros2" | "record" => Some("ros2"),
        _ => None,
    };
    match feature {
        Some(f) => anyhow::anyhow!(
            "hoi {name}: this build leaves it out (built without the `{f}` feature, as scripts/demo.sh builds for a quick first result); `cargo build --release --locked` builds every command"
        ),
        None => anyhow::anyhow!(
            "unrecognized subcommand '{name}'\n\nUsage: hoi [OPTIONS] <COMMAND>\n\nFor more information, try '--help'."
        ),
    }
}

/// Hands `--ros-args` to the command's ROS 2 node; other commands refuse them.
#[cfg(feature = "ros2")]
fn give_ros_args(command: &mut Command, ros_args: crate::ros2::ros_args::RosArgs) -> Result<()> {
    let node = match command {
        Command::Ros2(opts) => &mut opts.node,
        Command::Record(opts) => &mut opts.node,
        #[cfg(feature = "robot")]
        Command::Robot(opts) if opts.ros2.enabled || opts.ros2.answer_topic.is_some() => {
            &mut opts.ros2.node
        }
        _ => anyhow::bail!(
            "--ros-args is for the ROS 2 nodes: hoi ros2, hoi record and hoi robot --ros2 (or --answer-topic)"
        ),
    };
    node.ros_args = ros_args;
    Ok(())
}

#[cfg(not(feature = "ros2"))]
fn give_ros_args(_: &mut Command, _: crate::ros2::ros_args::RosArgs) -> Result<()> {
    anyhow::bail!("--ros-args: this build has no ROS 2 node (the `ros2` feature)")
}

pub fn run(cli: Cli) -> Result<()> {
    crate::models::install();
    let Cli {
        mut command,
        threads,
        ros_args,
    } = cli;
    if let Some(n) = threads {
        crate::device::set_threads(usize::from(n))?;
    }
    if !ros_args.is_empty() {
        give_ros_args(&mut command, ros_args)?;
    }
    match command {
        Command::Train(args) => train::run(args)?,
        Command::Cv(args) => cv::run(args)?,
        Command::Baseline(args) => baseline::run(args)?,
        Command::Config { command } => config::run(command)?,
        Command::Eval(args) => eval::run(args)?,
        Command::Report(args) => report::run(args)?,
        Command::Infer(args) => infer::run(args)?,
        Command::Export(args) => export::run(args)?,
        Command::Synth { kind } => synth::run(kind)?,
        Command::Import { kind } => import::run(kind)?,
        Command::Bench(args) => bench::run(args)?,
        Command::Ablate(args) => ablate::run(args)?,
        #[cfg(feature = "robot")]
        Command::Robot(args) => robot::run(*args)?,
        #[cfg(feature = "robot")]
        Command::Fleet { kind } => fleet::run(kind)?,
        #[cfg(feature = "ros2")]
        Command::Ros2(args) => ros2::run(args)?,
        #[cfg(feature = "ros2")]
        Command::Record(args) => record::run(args)?,
        Command::Augment(args) => augment::run(args)?,
        Command::Explain(args) => explain::run(args)?,
        Command::Completions { shell } => {
            use clap::CommandFactory;
            clap_complete::generate(shell, &mut Cli::command(), "hoi", &mut std::io::stdout());
        }
        Command::Man => {
            use clap::CommandFactory;
            clap_mangen::Man::new(Cli::command()).render(&mut std::io::stdout())?;
        }
        Command::ProbeWgpu => device::probe_wgpu()?,
        #[cfg(not(all(feature = "robot", feature = "ros2")))]
        Command::LeftOut(args) => return Err(left_out(&args)),
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    /// A build without `robot` or `ros2` (scripts/demo.sh's) names the
    /// feature a left-out command needs; any other name stays clap's
    /// unknown-command error.
    #[test]
    fn a_left_out_command_names_the_feature_that_builds_it() {
        let said = |args: &[&str]| {
            let args: Vec<super::OsString> = args.iter().map(Into::into).collect();
            super::left_out(&args).to_string()
        };
        for (command, feature) in [
            ("ros2", "ros2"),
            ("record", "ros2"),
            ("robot", "robot"),
            ("fleet", "robot"),
        ] {
            let e = said(&[command, "--run", "runs/ecc"]);
            assert!(
                e.starts_with(&format!("hoi {command}: this build leaves it out"))
                    && e.contains(&format!("`{feature}` feature"))
                    && e.contains("cargo build --release --locked"),
                "{e}"
            );
        }
        assert!(said(&["robto"]).starts_with("unrecognized subcommand 'robto'"));
    }
}
