//! A robot's own view from ROS 2 topics, for `hoi robot --ros2`: each
//! `vision_msgs/Detection3DArray` is one frame of this robot's view, and a
//! `std_msgs/Float32MultiArray` on the pose topic, published before it, the
//! worker's pose in that frame (on the anchor's row). Float32MultiArray has no
//! stamp, so a pose is paired by order: it belongs to the next detections
//! message only, and a frame with no pose before it has none. Both become the
//! canonical rows, with an end mark after each frame, that `hoi robot` reads
//! from a file or standard input, so the fleet's sharing, consensus and clock
//! run unchanged.
//!
//! A frame's number is its header stamp times `--frame-rate` (the rate the
//! model's frames were counted at), so robots that stamp the same moment alike
//! agree on the frame. A message stamped at or before the previous frame is
//! counted and skipped: frames of a sequence never go back.

use std::io::Read;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;
use std::sync::mpsc::{Receiver, SyncSender, sync_channel};
use std::time::Duration;

use anyhow::Result;
use serde::{Deserialize, Serialize};

use super::Ros2Config;
use super::mapping::{Mapping, Skipped};
use super::msgs::{DETECTIONS, Detection3DArray};
use super::node::{self, NodeOptions, RosNode, Taken};

pub const FLOAT32_MULTI_ARRAY: &str = "std_msgs/msg/Float32MultiArray";

/// std_msgs/MultiArrayDimension.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct MultiArrayDimension {
    pub label: String,
    pub size: u32,
    pub stride: u32,
}

/// std_msgs/MultiArrayLayout.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct MultiArrayLayout {
    pub dim: Vec<MultiArrayDimension>,
    pub data_offset: u32,
}

/// std_msgs/Float32MultiArray: the pose, `pose_dim` values from `data_offset`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Float32MultiArray {
    pub layout: MultiArrayLayout,
    pub data: Vec<f32>,
}

/// Where a robot's ROS 2 view comes from and where its consensus goes
/// (`hoi robot --ros2`, `--answer-topic`).
#[derive(Debug, Clone, Default)]
pub struct ViewOptions {
    /// Take this robot's view from ROS 2 topics instead of --input: detections
    /// on --detections-topic, the pose on --pose-topic.
    pub enabled: bool,
    pub node: NodeOptions,
    /// std_msgs/Float32MultiArray pose topic [config: ros2.pose_topic].
    pub pose_topic: Option<String>,
    /// The sample (sequence) name the frames are answered under.
    pub sample: String,
    /// Frames per second of the model's frame numbers: frame = stamp × rate.
    pub frame_rate: f64,
    /// Publish each consensus answer as a vision_msgs/Classification on this
    /// topic (stamped frame ÷ --frame-rate, frame_id the sample), with or
    /// without --ros2: what a robot's planner reads instead of stdout.
    pub answer_topic: Option<String>,
}

/// The fleet's answers as a ROS 2 topic (`hoi robot --answer-topic`): a node
/// of its own, publishing reliable `vision_msgs/Classification`s, one hypothesis
/// per label, the answer first (as `hoi ros2` does).
pub struct ConsensusTopic {
    _ros: RosNode,
    publisher: node::Publisher<super::msgs::Classification>,
    frame_rate: f64,
    failed: std::cell::Cell<bool>,
}

impl ConsensusTopic {
    /// The publisher `args` asks for, if any; its node takes `config`'s
    /// `[ros2]` section under the node flags.
    pub fn start(args: &ViewOptions, config: &Ros2Config) -> Result<Option<Self>> {
        let Some(topic) = &args.answer_topic else {
            return Ok(None);
        };
        let mut config = args.node.over(config)?;
        config.answer_topic = topic.clone();
        config
            .validate()
            .map_err(|e| anyhow::anyhow!("{}", node::as_flag(&e.to_string())))?;
        let mut ros = RosNode::start(config, &args.node)?;
        let topic = ros.config.answer_topic.clone();
        let publisher =
            ros.publish_on::<super::msgs::Classification>(&topic, super::msgs::CLASSIFICATION)?;
        eprintln!(
            "hoi robot: consensus answers on ROS 2 {topic} (node {}, {})",
            ros.config.qualified_node(),
            ros.describe()
        );
        Ok(Some(Self {
            _ros: ros,
            publisher,
            frame_rate: args.frame_rate,
            failed: std::cell::Cell::new(false),
        }))
    }

    /// Publishes the consensus `p` of `frame` of `sample`; a failure is said
    /// once, and the robot goes on.
    pub fn publish(&self, sample: &str, frame: u64, labels: &[String], p: &[f32], threshold: f64) {
        let t = frame as f64 / self.frame_rate;
        let message = super::msgs::Classification {
            header: super::msgs::Header {
                stamp: super::msgs::Time {
                    sec: t.floor() as i32,
                    nanosec: ((t - t.floor()) * 1e9).round().min(999_999_999.0) as u32,
                },
                frame_id: sample.to_string(),
            },
            results: super::msgs::hypotheses(labels, p, threshold),
        };
        if let Err(e) = self.publisher.publish(message)
            && !self.failed.replace(true)
        {
            eprintln!(
                "hoi robot: a consensus answer could not be published: {e:#} (further ones are not said)"
            );
        }
    }
}

impl ViewOptions {
    /// The ROS 2 flags given without `--ros2`, which would do nothing.
    pub fn stray_flags(&self) -> Vec<&'static str> {
        if self.enabled {
            return Vec::new();
        }
        let n = &self.node;
        // With --answer-topic the node's own flags do something.
        let node_used = self.answer_topic.is_some();
        [
            ("--node", n.node.is_some() && !node_used),
            ("--detections-topic", n.detections_topic.is_some()),
            ("--domain-id", n.domain_id.is_some() && !node_used),
            ("--reliability", n.reliability.is_some()),
            ("--depth", n.depth.is_some() && !node_used),
            ("--localhost-only", n.localhost_only && !node_used),
            ("--pose-topic", self.pose_topic.is_some()),
            ("--sample", self.sample != "ros2"),
            ("--frame-rate", self.frame_rate != 30.0),
        ]
        .into_iter()
        .filter_map(|(flag, set)| set.then_some(flag))
        .collect()
    }
}

/// What the rows need of the model.
pub struct Model<'a> {
    pub robot: &'a str,
    pub anchor: &'a str,
    pub pose_dim: usize,
    /// `data.max_nodes`: a frame with more detections is skipped (counted).
    pub max_nodes: usize,
    pub config: &'a Ros2Config,
}

/// Frames queued between the node and the robot runtime: a runtime that falls
/// behind holds the node back, and DDS's keep-last queue drops the oldest.
const QUEUED_FRAMES: usize = 64;

/// The view as canonical text: a reader that ends when the node stops
/// (SIGINT / SIGTERM), and the node's thread.
pub fn rows(args: &ViewOptions, model: &Model<'_>) -> Result<(ChannelReader, Arc<AtomicBool>)> {
    let mut config = args.node.over(model.config)?;
    if let Some(t) = &args.pose_topic {
        config.pose_topic = t.clone();
        config
            .validate()
            .map_err(|e| anyhow::anyhow!("{}", super::node::as_flag(&e.to_string())))?;
    }
    let mapping = Mapping::new(&config, &[], model.max_nodes)?;
    let stop = node::stop_flag()?;
    let mut ros = RosNode::start(config, &args.node)?;
    let detections_topic = ros.config.detections_topic.clone();
    let detections = ros.subscribe::<Detection3DArray>(&detections_topic, DETECTIONS)?;
    let poses = if model.pose_dim > 0 {
        let topic = ros.config.pose_topic.clone();
        Some(ros.subscribe::<Float32MultiArray>(&topic, FLOAT32_MULTI_ARRAY)?)
    } else {
        None
    };
    eprintln!(
        "hoi robot: view of {} from ROS 2 {detections_topic}{} ({})",
        model.robot,
        poses.as_ref().map_or(String::new(), |_| format!(
            ", pose from {}",
            ros.config.pose_topic
        )),
        ros.describe()
    );
    let (tx, rx) = sync_channel::<Chunk>(QUEUED_FRAMES);
    let mut frames = Frames {
        sample: args.sample.clone(),
        robot: model.robot.to_string(),
        anchor: model.anchor.to_string(),
        pose_dim: model.pose_dim,
        rate: args.frame_rate,
        mapping,
        pose: None,
        last_frame: None,
        skipped: Skipped::new(),
    };
    tx.send(Ok(frames.header().into_bytes()))?;
    let flag = Arc::clone(&stop);
    std::thread::spawn(move || -> Result<()> {
        // The node lives (and is spun) as long as this thread.
        let mut ros = ros;
        let result = frames.pump(&flag, &mut ros, &detections, poses.as_ref(), &tx);
        for (why, n) in &frames.skipped {
            eprintln!("hoi robot: skipped {n}: {why}");
        }
        if let Err(e) = &result {
            // The runtime reads it as a failed input, not as the end of one.
            let _ = tx.send(Err(format!("the ROS 2 view stopped: {e:#}")));
        }
        result
    });
    Ok((
        ChannelReader {
            rx,
            buf: Vec::new(),
            pos: 0,
        },
        stop,
    ))
}

/// Turns messages into frames of rows.
struct Frames {
    sample: String,
    robot: String,
    anchor: String,
    pose_dim: usize,
    rate: f64,
    mapping: Mapping,
    /// The pose received since the last frame, `pose_dim` values.
    pose: Option<Vec<f32>>,
    last_frame: Option<u64>,
    skipped: Skipped,
}

impl Frames {
    fn header(&self) -> String {
        let mut h = String::from("sample,frame,robot,object,x,y,z");
        for k in 0..self.pose_dim {
            h += &format!(",pose_{k}");
        }
        h + "\n"
    }

    /// Until stopped (or the runtime is gone), the messages of each wake-up
    /// in the order they were stamped, so a pose pairs with the detections
    /// published after it.
    fn pump(
        &mut self,
        stop: &AtomicBool,
        ros: &mut RosNode,
        detections: &node::Subscription<Detection3DArray>,
        poses: Option<&node::Subscription<Float32MultiArray>>,
        tx: &SyncSender<Chunk>,
    ) -> Result<()> {
        let mut diagnostics = ros.diagnostics("hoi robot")?;
        let mut frames = 0;
        while !node::stopped(stop) {
            ros.wait(Duration::from_millis(200))?;
            diagnostics.tick(&[("frames", frames)], &self.skipped, false);
            for taken in node::take_both(detections, poses) {
                let rows = match taken {
                    Taken::First(m) => {
                        frames += 1;
                        self.frame(&m)
                    }
                    Taken::Second(p) => {
                        self.take_pose(&p);
                        None
                    }
                    Taken::BadFirst => {
                        // Its pose goes with it.
                        self.pose = None;
                        self.skip("undecodable messages");
                        None
                    }
                    Taken::BadSecond => {
                        self.pose = None;
                        self.skip("undecodable pose messages");
                        None
                    }
                };
                if let Some(rows) = rows
                    && tx.send(Ok(rows)).is_err()
                {
                    diagnostics.tick(&[("frames", frames)], &self.skipped, true);
                    return Ok(());
                }
            }
        }
        diagnostics.tick(&[("frames", frames)], &self.skipped, true);
        Ok(())
    }

    fn skip(&mut self, why: &'static str) {
        *self.skipped.entry(why).or_default() += 1;
    }

    fn take_pose(&mut self, m: &Float32MultiArray) {
        let from = m.layout.data_offset as usize;
        let values = from
            .checked_add(self.pose_dim)
            .and_then(|to| m.data.get(from..to));
        match values {
            Some(v) if v.iter().all(|x| x.is_finite()) => self.pose = Some(v.to_vec()),
            _ => {
                self.pose = None;
                self.skip("pose messages without pose_dim finite values");
            }
        }
    }

    /// One message as a frame's rows and its end mark, or `None` (counted).
    fn frame(&mut self, msg: &Detection3DArray) -> Option<Vec<u8>> {
        // A pose is for the next detections message only, used or skipped: a
        // frame with no pose of its own has none (a masked pose), as in a file.
        let pose = self.pose.take();
        let t = msg.header.stamp;
        let seconds = f64::from(t.sec) + f64::from(t.nanosec) * 1e-9;
        let frame = (seconds * self.rate).round();
        if !(0.0..1e15).contains(&frame) {
            *self
                .skipped
                .entry("messages stamped before 1970")
                .or_default() += 1;
            return None;
        }
        let frame = frame as u64;
        if self.last_frame.is_some_and(|last| frame <= last) {
            *self
                .skipped
                .entry("messages stamped at or before the previous frame")
                .or_default() += 1;
            return None;
        }
        let g = self
            .mapping
            .graph(msg, self.sample.clone(), None, &mut self.skipped)?;
        self.last_frame = Some(frame);
        let mut w = csv::Writer::from_writer(Vec::new());
        for n in &g.nodes {
            let mut record = vec![
                self.sample.clone(),
                frame.to_string(),
                self.robot.clone(),
                n.object.clone(),
            ];
            record.extend(n.pos.iter().map(f32::to_string));
            let pose = pose.as_ref().filter(|_| n.object == self.anchor);
            record.extend(
                (0..self.pose_dim).map(|k| pose.map_or(String::new(), |p| p[k].to_string())),
            );
            w.write_record(&record).ok()?;
        }
        let mut rows = w.into_inner().ok()?;
        // An empty line: the frame is complete, answer it now.
        rows.push(b'\n');
        Some(rows)
    }
}

/// Rows from the node's thread, or why it stopped.
type Chunk = Result<Vec<u8>, String>;

/// Text from the node's thread, as a `Read`: the end of input once the node
/// has stopped, an error if it failed.
pub struct ChannelReader {
    rx: Receiver<Chunk>,
    buf: Vec<u8>,
    pos: usize,
}

impl Read for ChannelReader {
    fn read(&mut self, out: &mut [u8]) -> std::io::Result<usize> {
        while self.pos == self.buf.len() {
            match self.rx.recv() {
                Ok(Ok(next)) => {
                    self.buf = next;
                    self.pos = 0;
                }
                Ok(Err(why)) => return Err(std::io::Error::other(why)),
                Err(_) => return Ok(0),
            }
        }
        let n = out.len().min(self.buf.len() - self.pos);
        out[..n].copy_from_slice(&self.buf[self.pos..self.pos + n]);
        self.pos += n;
        Ok(n)
    }
}
