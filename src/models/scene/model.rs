//! A trained model of single scene graphs, whichever network it runs
//! ([`GraphNetwork`]: ECC, GAT): the checkpoint's vocabularies turn graphs into
//! [`EncodedGraph`]s, the network gives logits, the card calibrates them.

use anyhow::{Context, Result};

use super::encoding::{EncodedGraph, Encoder};
use crate::checkpoint::Checkpoint;
use crate::config::families::{Answers, names_where};
use crate::data::Graph;

/// A network that answers encoded scene graphs: what a model family of
/// single graphs provides to [`GraphModel`].
pub trait GraphNetwork {
    /// Class logits of `graphs`, in order, before calibration.
    fn logits(&mut self, graphs: &[EncodedGraph]) -> Vec<Vec<f32>>;

    /// The word-vector file and its width, when the network's node input is
    /// fixed vectors that classes unseen in training can get too.
    fn word_vectors(&self) -> Option<(std::path::PathBuf, usize)> {
        None
    }

    /// Appends embedding rows for classes added after training (only called
    /// when [`GraphNetwork::word_vectors`] names a file).
    fn append_embedding_rows(&mut self, _rows: Vec<f32>) -> Result<()> {
        anyhow::bail!("this network has no fixed class vectors to extend")
    }
}

/// A trained model of single scene graphs, ready to answer.
pub struct GraphModel {
    pub checkpoint: Checkpoint,
    network: Box<dyn GraphNetwork>,
    unknown_object: Option<usize>,
    /// Names the word-vector file was searched for and lacks: not searched
    /// again (a stream that keeps sending one would re-read the file each time).
    no_vector: std::collections::BTreeSet<String>,
}

impl GraphModel {
    /// The model of a loaded checkpoint and the network its family built.
    pub fn new(checkpoint: Checkpoint, network: Box<dyn GraphNetwork>) -> Result<Self> {
        let card = &checkpoint.card;
        let unknown_object =
            match &card.config.data.unknown_object {
                Some(name) => Some(card.objects.get(name).with_context(|| {
                    format!("data.unknown_object = {name:?} is not a known class")
                })?),
                None => None,
            };
        Ok(Self {
            checkpoint,
            network,
            unknown_object,
            no_vector: Default::default(),
        })
    }

    /// With word vectors (`ecc.word_vectors`), gives each object class of `graphs`
    /// that training never saw its vector, so it can be encoded.
    pub fn learn_classes(&mut self, graphs: &[Graph]) -> Result<()> {
        let Some((path, dim)) = self.network.word_vectors() else {
            return Ok(());
        };
        let card = &self.checkpoint.card;
        let mut new: Vec<&str> = graphs
            .iter()
            .flat_map(|g| g.nodes.iter().map(|n| n.object.as_str()))
            .filter(|o| card.objects.get(o).is_none() && !self.no_vector.contains(*o))
            .collect();
        new.sort_unstable();
        new.dedup();
        if new.is_empty() {
            return Ok(());
        }
        let vectors = crate::data::wordvec::load(&path, &new, dim)?;
        let mut rows = Vec::new();
        for name in new {
            // Classes without a vector stay unknown: encoding reports them.
            if let Some(v) = vectors.get(name) {
                rows.extend_from_slice(v);
                self.checkpoint.card.objects.push(name);
            } else {
                self.no_vector.insert(name.to_string());
            }
        }
        if !rows.is_empty() {
            self.network.append_embedding_rows(rows)?;
        }
        Ok(())
    }

    /// An encoding error, with a line on what the run expects when the input
    /// looks like sequence data (frame or robot columns): a likely mix-up of a
    /// scene-graph run with the sequence data of gcn-gru runs.
    pub fn input_error(
        &self,
        e: crate::data::DataError,
        has_frame_or_robot: bool,
    ) -> anyhow::Error {
        let e = anyhow::Error::from(e);
        if !has_frame_or_robot {
            return e;
        }
        e.context(format!(
            "this run is {} model: it answers single scene graphs of {}; the input has frame / robot columns, as the sequence data of {} runs does",
            crate::report::with_article(self.checkpoint.card.config.model.name()),
            self.checkpoint.card.objects.names().join(", "),
            names_where(|f| f.answers == Answers::Windows)
        ))
    }

    pub fn encoder(&self) -> Encoder<'_> {
        let card = &self.checkpoint.card;
        Encoder {
            objects: &card.objects,
            labels: &card.labels,
            min_nodes: card.config.data.min_nodes,
            max_nodes: card.config.data.max_nodes,
            max_position: card.config.data.max_position,
            unknown_object: self.unknown_object,
        }
    }

    /// Class probabilities (calibrated, when the run fitted a temperature).
    pub fn predict(&mut self, graphs: &[EncodedGraph]) -> Vec<Vec<f32>> {
        let logits = self.logits(graphs);
        self.checkpoint.card.probabilities(&logits)
    }

    /// Class logits before calibration (see [`crate::checkpoint::Card::probabilities`]).
    pub fn logits(&mut self, graphs: &[EncodedGraph]) -> Vec<Vec<f32>> {
        self.network.logits(graphs)
    }
}
