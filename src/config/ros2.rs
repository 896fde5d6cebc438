//! The `[ros2]` section: topics, QoS, class names and frame of the ROS 2
//! commands (`hoi import rosbag`, `hoi record`, `hoi ros2`), and the
//! middleware a node speaks. Here, with the rest of the config, so that the
//! config reads it without depending on the ROS 2 code that uses it.
use std::collections::BTreeMap;

use anyhow::{Result, bail};
use serde::{Deserialize, Serialize};

/// The `[ros2]` section of the config: what `hoi import rosbag`, `hoi record`
/// and `hoi ros2` read and publish. Each key has a flag of the same name that
/// overrides it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Ros2Config {
    /// The node's name on the ROS graph.
    pub node: String,
    /// The node's namespace (`/` or `/robot1`); topics are absolute names and
    /// stay as they are.
    pub namespace: String,
    /// `vision_msgs/Detection3DArray` in: one graph per message.
    pub detections_topic: String,
    /// `std_msgs/String`: the latest message labels the detections after it.
    pub label_topic: Option<String>,
    /// `vision_msgs/Classification` out (`hoi ros2`).
    pub answer_topic: String,
    /// `std_msgs/Float32MultiArray`: the worker's pose (`hoi robot --ros2`).
    pub pose_topic: String,
    /// The ROS 2 domain; unset: `ROS_DOMAIN_ID`, else 0.
    pub domain_id: Option<u16>,
    /// The middleware: DDS or rmw_zenoh; unset: `RMW_IMPLEMENTATION`
    /// (`rmw_zenoh_cpp` picks Zenoh), else DDS.
    pub rmw: Option<Rmw>,
    /// The subscriptions' QoS reliability (answers are published reliable).
    pub reliability: Reliability,
    /// Messages a reader or writer keeps (QoS history keep-last).
    pub depth: usize,
    /// Class id → object name (`"47" = "cup"`); ids without a name keep
    /// their id.
    pub classes: BTreeMap<String, String>,
    /// Moves detections from the header's frame to the world frame:
    /// translation in metres …
    pub translation: [f64; 3],
    /// … and rotation, a quaternion [x, y, z, w] as tf2 publishes it.
    pub rotation: [f64; 4],
}

/// QoS reliability of the subscriptions (answers are always published
/// reliable). A `best_effort` reader (the default) matches every writer, the
/// best-effort ones of perception drivers (ROS 2's sensor-data QoS) among
/// them; a `reliable` one only reliable writers.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "snake_case")]
pub enum Reliability {
    Reliable,
    /// Spelt `best_effort` in a config and `best-effort` on the command
    /// line; each place takes both.
    #[serde(alias = "best-effort")]
    #[value(alias = "best_effort")]
    BestEffort,
}

/// The middleware a node speaks: DDS (what rmw_cyclonedds_cpp and
/// rmw_fastrtps_cpp speak on the wire) or Zenoh as rmw_zenoh_cpp speaks it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "snake_case")]
pub enum Rmw {
    Dds,
    Zenoh,
}

impl Rmw {
    /// `rmw` if set, else what `RMW_IMPLEMENTATION` names (as ROS 2 reads
    /// it), else DDS. An implementation hoi does not speak is refused rather
    /// than answered over another middleware nobody listens on.
    pub fn chosen(rmw: Option<Rmw>) -> Result<Rmw> {
        if let Some(r) = rmw {
            return Ok(r);
        }
        let name = std::env::var("RMW_IMPLEMENTATION").unwrap_or_default();
        match name.trim() {
            "rmw_zenoh_cpp" => Ok(Rmw::Zenoh),
            ""
            | "rmw_cyclonedds_cpp"
            | "rmw_fastrtps_cpp"
            | "rmw_fastrtps_dynamic_cpp"
            | "rmw_connextdds" => Ok(Rmw::Dds),
            other => bail!(
                "RMW_IMPLEMENTATION={other:?}: hoi speaks DDS (rmw_cyclonedds_cpp, rmw_fastrtps_cpp, rmw_connextdds) and rmw_zenoh_cpp"
            ),
        }
    }
}

/// Queues deeper than this are refused (bounded memory under a burst).
pub const MAX_DEPTH: usize = 10_000;

impl Default for Ros2Config {
    fn default() -> Self {
        Self {
            node: "hoi".into(),
            namespace: "/".into(),
            detections_topic: "/detections".into(),
            label_topic: None,
            answer_topic: "/hoi/activity".into(),
            pose_topic: "/pose".into(),
            domain_id: None,
            rmw: None,
            reliability: Reliability::BestEffort,
            depth: 10,
            classes: BTreeMap::new(),
            translation: [0.0; 3],
            rotation: crate::data::camera::identity(),
        }
    }
}

impl Ros2Config {
    /// Rejects values no node could use, naming the key.
    pub fn validate(&self) -> Result<()> {
        if !(1..=MAX_DEPTH).contains(&self.depth) {
            bail!(
                "ros2.depth = {} is out of range: expected 1 to {MAX_DEPTH}",
                self.depth
            );
        }
        if let Some(id) = self.domain_id
            && id > 232
        {
            bail!("ros2.domain_id = {id} is out of range: ROS 2 domains are 0 to 232");
        }
        for (key, topic) in [
            ("ros2.detections_topic", Some(&self.detections_topic)),
            ("ros2.label_topic", self.label_topic.as_ref()),
            ("ros2.answer_topic", Some(&self.answer_topic)),
            ("ros2.pose_topic", Some(&self.pose_topic)),
        ] {
            if let Some(t) = topic {
                check_topic(key, t)?;
            }
        }
        if self.node.is_empty()
            || !self
                .node
                .chars()
                .all(|c| c.is_ascii_alphanumeric() || c == '_')
            || self.node.starts_with(|c: char| c.is_ascii_digit())
        {
            bail!(
                "ros2.node = {:?}: a ROS 2 node name is letters, digits and _, not starting with a digit",
                self.node
            );
        }
        if self.namespace != "/" {
            check_topic("ros2.namespace", &self.namespace).map_err(|_| {
                anyhow::anyhow!(
                    "ros2.namespace = {:?}: a ROS 2 namespace is / or /-separated names of letters, digits and _, starting with / (for example /robot1)",
                    self.namespace
                )
            })?;
            if !self.namespace.starts_with('/') {
                bail!(
                    "ros2.namespace = {:?}: a namespace starts with / (for example /robot1)",
                    self.namespace
                );
            }
        }
        crate::data::camera::rigid("ros2", self.translation, self.rotation)?;
        Ok(())
    }

    /// The node's fully qualified name: `/robot1/hoi`, or `/hoi`.
    pub fn qualified_node(&self) -> String {
        format!("{}/{}", self.namespace.trim_end_matches('/'), self.node)
    }
}

/// A topic name as ROS 2 allows it: `/`-separated tokens of letters, digits
/// and `_`, none empty or starting with a digit.
fn check_topic(key: &str, topic: &str) -> Result<()> {
    let body = topic.strip_prefix('/').unwrap_or(topic);
    let ok = !body.is_empty()
        && body.split('/').all(|t| {
            !t.is_empty()
                && !t.starts_with(|c: char| c.is_ascii_digit())
                && t.chars().all(|c| c.is_ascii_alphanumeric() || c == '_')
        });
    if !ok {
        bail!(
            "{key} = {topic:?}: a ROS 2 topic is /-separated names of letters, digits and _ (for example /camera/detections)"
        );
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_defaults_validate_and_bad_values_are_named() {
        Ros2Config::default().validate().unwrap();
        for (edit, key) in [
            (
                &(|c: &mut Ros2Config| c.depth = 0) as &dyn Fn(&mut Ros2Config),
                "ros2.depth",
            ),
            (&|c| c.domain_id = Some(300), "ros2.domain_id"),
            (&|c| c.answer_topic = "/a//b".into(), "ros2.answer_topic"),
            (
                &|c| c.detections_topic = "/3d".into(),
                "ros2.detections_topic",
            ),
            (&|c| c.node = "my-node".into(), "ros2.node"),
            (&|c| c.rotation = [0.0; 4], "ros2.rotation"),
        ] {
            let mut c = Ros2Config::default();
            edit(&mut c);
            let err = c.validate().unwrap_err().to_string();
            assert!(err.starts_with(key), "{err}");
        }
    }
}
