//! The `[data]` and `[graph]` sections: where the data is, how it is
//! split, and what a read may take in.

use std::path::PathBuf;

use anyhow::{Result, bail};
use serde::{Deserialize, Serialize};

use crate::data::Limits;

/// How samples are divided into train / validation / test (`data.split`).
/// Frames of one recording are near copies of each other, so a split that puts
/// neighbours on both sides measures memory, not recognition.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum SplitRule {
    /// `time` for a wide folder (its rows are consecutive frames), `group` for
    /// a file with a `group` column, `sample` otherwise.
    #[default]
    Auto,
    /// Whole samples at random: right when samples are independent episodes.
    Sample,
    /// Whole groups (recordings, sessions) at random, stratified by label.
    Group,
    /// Within each group, contiguous blocks in recording order (train, then
    /// validation, then test), `data.split_gap` samples left out after each border.
    Time,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DataConfig {
    /// Training data: a canonical CSV file or a folder in the seed's wide format.
    pub path: Option<PathBuf>,
    /// Separate test data; when set, `test_fraction` is ignored.
    pub test_path: Option<PathBuf>,
    /// Fraction of the samples held out for the final test report.
    pub test_fraction: f64,
    /// Fraction of the remaining (non-test) samples used for validation.
    pub val_fraction: f64,
    /// Graphs with fewer nodes are a data error.
    pub min_nodes: usize,
    /// Graphs with more nodes are a limit error (protects memory: padding is N²).
    pub max_nodes: usize,
    /// A node with |x|, |y| or |z| above this many metres is a data error in a
    /// file and a skipped graph in a live stream (`data::room`).
    pub max_position: f32,
    /// A longer line of input is a limit error (the CSV parser holds a whole line).
    pub max_line_bytes: usize,
    /// A loaded file with more rows is a limit error: a dataset is held in memory,
    /// up to about 500 bytes a row (measured with 2-node graphs: 4 million rows
    /// took 2.0 GB). `hoi infer` on stdin streams instead.
    pub max_rows: usize,
    /// A canonical row whose `confidence` is below this is dropped (a missed or
    /// unsure keypoint is no node, never a point at the origin). Rows without a
    /// confidence are always read.
    pub min_keypoint_confidence: f64,
    /// At eval / infer time, an object class not seen in training is an error unless
    /// this names a training class to map it to.
    pub unknown_object: Option<String>,
    /// The human's class: augmentation never removes it.
    pub anchor: String,
    /// How samples are divided ([`SplitRule`]).
    pub split: SplitRule,
    /// In a `time` split, the samples (scenes) left out after each border
    /// between blocks, so that no two neighbouring frames sit on two sides.
    pub split_gap: usize,
    /// Cross-validation (`hoi cv` sets these): with `folds` = K ≥ 2, the test
    /// side is fold `fold` of K (by the split rule's units), the other folds
    /// train, `val_fraction` of their units held out for validation; 0 = an
    /// ordinary split by the fractions.
    pub folds: usize,
    pub fold: usize,
}

impl Default for DataConfig {
    fn default() -> Self {
        Self {
            path: None,
            test_path: None,
            test_fraction: 0.2,
            val_fraction: 0.1,
            min_nodes: 2,
            // The reader's own defaults (a test holds `limits()` to them).
            max_nodes: Limits::default().max_nodes,
            max_position: Limits::default().max_position,
            max_line_bytes: Limits::default().max_line_bytes,
            max_rows: Limits::default().max_rows,
            min_keypoint_confidence: 0.3,
            unknown_object: None,
            anchor: "face".into(),
            split: SplitRule::Auto,
            split_gap: 2,
            folds: 0,
            fold: 0,
        }
    }
}

#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GraphConfig {
    /// Append the Euclidean distance to each edge's relative position vector.
    pub edge_distance: bool,
}

impl DataConfig {
    /// What one read may take in, as `[data]` says.
    pub fn limits(&self) -> Limits {
        Limits {
            max_line_bytes: self.max_line_bytes,
            max_rows: self.max_rows,
            max_nodes: self.max_nodes,
            max_position: self.max_position,
            min_confidence: self.min_keypoint_confidence as f32,
        }
    }

    /// The `[data]` ranges and how its split settings fit together.
    pub(super) fn validate(&self) -> Result<()> {
        if !(0.0..1.0).contains(&self.test_fraction) {
            bail!(
                "data.test_fraction = {} is out of range: expected 0 <= value < 1",
                self.test_fraction
            );
        }
        if self.folds == 1 || (self.folds > 0 && self.fold >= self.folds) {
            bail!(
                "data.folds = {}, data.fold = {}: expected folds >= 2 and 0 <= fold < folds (or folds = 0)",
                self.folds,
                self.fold
            );
        }
        if self.folds > 0 && self.test_path.is_some() {
            bail!(
                "data.folds: cross-validation tests on its own folds; leave data.test_path unset"
            );
        }
        if !(0.0..1.0).contains(&self.val_fraction) {
            bail!(
                "data.val_fraction = {} is out of range: expected 0 <= value < 1",
                self.val_fraction
            );
        }
        if self.max_line_bytes < 1 || self.max_rows < 1 {
            bail!(
                "data.max_line_bytes = {} and data.max_rows = {}: expected both at least 1",
                self.max_line_bytes,
                self.max_rows
            );
        }
        if self.min_nodes < 1 {
            bail!("data.min_nodes = 0 is out of range: expected at least 1");
        }
        if self.max_nodes < self.min_nodes {
            bail!(
                "data.max_nodes = {} is below data.min_nodes = {}",
                self.max_nodes,
                self.min_nodes
            );
        }
        if !(0.0..=1.0).contains(&self.min_keypoint_confidence) {
            bail!(
                "data.min_keypoint_confidence = {} is out of range: expected 0 to 1 (0: keep every row)",
                self.min_keypoint_confidence
            );
        }
        if self.max_position.is_nan() || self.max_position <= 0.0 {
            bail!(
                "data.max_position = {} is out of range: expected metres above 0 (inf: no bound)",
                self.max_position
            );
        }
        Ok(())
    }
}
