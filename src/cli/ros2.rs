//! `hoi ros2`: a ROS 2 node answering detections; and the node flags every
//! ROS 2 command shares ([`NodeArgs`], flattened into `hoi record` and
//! `hoi robot` too).

use std::path::PathBuf;

use anyhow::Result;

use crate::config::Backend;
use crate::ros2::node::NodeOptions;
use crate::ros2::ros_args::RosArgs;
use crate::ros2::{Reliability, Rmw};
use crate::serve::ros2::Ros2Options;

/// The flags every ROS 2 command shares; each overrides its `[ros2]` key.
#[derive(clap::Args, Debug, Clone, Default)]
pub struct NodeArgs {
    /// The node's name [config: ros2.node].
    #[arg(long)]
    pub node: Option<String>,
    /// vision_msgs/Detection3DArray topic [config: ros2.detections_topic].
    #[arg(long)]
    pub detections_topic: Option<String>,
    /// ROS 2 domain [config: ros2.domain_id; else ROS_DOMAIN_ID; else 0].
    #[arg(long)]
    pub domain_id: Option<u16>,
    /// Middleware: dds, or zenoh as rmw_zenoh_cpp speaks it [config:
    /// ros2.rmw; else RMW_IMPLEMENTATION; else dds].
    #[arg(long, value_enum)]
    pub rmw: Option<Rmw>,
    /// QoS reliability of the subscriptions: best-effort matches every
    /// publisher, reliable only reliable ones; answers are published
    /// reliable [config: ros2.reliability, default best-effort].
    #[arg(long, value_enum)]
    pub reliability: Option<Reliability>,
    /// QoS history depth [config: ros2.depth].
    #[arg(long)]
    pub depth: Option<usize>,
    /// Discover peers on this machine only, as
    /// ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST (or ROS_LOCALHOST_ONLY=1) does.
    #[arg(long)]
    pub localhost_only: bool,
    /// ROS 2's own arguments after `--ros-args` (see
    /// [`crate::ros2::ros_args`]), taken off the command line before clap
    /// reads it.
    #[arg(skip)]
    pub ros_args: RosArgs,
}

impl From<NodeArgs> for NodeOptions {
    fn from(a: NodeArgs) -> Self {
        NodeOptions {
            node: a.node,
            detections_topic: a.detections_topic,
            domain_id: a.domain_id,
            rmw: a.rmw,
            reliability: a.reliability,
            depth: a.depth,
            localhost_only: a.localhost_only,
            ros_args: a.ros_args,
        }
    }
}

#[derive(clap::Args, Debug)]
pub struct Ros2Args {
    /// The run whose model answers (an ecc run).
    #[arg(long)]
    run: PathBuf,
    /// Take the `[ros2]` section from this config instead of the run's (the
    /// one it was trained with): another camera mount, other topics.
    #[arg(long)]
    config: Option<PathBuf>,
    #[command(flatten)]
    pub node: NodeArgs,
    /// vision_msgs/Classification topic [config: ros2.answer_topic].
    #[arg(long)]
    answer_topic: Option<String>,
    /// Name a class id (`--class 47=cup`) over the run's `[ros2] classes`.
    #[arg(long = "class", value_name = "ID=NAME")]
    classes: Vec<String>,
    /// Which checkpoint: best, last, or a checkpoint file.
    #[arg(long, default_value = "best", value_name = "best|last|FILE")]
    checkpoint: String,
    #[arg(long, value_enum, default_value = "flex")]
    device: Backend,
    /// Stop after this many detections messages [default: until SIGINT / SIGTERM].
    #[arg(long, value_parser = super::flags::at_least_one_u64)]
    max_messages: Option<u64>,
    /// Set a `[smoothing]` key over the run's (`--set smoothing.method=hmm`):
    /// answers smoothed over time per header frame_id.
    #[arg(long = "set", value_name = "smoothing.KEY=VALUE")]
    sets: Vec<String>,
}

pub fn run(args: Ros2Args) -> Result<()> {
    crate::serve::ros2::run(&Ros2Options {
        run: args.run,
        config: args.config,
        node: args.node.into(),
        answer_topic: args.answer_topic,
        classes: args.classes,
        checkpoint: args.checkpoint,
        device: args.device,
        max_messages: args.max_messages,
        smoothing: args.sets,
    })
}
