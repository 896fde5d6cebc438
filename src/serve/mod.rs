//! Answering live: `hoi infer` (graphs from a file or a stream, one answer per
//! graph or window), `hoi robot` (robots sharing embeddings over Zenoh) and
//! `hoi ros2` (a ROS 2 node answering detections, [`ros2`]), all through one
//! prediction writer ([`output`]), a stream's answers smoothed over time per
//! track where the config says so ([`smooth`]). Uses the models' loaders, the report's
//! `unknown` rule and, for ROS 2, the messages and node of [`crate::ros2`];
//! owns no model.

pub mod infer;
pub mod output;
pub mod robot;
#[cfg(feature = "ros2")]
pub mod ros2;
pub mod smooth;
