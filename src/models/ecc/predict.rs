//! ECC prediction: a trained model loaded from a checkpoint ([`EccModel`]),
//! and class probabilities for many encoded graphs in batches, one forward pass
//! per graph size (no padding) and at most [`EVAL_BATCH`] graphs per pass.

use anyhow::{Context, Result};
use burn::tensor::Device;

use super::encoding::{EncodedGraph, Encoder};
use super::fused::{self, FusedEcc};
use super::host::{HostEcc, Workspace};
use super::network::EccNet;
use crate::checkpoint::Checkpoint;
use crate::config::Backend;
use crate::data::Graph;
use crate::models::{EVAL_BATCH, logit_rows};

/// From this many graphs in one call, the fused pass answers instead of the
/// host path's graph-at-a-time loop (which allocates nothing, for a robot
/// answering one graph at a time).
const FUSED_FROM: usize = 16;

/// A trained ECC model ready to answer: the tensor network, and on the CPU the
/// host fast path.
pub struct EccModel {
    pub checkpoint: Checkpoint,
    net: EccNet,
    device: Device,
    unknown_object: Option<usize>,
    /// On the CPU, the allocation-free host path answers (measured several times
    /// faster than a tensor forward pass, see BENCHMARKS.md); the tensor network
    /// is kept for the architectures the host path does not cover.
    host: Option<(HostEcc, Workspace)>,
    /// On the CPU, many graphs at once go through the fused pass: one matrix
    /// product per layer and graph size, on every core.
    fused: Option<FusedEcc>,
    /// Names the word-vector file was searched for and lacks: not searched
    /// again (a stream that keeps sending one would re-read the file each time).
    no_vector: std::collections::BTreeSet<String>,
}

impl EccModel {
    /// The model of a loaded checkpoint (see [`crate::models::load`]).
    pub fn from_checkpoint(checkpoint: Checkpoint, backend: Backend) -> Result<Self> {
        let device = crate::device::select(backend)?;
        let net = checkpoint.network(&device)?;
        let card = &checkpoint.card;
        let unknown_object =
            match &card.config.data.unknown_object {
                Some(name) => Some(card.objects.get(name).with_context(|| {
                    format!("data.unknown_object = {name:?} is not a known class")
                })?),
                None => None,
            };
        let mut predictor = Self {
            checkpoint,
            net,
            device,
            unknown_object,
            host: None,
            fused: None,
            no_vector: Default::default(),
        };
        if backend != Backend::Wgpu {
            predictor.build_host()?;
        }
        Ok(predictor)
    }

    fn build_host(&mut self) -> Result<()> {
        let card = &self.checkpoint.card;
        let tensors = crate::checkpoint::weights::collect(&self.net);
        let host = HostEcc::new(
            card.architecture.ecc()?,
            card.config.graph.edge_distance,
            &tensors,
        )?;
        self.host = host.map(|h| {
            let ws = h.workspace(card.config.data.max_nodes);
            (h, ws)
        });
        let arch = card.architecture.ecc()?;
        self.fused = match fused::unsupported(arch, card.config.graph.edge_distance, false) {
            None => Some(FusedEcc::new(arch, &tensors, false)?),
            Some(_) => None,
        };
        Ok(())
    }

    /// With word vectors (`ecc.word_vectors`), gives each object class of `graphs`
    /// that training never saw its vector, so it can be encoded.
    pub fn learn_classes(&mut self, graphs: &[Graph]) -> Result<()> {
        let card = &self.checkpoint.card;
        let Some(path) = card.config.ecc.word_vectors.clone() else {
            return Ok(());
        };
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
        let vectors = crate::data::wordvec::load(&path, &new, card.config.ecc.embedding_dim)?;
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
            self.net.append_embedding_rows(rows);
            if self.host.is_some() {
                self.build_host()?;
            }
        }
        Ok(())
    }

    /// An encoding error, with a line on what the run expects when the input
    /// looks like sequence data (frame or robot columns): a likely mix-up of an
    /// ecc run with gcn-gru data.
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
            "this run is an ecc model: it answers single scene graphs of {}; the input has frame / robot columns, as the sequence data of gcn-gru runs does",
            self.checkpoint.card.objects.names().join(", ")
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
        if let (Some(weights), true) = (&self.fused, graphs.len() >= FUSED_FROM) {
            return fused_logits(weights, graphs);
        }
        if let Some((host, ws)) = &mut self.host {
            return graphs
                .iter()
                .map(|g| {
                    let mut l = vec![0f32; host.classes()];
                    host.logits(g, ws, &mut l);
                    l
                })
                .collect();
        }
        logits(
            &self.net,
            graphs,
            self.checkpoint.card.config.graph.edge_distance,
            &self.device,
        )
    }
}

/// Class logits for each graph, in order, through the fused pass on every core.
pub fn fused_logits(weights: &FusedEcc, graphs: &[EncodedGraph]) -> Vec<Vec<f32>> {
    let refs: Vec<&EncodedGraph> = graphs.iter().collect();
    let (flat, order) = weights.logits(&refs, crate::models::fused_ops::cores());
    let classes = flat.len() / graphs.len().max(1);
    let mut out = vec![Vec::new(); graphs.len()];
    for (i, row) in order.into_iter().zip(flat.chunks(classes.max(1))) {
        out[i] = row.to_vec();
    }
    out
}

/// Class logits for each graph, in order.
#[inline]
pub fn logits(
    net: &EccNet,
    graphs: &[EncodedGraph],
    edge_distance: bool,
    device: &Device,
) -> Vec<Vec<f32>> {
    logits_batched(net, graphs, edge_distance, device, EVAL_BATCH)
}

/// [`logits`] with a chosen number of graphs per forward pass.
#[inline]
pub fn logits_batched(
    net: &EccNet,
    graphs: &[EncodedGraph],
    edge_distance: bool,
    device: &Device,
    batch_size: usize,
) -> Vec<Vec<f32>> {
    let mut out = vec![Vec::new(); graphs.len()];
    for (c, chunk) in graphs.chunks(batch_size.max(1)).enumerate() {
        let refs: Vec<&EncodedGraph> = chunk.iter().collect();
        let (logits, order) = net.forward_by_size(&refs, edge_distance, device);
        for (i, row) in order.into_iter().zip(logit_rows(logits)) {
            out[c * batch_size.max(1) + i] = row;
        }
    }
    out
}
