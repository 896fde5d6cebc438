//! The `[ecc]` section: the ECC network's sizes and reductions.

use std::path::PathBuf;

use anyhow::{Result, bail};
use serde::{Deserialize, Serialize};

use crate::config::families::Answers;
use crate::config::sections::SectionSpec;
use crate::config::{Config, FamilyInfo};

/// How a node combines its neighbours' messages.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Aggregation {
    Mean,
    Sum,
    Max,
}

/// How node embeddings become one graph embedding.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Readout {
    Max,
    Mean,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EccConfig {
    /// Size of the learned class embedding that is each node's input.
    pub embedding_dim: usize,
    /// Fixed word vectors (`word v1 … vd` lines) instead of a learned embedding;
    /// classes unseen in training then still get a vector at inference.
    pub word_vectors: Option<PathBuf>,
    /// Output width of each ECC layer.
    pub widths: Vec<usize>,
    /// Hidden sizes of the edge network; empty = one Linear layer (the seed's code).
    pub edge_hidden: Vec<usize>,
    pub aggregation: Aggregation,
    pub readout: Readout,
    /// Hidden sizes of the fully connected head.
    pub fc: Vec<usize>,
    /// Dropout probability before each FC layer, during training only.
    pub dropout: f64,
}

impl Default for EccConfig {
    fn default() -> Self {
        Self {
            embedding_dim: 300,
            word_vectors: None,
            widths: vec![32, 48, 64, 128],
            edge_hidden: vec![],
            aggregation: Aggregation::Mean,
            readout: Readout::Max,
            fc: vec![64],
            dropout: 0.0,
        }
    }
}

impl EccConfig {
    /// The `[ecc]` sizes and dropout.
    /// Rejects values no run could use, naming the key.
    pub fn validate(&self) -> Result<()> {
        if self.embedding_dim == 0 {
            bail!("ecc.embedding_dim = 0 is out of range: expected at least 1");
        }
        if self.widths.is_empty() || self.widths.contains(&0) {
            bail!(
                "ecc.widths = {:?}: expected at least one layer, each wider than 0",
                self.widths
            );
        }
        if self.edge_hidden.contains(&0) {
            bail!(
                "ecc.edge_hidden = {:?}: sizes must be above 0",
                self.edge_hidden
            );
        }
        if self.fc.contains(&0) {
            bail!("ecc.fc = {:?}: sizes must be above 0", self.fc);
        }
        if !(0.0..1.0).contains(&self.dropout) {
            bail!(
                "ecc.dropout = {} is out of range: expected 0 <= value < 1",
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
    name: "ecc",
    sections: &[SectionSpec::of::<EccConfig>("ecc").counting_from_one(&["ecc.embedding_dim"])],
    keys: KEYS,
    validate,
    answers: Answers::Graphs,
    grows: true,
};

fn validate(config: &Config) -> Result<()> {
    config.section::<EccConfig>().validate()
}

/// The section's keys for `hoi config schema` and the README's reference.
pub const KEYS: &[crate::config::schema::Key] = &[
    crate::config::schema::Key {
        name: "ecc.embedding_dim",
        kind: "integer",
        doc: "node input size",
    },
    crate::config::schema::Key {
        name: "ecc.word_vectors",
        kind: "path",
        doc: "fixed `word v1 … vd` vectors instead of a learned embedding",
    },
    crate::config::schema::Key {
        name: "ecc.widths",
        kind: "list",
        doc: "ECC layer widths",
    },
    crate::config::schema::Key {
        name: "ecc.edge_hidden",
        kind: "list",
        doc: "hidden sizes of the edge network (`[]` = one Linear)",
    },
    crate::config::schema::Key {
        name: "ecc.aggregation",
        kind: "string",
        doc: "`mean`, `sum` or `max`",
    },
    crate::config::schema::Key {
        name: "ecc.readout",
        kind: "string",
        doc: "`max` or `mean`",
    },
    crate::config::schema::Key {
        name: "ecc.fc",
        kind: "list",
        doc: "hidden FC sizes",
    },
    crate::config::schema::Key {
        name: "ecc.dropout",
        kind: "float",
        doc: "dropout before each FC layer while training",
    },
];
