//! `hoi record`: ROS 2 detections (and labels) recorded as canonical rows.

use std::path::PathBuf;

use anyhow::Result;

use super::ros2::NodeArgs;
use crate::ros2::record::{self, RecordOptions};

#[derive(clap::Args, Debug)]
pub struct RecordArgs {
    /// The canonical CSV to write, or to resume.
    #[arg(long)]
    out: PathBuf,
    /// A config whose `[ros2]` section gives the topics, class names and
    /// frame transform (the flags go over it).
    #[arg(long)]
    config: Option<PathBuf>,
    #[command(flatten)]
    pub node: NodeArgs,
    /// std_msgs/String topic of labels [config: ros2.label_topic]; without
    /// one the rows have no label.
    #[arg(long)]
    label_topic: Option<String>,
    /// Name a class id (`--class 47=cup`) over the config's `[ros2] classes`.
    #[arg(long = "class", value_name = "ID=NAME")]
    classes: Vec<String>,
    /// Stop after recording this many graphs [default: until SIGINT / SIGTERM].
    #[arg(long, value_parser = super::flags::at_least_one_u64)]
    max_graphs: Option<u64>,
}

pub fn run(args: RecordArgs) -> Result<()> {
    record::run(&RecordOptions {
        out: args.out,
        config: args.config,
        node: args.node.into(),
        label_topic: args.label_topic,
        classes: args.classes,
        max_graphs: args.max_graphs,
    })
}
