//! How a `vision_msgs/Detection3DArray` becomes a graph, the same way for a
//! bag, a recording and the live node: each detection is a node named by its
//! top hypothesis's class id (or the name `[ros2] classes` / `--class` give
//! it), at `bbox.center.position` moved from the header's frame by the
//! `[ros2]` transform. The anchor (the person or face) is a detection like any
//! other. Detections that cannot be a node are counted by reason.

use std::collections::BTreeMap;

use anyhow::{Context, Result, bail};
use nalgebra::{Isometry3, Point3};

use super::Ros2Config;
use super::msgs::Detection3DArray;
use crate::data::{Graph, Node};

/// Why messages or detections were not used, with how many.
pub type Skipped = BTreeMap<&'static str, usize>;

/// Class names and the frame transform, checked once.
#[derive(Debug, Clone)]
pub struct Mapping {
    names: BTreeMap<String, String>,
    to_world: Isometry3<f64>,
    /// Messages with more detections are skipped (`data.max_nodes`): hoi's
    /// readers would refuse the graph.
    max_nodes: usize,
    /// A keypoint detection (its class a COCO-17 name once mapped) scoring
    /// below this is no node (`data.min_keypoint_confidence`), as a CSV row
    /// with that `confidence` is not; 0 keeps every one.
    min_keypoint_confidence: f64,
}

/// Longest class id or label hoi takes from a message.
pub const MAX_NAME_BYTES: usize = 256;

/// A name a canonical row can carry and hoi read back: not empty, not
/// over-long, no control characters (a newline would end the row).
pub fn usable_name(name: &str) -> bool {
    !name.is_empty() && name.len() <= MAX_NAME_BYTES && !name.chars().any(char::is_control)
}

impl Mapping {
    /// The config's mapping, with `--class ID=NAME` flags over its
    /// `classes`; graphs of at most `max_nodes` nodes.
    pub fn new(config: &Ros2Config, class_flags: &[String], max_nodes: usize) -> Result<Self> {
        let mut names = config.classes.clone();
        for (id, name) in &names {
            if !usable_name(id) || !usable_name(name) {
                bail!(
                    "ros2.classes: {id:?} = {name:?}: a class id and its name are 1 to {MAX_NAME_BYTES} bytes without control characters"
                );
            }
        }
        for c in class_flags {
            let (id, name) = c.split_once('=').with_context(|| {
                format!("--class {c:?}: expected ID=NAME, for example --class 47=cup")
            })?;
            let (id, name) = (id.trim(), name.trim());
            if !usable_name(id) || !usable_name(name) {
                bail!(
                    "--class {c:?}: the id and the name are 1 to {MAX_NAME_BYTES} bytes without control characters"
                );
            }
            names.insert(id.to_string(), name.to_string());
        }
        Ok(Self {
            names,
            to_world: crate::data::camera::rigid("ros2", config.translation, config.rotation)?,
            max_nodes,
            min_keypoint_confidence: 0.0,
        })
    }

    /// Keypoints below `min` (`data.min_keypoint_confidence`) are dropped,
    /// counted; those kept carry their score as the node's `confidence`.
    pub fn with_min_keypoint_confidence(mut self, min: f64) -> Self {
        self.min_keypoint_confidence = min;
        self
    }

    /// The graph of one message, or `None` (counted) when no detection can
    /// be a node.
    pub fn graph(
        &self,
        msg: &Detection3DArray,
        sample: String,
        label: Option<String>,
        skipped: &mut Skipped,
    ) -> Option<Graph> {
        let nodes = self.nodes(msg, skipped);
        if nodes.is_empty() {
            *skipped.entry("no usable detection").or_default() += 1;
            return None;
        }
        if nodes.len() > self.max_nodes {
            *skipped
                .entry("more detections than data.max_nodes")
                .or_default() += 1;
            return None;
        }
        Some(Graph {
            sample,
            frame: 0,
            robot: "0".into(),
            label,
            nodes,
        })
    }

    fn nodes(&self, msg: &Detection3DArray, skipped: &mut Skipped) -> Vec<Node> {
        let mut nodes = Vec::new();
        for d in &msg.detections {
            let Some(top) = d
                .results
                .iter()
                .max_by(|a, b| a.hypothesis.score.total_cmp(&b.hypothesis.score))
            else {
                *skipped
                    .entry("detections without a hypothesis")
                    .or_default() += 1;
                continue;
            };
            let p = d.bbox.center.position;
            let world = self.to_world * Point3::new(p.x, p.y, p.z);
            if ![world.x, world.y, world.z]
                .iter()
                .all(|v| v.is_finite() && v.abs() < f32::MAX as f64)
            {
                *skipped
                    .entry("detections at a non-finite position")
                    .or_default() += 1;
                continue;
            }
            let class = &top.hypothesis.class_id;
            if !usable_name(class) {
                *skipped
                    .entry("detections whose class id is empty, over 256 bytes or has control characters")
                    .or_default() += 1;
                continue;
            }
            let object = self.names.get(class).unwrap_or(class).clone();
            // A pose estimator's keypoint: its score is the keypoint's
            // confidence, and a missed one (score near 0, often at the
            // camera's origin) is no node.
            let confidence = if crate::data::keypoints::is_keypoint(&object) {
                let score = top.hypothesis.score;
                // A NaN score is no score: dropped as well.
                if score.is_nan() || score < self.min_keypoint_confidence {
                    *skipped
                        .entry("keypoints below data.min_keypoint_confidence")
                        .or_default() += 1;
                    continue;
                }
                Some(score.clamp(0.0, 1.0) as f32)
            } else {
                None
            };
            nodes.push(Node {
                object,
                pos: [world.x as f32, world.y as f32, world.z as f32],
                line: 0,
                confidence,
                ..Node::default()
            });
        }
        nodes
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ros2::msgs::*;

    fn detection(class: &str, score: f64, x: f64) -> Detection3D {
        let mut d = Detection3D::default();
        d.results.push(ObjectHypothesisWithPose {
            hypothesis: ObjectHypothesis {
                class_id: class.into(),
                score,
            },
            ..Default::default()
        });
        d.bbox.center.position.x = x;
        d
    }

    #[test]
    fn top_hypothesis_names_and_transform() {
        let config = Ros2Config {
            classes: [("47".to_string(), "cup".to_string())].into(),
            translation: [0.0, 0.0, 1.0],
            // 90° about z: x becomes y.
            rotation: [
                0.0,
                0.0,
                std::f64::consts::FRAC_1_SQRT_2,
                std::f64::consts::FRAC_1_SQRT_2,
            ],
            ..Ros2Config::default()
        };
        let m = Mapping::new(&config, &["9=face".into()], 64).unwrap();
        let mut two = detection("47", 0.2, 2.0);
        two.results.push(ObjectHypothesisWithPose {
            hypothesis: ObjectHypothesis {
                class_id: "9".into(),
                score: 0.9,
            },
            ..Default::default()
        });
        let msg = Detection3DArray {
            detections: vec![
                detection("47", 0.5, 1.0),
                two,
                Detection3D::default(),
                detection("book", 1.0, f64::NAN),
            ],
            ..Default::default()
        };
        let mut skipped = Skipped::new();
        let g = m.graph(&msg, "s".into(), None, &mut skipped).unwrap();
        let names: Vec<&str> = g.nodes.iter().map(|n| n.object.as_str()).collect();
        assert_eq!(names, ["cup", "face"]);
        let p = g.nodes[0].pos;
        assert!(p[0].abs() < 1e-6 && (p[1] - 1.0).abs() < 1e-6 && (p[2] - 1.0).abs() < 1e-6);
        assert_eq!(skipped["detections without a hypothesis"], 1);
        assert_eq!(skipped["detections at a non-finite position"], 1);
        assert!(Mapping::new(&config, &["nine".into()], 64).is_err());
        // Keypoints: a low score is no node; a kept one carries its score.
        let kp = Mapping::new(&config, &["0=nose".into()], 64)
            .unwrap()
            .with_min_keypoint_confidence(0.3);
        let keypoints = Detection3DArray {
            detections: vec![
                detection("0", 0.9, 1.0),
                detection("left_wrist", 0.1, 0.0),
                detection("47", 0.1, 2.0),
            ],
            ..Default::default()
        };
        let mut skipped = Skipped::new();
        let g = kp
            .graph(&keypoints, "s".into(), None, &mut skipped)
            .unwrap();
        let got: Vec<(&str, Option<f32>)> = g
            .nodes
            .iter()
            .map(|n| (n.object.as_str(), n.confidence))
            .collect();
        // A detector's object keeps any score, as before keypoints.
        assert_eq!(got, [("nose", Some(0.9)), ("cup", None)]);
        assert_eq!(skipped["keypoints below data.min_keypoint_confidence"], 1);
        assert!(Mapping::new(&config, &["9=".into()], 64).is_err());
        assert!(Mapping::new(&config, &["9=a\nb".into()], 64).is_err());
        let mut bad = msg.clone();
        bad.detections[0].results[0].hypothesis.class_id = "cup\n".into();
        let mut skips = Skipped::new();
        let g = m.graph(&bad, "s".into(), None, &mut skips).unwrap();
        assert_eq!(g.nodes.len(), 1);
        assert_eq!(skips.values().sum::<usize>(), 3, "{skips:?}");
        let small = Mapping::new(&config, &[], 1).unwrap();
        assert!(small.graph(&msg, "s".into(), None, &mut skips).is_none());
        assert_eq!(skips["more detections than data.max_nodes"], 1);
        let empty = Detection3DArray::default();
        assert!(m.graph(&empty, "s".into(), None, &mut skipped).is_none());
        assert_eq!(skipped["no usable detection"], 1);
    }
}
