//! ROS 2 without a ROS installation: the messages hoi reads and writes
//! ([`msgs`]), how a `vision_msgs/Detection3DArray` becomes a graph
//! ([`mapping`]), rosbag2 recordings (`hoi import rosbag`, [`bag`]), and, with
//! the `ros2` feature, a DDS node ([`node`]) that answers detections as they
//! arrive (`hoi ros2`, in [`crate::serve::ros2`]) or records them with their
//! labels (`hoi record`, [`record`]), and gives `hoi robot` its own view from
//! topics ([`view`]); the same node over rmw_zenoh ([`rmw_zenoh`]) with the
//! messages' type hashes ([`type_hash`]); ROS 2's own `--ros-args`
//! ([`ros_args`]). docs/ros2.md
//! has the mapping and a session.
//!
//! Uses the data model ([`crate::data::Graph`]) and the config; owns no
//! model and answers nothing itself (`hoi ros2` and `hoi robot` are
//! [`crate::serve`]'s).

pub mod bag;
pub mod mapping;
pub mod msgs;
#[cfg(feature = "ros2")]
pub mod node;
#[cfg(feature = "ros2")]
pub mod record;
#[cfg(feature = "ros2")]
pub mod rmw_zenoh;
pub mod ros_args;
pub mod type_hash;
#[cfg(all(feature = "ros2", feature = "robot"))]
pub mod view;

// The `[ros2]` section is the config's (config/ros2.rs); its types are
// named here too, where the nodes use them.
pub use crate::config::ros2::{MAX_DEPTH, Reliability, Rmw, Ros2Config};
