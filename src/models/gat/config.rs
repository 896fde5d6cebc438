//! The `[gat]` section: the GATv2 network's sizes.

use anyhow::{Result, bail};
use serde::{Deserialize, Serialize};

use crate::config::families::Answers;
use crate::config::sections::SectionSpec;
use crate::config::{Config, FamilyInfo};

/// The GATv2 network (`model = "gat"`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GatConfig {
    /// Size of the learned class embedding that is each node's input.
    pub embedding_dim: usize,
    /// Attention heads per layer; a layer's output is heads × its width.
    pub heads: usize,
    /// Channels per head of each GATv2 layer.
    pub widths: Vec<usize>,
    /// LeakyReLU slope inside the attention score.
    pub negative_slope: f64,
    /// Hidden sizes of the fully connected head.
    pub fc: Vec<usize>,
    /// Dropout probability before each FC layer, during training only.
    pub dropout: f64,
}

impl Default for GatConfig {
    fn default() -> Self {
        Self {
            embedding_dim: 32,
            heads: 4,
            widths: vec![16, 16],
            negative_slope: 0.2,
            fc: vec![64],
            dropout: 0.0,
        }
    }
}

impl GatConfig {
    /// Rejects values no run could use, naming the key.
    pub fn validate(&self) -> Result<()> {
        if self.embedding_dim == 0 {
            bail!("gat.embedding_dim = 0 is out of range: expected at least 1");
        }
        if self.heads == 0 {
            bail!("gat.heads = 0 is out of range: expected at least 1");
        }
        if self.widths.is_empty() || self.widths.contains(&0) {
            bail!(
                "gat.widths = {:?}: expected at least one layer, each wider than 0",
                self.widths
            );
        }
        if self.fc.contains(&0) {
            bail!("gat.fc = {:?}: sizes must be above 0", self.fc);
        }
        if !(self.negative_slope.is_finite() && self.negative_slope >= 0.0) {
            bail!(
                "gat.negative_slope = {} is out of range: expected a number of 0 or more",
                self.negative_slope
            );
        }
        if !(0.0..1.0).contains(&self.dropout) {
            bail!(
                "gat.dropout = {} is out of range: expected 0 <= value < 1",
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
    name: "gat",
    sections: &[SectionSpec::of::<GatConfig>("gat")
        // Left out while at its defaults: cards written before GAT existed
        // stay as they were.
        .omitted_while_default()
        .counting_from_one(&["gat.embedding_dim", "gat.heads"])],
    keys: KEYS,
    validate,
    answers: Answers::Graphs,
    grows: true,
};

fn validate(config: &Config) -> Result<()> {
    config.section::<GatConfig>().validate()
}

/// The section's keys for `hoi config schema` and the README's reference.
pub const KEYS: &[crate::config::schema::Key] = &[
    crate::config::schema::Key {
        name: "gat.embedding_dim",
        kind: "integer",
        doc: "learned class embedding size (node input) of `model = \"gat\"`",
    },
    crate::config::schema::Key {
        name: "gat.heads",
        kind: "integer",
        doc: "attention heads per GATv2 layer (outputs concatenated)",
    },
    crate::config::schema::Key {
        name: "gat.widths",
        kind: "list",
        doc: "channels per head of each GATv2 layer",
    },
    crate::config::schema::Key {
        name: "gat.negative_slope",
        kind: "float",
        doc: "LeakyReLU slope in the attention score (PyG's default 0.2)",
    },
    crate::config::schema::Key {
        name: "gat.fc",
        kind: "list",
        doc: "hidden FC layers after the max pool",
    },
    crate::config::schema::Key {
        name: "gat.dropout",
        kind: "float",
        doc: "dropout before each FC layer while training",
    },
];
