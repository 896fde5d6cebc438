//! GAT prediction: the network a trained GAT checkpoint answers with, a
//! [`GraphNetwork`] of a [`GraphModel`], on any backend.

use anyhow::Result;
use burn::tensor::Device;

use super::network::GatNet;
use crate::checkpoint::Checkpoint;
use crate::config::Backend;
use crate::models::scene::encoding::EncodedGraph;
use crate::models::scene::model::{GraphModel, GraphNetwork};
use crate::models::{EVAL_BATCH, logit_rows};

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
    let mut out = vec![Vec::new(); graphs.len()];
    for (c, chunk) in graphs.chunks(EVAL_BATCH).enumerate() {
        let refs: Vec<&EncodedGraph> = chunk.iter().collect();
        let (logits, order) = net.forward_by_size(&refs, edge_distance, device);
        for (i, row) in order.into_iter().zip(logit_rows(logits)) {
            out[c * EVAL_BATCH + i] = row;
        }
    }
    out
}
