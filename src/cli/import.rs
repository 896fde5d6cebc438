//! `hoi import rosbag`: a recording converted to canonical rows.

use std::path::PathBuf;

use anyhow::Result;
use clap::Subcommand;

use crate::ros2::bag::{self, ImportOptions};

#[derive(Subcommand, Debug)]
pub enum ImportKind {
    /// A ROS 2 bag (rosbag2, MCAP storage): one graph per
    /// vision_msgs/Detection3DArray message, labels from a std_msgs/String topic.
    #[command(
        after_help = "Example:\n  hoi import rosbag recordings/kitchen --label-topic /activity --out datasets/kitchen.csv"
    )]
    Rosbag(RosbagArgs),
}

#[derive(clap::Args, Debug, Clone)]
pub struct RosbagArgs {
    /// A rosbag2 folder (metadata.yaml and .mcap or .db3 files) or one .mcap
    /// or .db3 file (`*.mcap.zstd` too: a file-compressed bag).
    bag: PathBuf,
    /// The canonical CSV to write.
    #[arg(long)]
    out: PathBuf,
    /// Detections topic [default: every Detection3DArray topic of the bag].
    #[arg(long)]
    topic: Option<String>,
    /// A std_msgs/String topic whose latest message labels the detections
    /// after it (detections before the first label are counted and skipped).
    #[arg(long)]
    label_topic: Option<String>,
    /// Name a class id (`--class 47=cup`); ids without a name keep their id.
    #[arg(long = "class", value_name = "ID=NAME")]
    classes: Vec<String>,
    /// A config whose `[ros2]` section gives the class names, the frame
    /// transform and the label topic (the flags above go over it).
    #[arg(long)]
    config: Option<PathBuf>,
}

pub fn run(kind: ImportKind) -> Result<()> {
    match kind {
        ImportKind::Rosbag(a) => bag::run(&ImportOptions {
            bag: a.bag,
            out: a.out,
            topic: a.topic,
            label_topic: a.label_topic,
            classes: a.classes,
            config: a.config,
        }),
    }
}
