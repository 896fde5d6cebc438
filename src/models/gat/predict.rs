//! GAT prediction: the network a trained GAT checkpoint answers with, a
//! [`GraphNetwork`] of a [`GraphModel`], on any backend.

use anyhow::Result;
use burn::tensor::Device;

use super::network::GatNet;
use crate::checkpoint::Checkpoint;
use crate::config::Backend;
use crate::models::logits::EVAL_BATCH;
use crate::models::scene::encoding::{EncodedGraph, logits_in_batches};
use crate::models::scene::model::{GraphModel, GraphNetwork};

/// A trained GAT network on its device.
pub struct GatNetwork {
    net: GatNet,
    device: Device,
    edge_distance: bool,
}

/// The model of a loaded GAT checkpoint (see [`crate::models::load`]).
pub fn load(checkpoint: Checkpoint, backend: Backend) -> Result<GraphModel> {
    let device = crate::device::select(backend)?;
    let network = GatNetwork {
        net: GatNet::from_checkpoint(&checkpoint, &device)?,
        device,
        edge_distance: checkpoint.card.config.graph.edge_distance,
    };
    GraphModel::new(checkpoint, Box::new(network))
}

impl GraphNetwork for GatNetwork {
    fn logits(&mut self, graphs: &[EncodedGraph]) -> Vec<Vec<f32>> {
        logits(&self.net, graphs, self.edge_distance, &self.device)
    }
}

/// Class logits for each graph, in order, at most [`EVAL_BATCH`] graphs a pass.
pub fn logits(
    net: &GatNet,
    graphs: &[EncodedGraph],
    edge_distance: bool,
    device: &Device,
) -> Vec<Vec<f32>> {
    logits_in_batches(graphs, EVAL_BATCH, |refs| {
        net.forward_by_size(refs, edge_distance, device)
    })
}
