//! The seam's model of windows of frames from several robots
//! ([`super::Trained::Windows`]): what `hoi infer`, `hoi eval`, `hoi
//! report` and `hoi robot` ask of a trained one, so that they name no
//! family. GCN-GRU (`models/gcn_gru/predict.rs`) is the one there is.
//!
//! A window is `steps` frames `stride` apart. Each robot turns its view of
//! a frame into an embedding it shares with the fleet ([`View`]); a robot
//! answers a frame from the embeddings it holds of the window's steps
//! ([`StepViews`]), or, reading every robot's rows itself, through a
//! [`WindowTracker`].

use std::path::Path;

use anyhow::Result;

use crate::checkpoint::Checkpoint;
use crate::data::{Graph, Vocabulary};

/// A trained model that answers robots' views of a sequence of frames.
pub trait WindowModel: Send + Sync {
    /// The checkpoint it was loaded from: its card holds the config, the
    /// vocabularies and the calibration.
    fn checkpoint(&self) -> &Checkpoint;

    /// The classes it answers, in the order of its probabilities.
    fn labels(&self) -> &Vocabulary {
        &self.checkpoint().card.labels
    }

    /// The robot slots of the model (sorted ids).
    fn robots(&self) -> &Vocabulary;

    /// The robot slots it answers for.
    fn views(&self) -> &[usize];

    /// The frames of a window.
    fn window(&self) -> WindowShape;

    /// The row vectors a view carries: (`pose_*`, `feat_*`) lengths.
    fn input_widths(&self) -> (usize, usize);

    /// Length of a shared embedding.
    fn embedding_width(&self) -> usize;

    /// A short id of the weights: robots drop messages from another model.
    fn id(&self) -> String {
        self.checkpoint()
            .card
            .tensors_sha256
            .chars()
            .take(16)
            .collect()
    }

    /// Refuses input that has no frames (single scene graphs) before any
    /// work, saying what the model answers.
    fn check_input(&self, has_frame: bool, file: &Path) -> Result<()>;

    /// The evaluation windows of labelled sequences: their labels and
    /// predicted probabilities.
    fn evaluate(&self, graphs: &[Graph], file: &Path) -> Result<(Vec<usize>, Vec<Vec<f32>>)>;

    /// Follows streams of frames from every robot, answering each view once
    /// its window is full.
    fn tracker(&self) -> Box<dyn WindowTracker + '_>;

    /// What one robot makes of its rows of a frame (`None`: the worker is
    /// not in it).
    fn view(&self, g: &Graph, file: &Path) -> Result<Option<View>>;

    /// Probabilities, seen from robot slot `own`, from the embeddings of
    /// the window's steps (oldest first), calibrated as the run says.
    fn predict_views(&self, own: usize, steps: &[StepViews<'_>]) -> Vec<f32>;
}

/// A window's length: `steps` frames, `stride` frames apart.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct WindowShape {
    /// Frames a window holds (T + 1: the frame answered and T before it).
    pub steps: usize,
    /// Frames between two steps.
    pub stride: u64,
}

impl WindowShape {
    /// Frames from a window's first to its last.
    pub fn span(self) -> u64 {
        (self.steps as u64).saturating_sub(1) * self.stride
    }
}

/// One robot's view of one frame: the embedding it shares, and the
/// worker's pose where the detector gave one.
pub struct View {
    pub embedding: Vec<f32>,
    pub pose: Option<Vec<f32>>,
}

/// One step of a window as a robot holds it: each robot's shared embedding,
/// in robot order (`None` = did not see the worker), and the own pose.
pub type StepViews<'a> = (Vec<Option<&'a [f32]>>, Option<&'a [f32]>);

/// Frames in, answers out, as they become possible.
pub trait WindowTracker {
    /// Takes one robot's graph of a frame; returns the answers the frames
    /// it completes allow.
    fn push(&mut self, g: Graph, file: &Path) -> Result<Vec<Prediction>>;

    /// The input ended (or a source said its frame is complete): answers
    /// every frame still held.
    fn finish(&mut self, file: &Path) -> Result<Vec<Prediction>>;
}

/// One robot's answer for one frame.
#[derive(Debug, Clone, PartialEq)]
pub struct Prediction {
    pub sample: String,
    pub frame: u64,
    pub robot: String,
    pub probabilities: Vec<f32>,
    /// The robots whose view of this frame took part.
    pub seen_by: Vec<String>,
}
