//! The shapes every reader gives: a [`Graph`] of named [`Node`]s at 3-D
//! positions (the rows that share sample, frame and robot), and a
//! [`Dataset`] of them with what the input said about its columns and
//! recordings ([`Grouping`]).

use std::collections::HashMap;

/// One detected object.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Node {
    pub object: String,
    pub pos: [f32; 3],
    /// 1-based line of the row that gave this node (for error messages).
    pub line: u64,
    /// The human pose vector (`pose_*` columns) when this row carries one: the
    /// anchor row of a frame, in sequence data. Empty otherwise.
    pub pose: Vec<f32>,
    /// Appearance features (`feat_*` columns), empty when the file has none.
    pub feat: Vec<f32>,
    /// The `confidence` column (a pose estimator's keypoint score, a
    /// detector's score), `None` where the row gives none. Rows below
    /// `data.min_keypoint_confidence` never become nodes.
    pub confidence: Option<f32>,
}

/// The rows that share (`sample`, `frame`, `robot`): one scene graph.
#[derive(Debug, Clone, PartialEq)]
pub struct Graph {
    pub sample: String,
    pub frame: u64,
    pub robot: String,
    /// `None` when the input has no label (inference).
    pub label: Option<String>,
    pub nodes: Vec<Node>,
}

impl Graph {
    /// The line of the graph's first row.
    pub fn line(&self) -> u64 {
        self.nodes.first().map_or(0, |n| n.line)
    }

    /// The graph in a message: `graph (sample "s", frame 3, robot "r1")`, or
    /// `graph (sample "s")` for data without frame / robot columns (whose
    /// graphs read as frame 0 of robot "0"), so that a message names nothing
    /// the data does not have.
    pub fn described(&self) -> String {
        if self.frame == 0 && self.robot == "0" {
            format!("graph (sample {:?})", self.sample)
        } else {
            format!(
                "graph (sample {:?}, frame {}, robot {:?})",
                self.sample, self.frame, self.robot
            )
        }
    }
}

/// A loaded dataset: graphs in order of first appearance, and what was skipped.
#[derive(Debug, Clone, Default)]
pub struct Dataset {
    pub graphs: Vec<Graph>,
    /// Rows the seed's wide format says to skip (empty fields, fewer than two nodes).
    pub skipped_rows: usize,
    /// Canonical rows dropped for a `confidence` below `data.min_keypoint_confidence`.
    pub masked_rows: usize,
    /// Whether the input had `frame` / `robot` columns (inference echoes them).
    pub has_frame: bool,
    pub has_robot: bool,
    /// Number of `pose_*` / `feat_*` columns (0 when absent).
    pub pose_dim: usize,
    pub feat_dim: usize,
    /// Which recording each sample comes from, where the input says.
    pub groups: Grouping,
}

/// Which recording (session, scene) each sample comes from, where the input
/// says: a split keeps a recording's samples on one side (`train::split`).
#[derive(Debug, Clone, Default, PartialEq)]
pub enum Grouping {
    /// The input names none: every sample stands alone.
    #[default]
    None,
    /// A `group` column: sample → group.
    Column(HashMap<String, String>),
    /// A wide folder: each row is a sample `<stem>:<line>`, and the rows of a
    /// pattern file are consecutive frames of one recording, named by its stem.
    PatternFiles,
}

impl Grouping {
    /// The group of `sample` (the sample itself where the input names none).
    pub fn of<'a>(&'a self, sample: &'a str) -> &'a str {
        match self {
            Grouping::None => sample,
            Grouping::Column(m) => m.get(sample).map_or(sample, String::as_str),
            Grouping::PatternFiles => sample.rsplit_once(':').map_or(sample, |(stem, _)| stem),
        }
    }
}
