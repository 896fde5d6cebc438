//! `hoi ros2`: a node that answers every `vision_msgs/Detection3DArray` on the
//! detections topic with a `vision_msgs/Classification` on the answer topic
//! (the header copied, so a subscriber can match answer to question) and the
//! JSON line `hoi infer --format jsonl` prints for the same graph.
//!
//! The Classification's `results` hold one hypothesis per label with its
//! probability, highest first; when the run answers `unknown` (its top
//! probability is below `confidence.threshold`) an `unknown` hypothesis with
//! score 0 comes first, so `results[0].class_id` is always the answer.
//!
//! With `[smoothing]` (or `--set smoothing.method=hmm`) the answers are
//! smoothed over time per header `frame_id` (one camera, one person in view)
//! before the `unknown` rule, in the Classification and the JSON line alike
//! ([`super::smooth`]).
//!
//! A message hoi cannot use (undecodable CDR, no usable detection, an object
//! the model does not know) is counted, its first occurrence said on stderr,
//! and the node goes on; the counts are printed when it stops (SIGINT /
//! SIGTERM or `--max-messages`).

use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Duration;

use anyhow::Result;

use super::output::{Format, PredictionWriter, Subject};
use super::smooth::Smoother;
use crate::config::Backend;
use crate::data::{Graph, UnseenObjects};
use crate::models::scene::model::GraphModel;
use crate::report;
use crate::ros2::mapping::{Mapping, Skipped};
use crate::ros2::msgs::{CLASSIFICATION, Classification, DETECTIONS, Detection3DArray, hypotheses};
use crate::ros2::node::{self, NodeOptions, RosNode};

/// What `hoi ros2` runs with: its flags as plain values (`cli/ros2.rs`
/// holds them and their help).
#[derive(Debug)]
pub struct Ros2Options {
    /// The run whose model answers (an ecc run).
    pub run: PathBuf,
    /// Take the `[ros2]` section from this config instead of the run's (the
    /// one it was trained with): another camera mount, other topics.
    pub config: Option<PathBuf>,
    pub node: NodeOptions,
    /// vision_msgs/Classification topic [config: ros2.answer_topic].
    pub answer_topic: Option<String>,
    /// Name a class id (`--class 47=cup`) over the run's `[ros2] classes`.
    pub classes: Vec<String>,
    /// Which checkpoint: best, last, or a checkpoint file.
    pub checkpoint: String,
    pub device: Backend,
    /// Stop after this many detections messages [default: until SIGINT / SIGTERM].
    pub max_messages: Option<u64>,
    /// `smoothing.KEY=VALUE` over the run's `[smoothing]` (`--set`).
    pub smoothing: Vec<String>,
}

/// The file name answers' errors point at.
const SOURCE: &str = "<ros2>";

pub fn run(opts: &Ros2Options) -> Result<()> {
    let model =
        crate::models::load(&opts.run, &opts.checkpoint, opts.device)?.into_graphs("hoi ros2")?;
    let section = match &opts.config {
        Some(path) => crate::config::Config::load(path)?.ros2,
        None => model.checkpoint.card.config.ros2.clone(),
    };
    let mut config = opts.node.over(&section)?;
    if let Some(t) = &opts.answer_topic {
        config.answer_topic = t.clone();
        config
            .validate()
            .map_err(|e| anyhow::anyhow!("{}", node::as_flag(&e.to_string())))?;
    }
    let data = &model.checkpoint.card.config.data;
    let mapping = Mapping::new(&config, &opts.classes, data.max_nodes)?
        .with_min_keypoint_confidence(data.min_keypoint_confidence);
    // A bad --set is said before the node starts.
    let smoothing = super::infer::smoothing(&model.checkpoint.card.config, &opts.smoothing)?;
    let stop = node::stop_flag()?;
    let mut ros = RosNode::start(config, &opts.node)?;
    let (detections, answers) = (
        ros.config.detections_topic.clone(),
        ros.config.answer_topic.clone(),
    );
    let subscription = ros.subscribe::<Detection3DArray>(&detections, DETECTIONS)?;
    let publisher = ros.publish_on::<Classification>(&answers, CLASSIFICATION)?;
    let mut diagnostics = ros.diagnostics("hoi ros2")?;
    eprintln!(
        "hoi ros2: node {} answering {detections} on {answers} (run {}, {})",
        ros.config.qualified_node(),
        opts.run.display(),
        ros.describe()
    );
    let mut answerer = Answerer::new(model, mapping, Smoother::new(&smoothing));
    let out = &mut std::io::stdout().lock();
    while !node::stopped(&stop) && opts.max_messages.is_none_or(|m| answerer.received < m) {
        ros.wait(Duration::from_millis(200))?;
        while let Some(message) = subscription.take() {
            if let Some(answer) = answerer.answer(message.map(|(m, _)| m), out)?
                && let Err(e) = publisher.publish(answer)
            {
                answerer.skip("answers that could not be published", &format!("{e:#}"));
            }
            if opts.max_messages.is_some_and(|m| answerer.received >= m) {
                break;
            }
        }
        answerer.diagnose(&mut diagnostics, false);
    }
    answerer.diagnose(&mut diagnostics, true);
    answerer.summary();
    Ok(())
}

/// The model and what it has counted.
struct Answerer {
    model: GraphModel,
    mapping: Mapping,
    labels: Vec<String>,
    threshold: f64,
    smoother: Smoother,
    received: u64,
    answered: u64,
    skipped: Skipped,
    unseen: UnseenObjects,
}

impl Answerer {
    fn new(model: GraphModel, mapping: Mapping, smoother: Smoother) -> Self {
        let card = &model.checkpoint.card;
        Self {
            labels: card.labels.names().to_vec(),
            threshold: card.config.confidence.threshold,
            smoother,
            model,
            mapping,
            received: 0,
            answered: 0,
            skipped: Skipped::new(),
            unseen: UnseenObjects::default(),
        }
    }

    /// Counts `n` of what was not answered; says the first of each kind.
    fn count(&mut self, why: &'static str, n: usize, detail: &str) {
        let seen = self.skipped.entry(why).or_default();
        if *seen == 0 {
            eprintln!("hoi ros2: skipped {why}: {detail} (further ones are counted)");
        }
        *seen += n;
    }

    fn skip(&mut self, why: &'static str, detail: &str) {
        self.count(why, 1, detail);
    }

    /// The answer to one message (and its JSON line on `out`), or `None` when
    /// the message cannot be answered (counted).
    fn answer(
        &mut self,
        message: Result<Detection3DArray, String>,
        out: &mut dyn Write,
    ) -> Result<Option<Classification>> {
        self.received += 1;
        let msg = match message {
            Ok(m) => m,
            Err(e) => {
                self.skip("undecodable messages", &e);
                return Ok(None);
            }
        };
        let mut skipped = Skipped::new();
        let graph = self
            .mapping
            .graph(&msg, msg.header.stamp.label(), None, &mut skipped);
        for (why, n) in skipped {
            let stamp = format!("message stamped {}", msg.header.stamp.label());
            self.count(why, n, &stamp);
        }
        let Some(graph) = graph else {
            return Ok(None);
        };
        let Some(p) = self.probabilities(&graph)? else {
            return Ok(None);
        };
        // One track per camera frame: the stamp that names the graph changes
        // with every message.
        let p = self.smoother.smooth(&msg.header.frame_id, "", &p);
        let writer =
            PredictionWriter::graphs(Format::Jsonl, &self.labels, self.threshold, false, false);
        writer.line(out, &Subject::of(&graph), &p, &[], Vec::new())?;
        out.flush()?;
        self.answered += 1;
        Ok(Some(Classification {
            header: msg.header,
            results: hypotheses(&self.labels, &p, self.threshold),
        }))
    }

    /// The graph's probabilities, or `None` when the model cannot read it
    /// (counted). A word-vector file that cannot be read is an error.
    fn probabilities(&mut self, graph: &Graph) -> Result<Option<Vec<f32>>> {
        self.model.learn_classes(std::slice::from_ref(graph))?;
        let encoded = match self
            .model
            .encoder()
            .encode_unlabelled(graph, Path::new(SOURCE))
        {
            Ok(e) => e,
            Err(e) => {
                self.skip("graphs the model cannot read", &e.message);
                return Ok(None);
            }
        };
        self.unseen
            .count(graph, &self.model.checkpoint.card.objects);
        Ok(self
            .model
            .predict(std::slice::from_ref(&encoded))
            .into_iter()
            .next())
    }

    fn diagnose(&self, diagnostics: &mut node::Diagnostics, now: bool) {
        diagnostics.tick(
            &[("received", self.received), ("answered", self.answered)],
            &self.skipped,
            now,
        );
    }

    fn summary(&self) {
        eprintln!(
            "hoi ros2: {} received, {} answered",
            report::plural(self.received as usize, "message"),
            self.answered
        );
        for (why, n) in &self.skipped {
            eprintln!("skipped {n}: {why}");
        }
        let mapped_to = &self.model.checkpoint.card.config.data.unknown_object;
        if let Some(note) = mapped_to.as_deref().and_then(|to| self.unseen.note(to)) {
            eprintln!("{note}");
        }
    }
}
