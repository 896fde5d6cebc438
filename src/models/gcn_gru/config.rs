//! The `[sequence]`, `[gcn]` and `[temporal]` sections: which windows of
//! frames are examples, the per-robot star-graph GCN, and the fusion, GRU and
//! head over time.

use anyhow::{Result, bail};
use serde::{Deserialize, Serialize};

use crate::config::families::Answers;
use crate::config::sections::SectionSpec;
use crate::config::{Config, FamilyInfo};

/// How a star graph's edge weight follows from the centre–object distance d.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum EdgeWeight {
    /// w = d, as the seed's adjacency (A_1j = d_j).
    Distance,
    /// w = 1 / max(d, 0.1 m): near objects weigh more.
    Inverse,
    /// w = exp(−d² / 2σ²), σ = `gcn.sigma`.
    Gaussian,
}

/// Which node output is the graph's embedding.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum GcnReadout {
    /// The centre (the human), as the seed.
    Centre,
    /// The mean over the graph's nodes.
    Mean,
}

/// How a robot combines the other robots' embeddings of a time step.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Fusion {
    /// One slot per other robot in a fixed order (robot ids sorted), zeros and a
    /// 0 flag for a robot that did not see the worker.
    Concat,
    /// The mean of the embeddings that are there, and the fraction that is:
    /// independent of the robots' order and number.
    Mean,
}

/// Sequence data (GCN-GRU): which windows of frames are examples.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SequenceConfig {
    /// T: past time steps before the current one (the seed's T-1 … T-3).
    pub history: usize,
    /// Frames between two time steps of a window (30 fps data: 10 = 1/3 s).
    pub stride: u64,
    /// Frames between the ends of two training / evaluation windows.
    pub every: u64,
    /// Use the first N robot ids (sorted) of the training data; 0 = all.
    pub robots: usize,
    /// The robots whose point of view the model predicts from (each fusing the
    /// others' embeddings); empty = every robot.
    pub views: Vec<String>,
}

impl Default for SequenceConfig {
    fn default() -> Self {
        Self {
            history: 3,
            stride: 10,
            every: 10,
            robots: 0,
            views: vec![],
        }
    }
}

/// The per-robot star-graph GCN.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GcnConfig {
    /// Size of the learned class embedding (node input).
    pub embedding_dim: usize,
    /// Output width of each GCN layer (2 layers of 128 in the seed).
    pub widths: Vec<usize>,
    pub edge_weight: EdgeWeight,
    /// σ of the Gaussian edge weight, metres.
    pub sigma: f64,
    /// Append each node's position (robot frame) to its input.
    pub node_position: bool,
    /// Append each node's `feat_*` columns to its input.
    pub node_features: bool,
    pub readout: GcnReadout,
}

impl Default for GcnConfig {
    fn default() -> Self {
        Self {
            embedding_dim: 32,
            widths: vec![128, 128],
            edge_weight: EdgeWeight::Distance,
            sigma: 2.0,
            node_position: true,
            node_features: false,
            readout: GcnReadout::Centre,
        }
    }
}

/// The temporal model: per-step inputs, fusion over robots, GRU, head.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TemporalConfig {
    /// Feed the pose vector (`pose_*` on the anchor row) at every step.
    pub pose: bool,
    /// Its length (17 keypoints × 2 in the seed).
    pub pose_dim: usize,
    pub fusion: Fusion,
    /// GRU hidden size.
    pub hidden: usize,
    /// Hidden sizes of the FC head after the GRU.
    pub fc: Vec<usize>,
    /// Dropout before each FC layer, during training only.
    pub dropout: f64,
}

impl Default for TemporalConfig {
    fn default() -> Self {
        Self {
            pose: true,
            pose_dim: 34,
            fusion: Fusion::Concat,
            hidden: 128,
            fc: vec![],
            dropout: 0.0,
        }
    }
}

impl SequenceConfig {
    /// The `[sequence]` frame distances.
    /// Rejects values no run could use, naming the key.
    pub fn validate(&self) -> Result<()> {
        if self.stride == 0 {
            bail!("sequence.stride = 0 is out of range: expected at least 1 frame");
        }
        if self.every == 0 {
            bail!("sequence.every = 0 is out of range: expected at least 1 frame");
        }
        Ok(())
    }
}

impl GcnConfig {
    /// The `[gcn]` sizes and edge weight.
    /// Rejects values no run could use, naming the key.
    pub fn validate(&self) -> Result<()> {
        if self.embedding_dim == 0 {
            bail!("gcn.embedding_dim = 0 is out of range: expected at least 1");
        }
        if self.widths.is_empty() || self.widths.contains(&0) {
            bail!(
                "gcn.widths = {:?}: expected at least one layer, each wider than 0",
                self.widths
            );
        }
        if !(self.sigma.is_finite() && self.sigma > 0.0) {
            bail!(
                "gcn.sigma = {} is out of range: expected a positive number of metres",
                self.sigma
            );
        }
        Ok(())
    }
}

impl TemporalConfig {
    /// The `[temporal]` sizes, pose and dropout.
    /// Rejects values no run could use, naming the key.
    pub fn validate(&self) -> Result<()> {
        if self.hidden == 0 {
            bail!("temporal.hidden = 0 is out of range: expected at least 1");
        }
        if self.pose && self.pose_dim == 0 {
            bail!("temporal.pose_dim = 0 with temporal.pose = true: expected at least 1");
        }
        if self.fc.contains(&0) {
            bail!("temporal.fc = {:?}: sizes must be above 0", self.fc);
        }
        if !(0.0..1.0).contains(&self.dropout) {
            bail!(
                "temporal.dropout = {} is out of range: expected 0 <= value < 1",
                self.dropout
            );
        }
        Ok(())
    }
}

/// What the pipeline knows of the family without loading it: its name,
/// its section(s) and their keys ([`KEYS`]), their validation, what its
/// models answer and whether a trained run can learn more classes.
pub const FAMILY: FamilyInfo = FamilyInfo {
    name: "gcn-gru",
    sections: &[
        SectionSpec::of::<SequenceConfig>("sequence")
            .counting_from_one(&["sequence.stride", "sequence.every"]),
        SectionSpec::of::<GcnConfig>("gcn").counting_from_one(&["gcn.embedding_dim"]),
        SectionSpec::of::<TemporalConfig>("temporal").counting_from_one(&["temporal.hidden"]),
    ],
    keys: KEYS,
    validate,
    answers: Answers::Windows,
    grows: false,
};

fn validate(config: &Config) -> Result<()> {
    config.section::<SequenceConfig>().validate()?;
    config.section::<GcnConfig>().validate()?;
    config.section::<TemporalConfig>().validate()
}

/// The section's keys for `hoi config schema` and the README's reference.
pub const KEYS: &[crate::config::schema::Key] = &[
    crate::config::schema::Key {
        name: "sequence.history",
        kind: "integer",
        doc: "GCN-GRU: T, the past steps before the current one",
    },
    crate::config::schema::Key {
        name: "sequence.stride",
        kind: "integer",
        doc: "frames between two steps of a window",
    },
    crate::config::schema::Key {
        name: "sequence.every",
        kind: "integer",
        doc: "frames between the ends of two training / evaluation windows",
    },
    crate::config::schema::Key {
        name: "sequence.robots",
        kind: "integer",
        doc: "use the first N robot ids (sorted) of the data; 0 = all",
    },
    crate::config::schema::Key {
        name: "sequence.views",
        kind: "list",
        doc: "robots whose point of view the model predicts from (`[]` = all)",
    },
    crate::config::schema::Key {
        name: "gcn.embedding_dim",
        kind: "integer",
        doc: "class embedding size",
    },
    crate::config::schema::Key {
        name: "gcn.widths",
        kind: "list",
        doc: "GCN layer widths",
    },
    crate::config::schema::Key {
        name: "gcn.edge_weight",
        kind: "string",
        doc: "`distance` (w = d, the seed), `inverse` (1/max(d, 0.1)) or `gaussian`",
    },
    crate::config::schema::Key {
        name: "gcn.sigma",
        kind: "float",
        doc: "σ of the Gaussian edge weight, metres",
    },
    crate::config::schema::Key {
        name: "gcn.node_position",
        kind: "bool",
        doc: "append each node's position (robot frame) to its input",
    },
    crate::config::schema::Key {
        name: "gcn.node_features",
        kind: "bool",
        doc: "append each node's `feat_*` columns to its input",
    },
    crate::config::schema::Key {
        name: "gcn.readout",
        kind: "string",
        doc: "graph embedding: the centre's output, or `mean` over nodes",
    },
    crate::config::schema::Key {
        name: "temporal.pose",
        kind: "bool",
        doc: "feed the pose vector at every step",
    },
    crate::config::schema::Key {
        name: "temporal.pose_dim",
        kind: "integer",
        doc: "its length (`pose_*` columns)",
    },
    crate::config::schema::Key {
        name: "temporal.fusion",
        kind: "string",
        doc: "`concat` (a fixed slot per robot id, zeros + flag when missing, a one-hot of the own robot) or `mean` (of the others that saw the worker)",
    },
    crate::config::schema::Key {
        name: "temporal.hidden",
        kind: "integer",
        doc: "GRU hidden size",
    },
    crate::config::schema::Key {
        name: "temporal.fc",
        kind: "list",
        doc: "hidden FC sizes after the GRU",
    },
    crate::config::schema::Key {
        name: "temporal.dropout",
        kind: "float",
        doc: "dropout before each FC layer while training",
    },
];
