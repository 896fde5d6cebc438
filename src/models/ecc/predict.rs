//! ECC prediction: the network a trained ECC checkpoint answers with
//! ([`EccNetwork`], a [`GraphNetwork`] of a [`GraphModel`]), and class logits
//! for many encoded graphs in batches, one forward pass per graph size (no
//! padding) and at most [`EVAL_BATCH`] graphs per pass.

use crate::models::ecc::config::EccConfig;
use anyhow::Result;
use burn::tensor::Device;

use super::fused::{self, FusedEcc};
use super::host::{HostEcc, Workspace};
use super::network::{EccArchitecture, EccNet};
use crate::checkpoint::Checkpoint;
use crate::config::Backend;
use crate::models::logits::EVAL_BATCH;
use crate::models::scene::encoding::{EncodedGraph, logits_in_batches};
use crate::models::scene::model::{GraphModel, GraphNetwork};

/// From this many graphs in one call, the fused pass answers instead of the
/// host path's graph-at-a-time loop (which allocates nothing, for a robot
/// answering one graph at a time).
const FUSED_FROM: usize = 16;

/// A trained ECC network ready to answer: the tensor network, and on the CPU
/// the host fast path and the fused pass.
pub struct EccNetwork {
    arch: EccArchitecture,
    net: EccNet,
    device: Device,
    edge_distance: bool,
    max_nodes: usize,
    word_vectors: Option<std::path::PathBuf>,
    /// On the CPU, the allocation-free host path answers (measured several times
    /// faster than a tensor forward pass, see BENCHMARKS.md); the tensor network
    /// is kept for the architectures the host path does not cover.
    host: Option<(HostEcc, Workspace)>,
    /// On the CPU, many graphs at once go through the fused pass: one matrix
    /// product per layer and graph size, on every core.
    fused: Option<FusedEcc>,
}

/// The model of a loaded ECC checkpoint (see [`crate::models::load`]).
pub fn load(checkpoint: Checkpoint, backend: Backend) -> Result<GraphModel> {
    let device = crate::device::select(backend)?;
    let net = EccNet::from_checkpoint(&checkpoint, &device)?;
    let card = &checkpoint.card;
    let mut network = EccNetwork {
        arch: EccArchitecture::of_card(card)?,
        net,
        device,
        edge_distance: card.config.graph.edge_distance,
        max_nodes: card.config.data.max_nodes,
        word_vectors: card.config.section::<EccConfig>().word_vectors.clone(),
        host: None,
        fused: None,
    };
    if backend != Backend::Wgpu {
        network.build_host()?;
    }
    GraphModel::new(checkpoint, Box::new(network))
}

impl EccNetwork {
    fn build_host(&mut self) -> Result<()> {
        let tensors = crate::checkpoint::weights::collect(&self.net);
        let host = HostEcc::new(&self.arch, self.edge_distance, &tensors)?;
        self.host = host.map(|h| {
            let ws = h.workspace(self.max_nodes);
            (h, ws)
        });
        self.fused = match fused::unsupported(&self.arch, self.edge_distance, false) {
            None => Some(FusedEcc::new(&self.arch, &tensors, false)?),
            Some(_) => None,
        };
        Ok(())
    }
}

impl GraphNetwork for EccNetwork {
    fn logits(&mut self, graphs: &[EncodedGraph]) -> Vec<Vec<f32>> {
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
        logits(&self.net, graphs, self.edge_distance, &self.device)
    }

    fn word_vectors(&self) -> Option<(std::path::PathBuf, usize)> {
        let path = self.word_vectors.clone()?;
        Some((path, self.arch.ecc.embedding_dim))
    }

    fn append_embedding_rows(&mut self, rows: Vec<f32>) -> Result<()> {
        self.net.append_embedding_rows(rows);
        if self.host.is_some() {
            self.build_host()?;
        }
        Ok(())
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
    logits_in_batches(graphs, batch_size, |refs| {
        net.forward_by_size(refs, edge_distance, device)
    })
}
