//! GATv2 graph attention (Brody, Alon & Yahav, 2022) on fully connected scene
//! graphs, as PyTorch Geometric's `GATv2Conv(edge_dim = K, concat = True,
//! share_weights = False, add_self_loops = False)` computes it on the graph
//! with every ordered pair of nodes and a self loop on each:
//!
//! ```text
//! m_ij^h  = W_l^h x_j + W_r^h x_i + W_e^h L_ji          (L_ii = 0)
//! α_ij^h  = softmax_j( a_h · LeakyReLU(m_ij^h) )
//! x_i'    = ReLU( ‖_h Σ_j α_ij^h W_l^h x_j + b )
//! ```
//!
//! with L_ji = pos_j − pos_i (then |pos_j − pos_i| with `graph.edge_distance`).
//! Node inputs are a learned class embedding; a max pool over the nodes and
//! the same fully connected head as the ECC network give the logits.
//!
//! The graphs are small (2–10 nodes), so a batch is dense: [B, N, N, H, C]
//! for the messages, masked where node j is padding.

use anyhow::Result;
use burn::module::{Module, Param};
use burn::nn::{Dropout, DropoutConfig, Linear};
use burn::tensor::activation::{leaky_relu, relu, softmax};
use burn::tensor::{Bool, Device, Tensor, TensorData};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use super::config::GatConfig;
use crate::models::init::{
    check_dims, check_dropout, linear, linear_parameters, normal, param, uniform,
};
use crate::models::scene::encoding::{Batch, EncodedGraph, by_size};

/// Everything needed to rebuild the network's shape (saved with every checkpoint).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GatArchitecture {
    pub vocabulary_size: usize,
    pub classes: usize,
    pub edge_dim: usize,
    pub gat: GatConfig,
}

impl GatArchitecture {
    /// The architecture a checkpoint's card holds.
    pub fn of_card(card: &crate::checkpoint::Card) -> Result<Self> {
        card.architecture.parse("gat")
    }

    /// The number of parameters [`GatNet::init`] allocates, counted without
    /// allocating, or why `init` could not build this architecture.
    pub fn parameter_count(&self) -> Result<u128> {
        let g = &self.gat;
        if g.widths.is_empty() {
            anyhow::bail!("gat.widths is empty: expected at least one layer");
        }
        check_dims(
            &[
                ("vocabulary size", self.vocabulary_size),
                ("classes", self.classes),
                ("edge_dim", self.edge_dim),
                ("gat.embedding_dim", g.embedding_dim),
                ("gat.heads", g.heads),
            ],
            &[("gat.widths", &g.widths), ("gat.fc", &g.fc)],
        )?;
        check_dropout("gat.dropout", g.dropout)?;
        let h = g.heads as u128;
        let mut n = (self.vocabulary_size as u128) * (g.embedding_dim as u128);
        let mut din = g.embedding_dim;
        for &c in &g.widths {
            let out = g.heads * c;
            // lin_l and lin_r with biases, lin_edge without, att, bias.
            n += 2 * linear_parameters(din, out);
            n += (self.edge_dim as u128) * (out as u128);
            n += h * (c as u128) + out as u128;
            din = out;
        }
        for &f in g.fc.iter().chain(std::iter::once(&self.classes)) {
            n += linear_parameters(din, f);
            din = f;
        }
        Ok(n)
    }
}

/// One GATv2 layer (PyG's `GATv2Conv` parameters, burn's [in, out] layout).
#[derive(Module, Debug)]
pub struct GatLayer {
    /// W_l: the source (message) transform, [in, H·C].
    pub lin_l: Linear,
    /// W_r: the target transform, [in, H·C].
    pub lin_r: Linear,
    /// W_e: the edge attribute transform, [K, H·C], no bias.
    pub lin_edge: Param<Tensor<2>>,
    /// a: [H, C].
    pub att: Param<Tensor<2>>,
    /// [H·C]
    pub bias: Param<Tensor<1>>,
    #[module(skip)]
    pub heads: usize,
    #[module(skip)]
    pub channels: usize,
    #[module(skip)]
    pub negative_slope: f64,
}

/// Glorot (Xavier) uniform, PyG's initialisation of GATv2Conv's weights.
fn glorot(rng: &mut ChaCha8Rng, fan_in: usize, fan_out: usize) -> Vec<f32> {
    let bound = (6.0 / (fan_in + fan_out) as f32).sqrt();
    uniform(rng, fan_in * fan_out, bound)
}

impl GatLayer {
    fn init(
        rng: &mut ChaCha8Rng,
        din: usize,
        c: usize,
        k: usize,
        g: &GatConfig,
        device: &Device,
    ) -> Self {
        let out = g.heads * c;
        let transform = |rng: &mut ChaCha8Rng| {
            let w = glorot(rng, din, out);
            Linear {
                weight: param(w, [din, out], device),
                bias: Some(param(vec![0.0; out], [out], device)),
            }
        };
        let lin_l = transform(rng);
        let lin_r = transform(rng);
        let e = glorot(rng, k, out);
        let a = glorot(rng, g.heads, c);
        Self {
            lin_l,
            lin_r,
            lin_edge: param(e, [k, out], device),
            att: param(a, [g.heads, c], device),
            bias: param(vec![0.0; out], [out], device),
            heads: g.heads,
            channels: c,
            negative_slope: g.negative_slope,
        }
    }

    /// x: [B·N, in] → [B·N, H·C]; `allowed` [B, N(i), N(j), 1] says which j
    /// node i attends to.
    fn forward(&self, x: Tensor<2>, batch: &Batch, allowed: &Tensor<4, Bool>) -> Tensor<2> {
        let (b, n, k) = (batch.graphs, batch.nodes, batch.edge_dim);
        let (h, c) = (self.heads, self.channels);
        let xl = self.lin_l.forward(x.clone()).reshape([b, n, h, c]);
        let xr = self.lin_r.forward(x).reshape([b, n, h, c]);
        // Edge j → i sits at [b, i, j]; self loops (and padding) carry zeros.
        let edges = batch
            .edges
            .clone()
            .narrow(3, 0, k)
            .reshape([b * n * n, k])
            .matmul(self.lin_edge.val())
            .reshape([b, n, n, h, c]);
        let m = xl.clone().reshape([b, 1, n, h, c]) + xr.reshape([b, n, 1, h, c]) + edges;
        let score = (leaky_relu(m, self.negative_slope) * self.att.val().reshape([1, 1, 1, h, c]))
            .sum_dim(4)
            .reshape([b, n, n, h]);
        let score = score.mask_fill(
            allowed.clone().bool_not().expand([b, n, n, h]),
            f32::NEG_INFINITY,
        );
        // α [B, N(i), N(j), H] → [B, H, N(i), N(j)] against x_l [B, H, N(j), C].
        let alpha = softmax(score, 2).permute([0, 3, 1, 2]);
        let out = alpha
            .matmul(xl.permute([0, 2, 1, 3]))
            .permute([0, 2, 1, 3])
            .reshape([b * n, h * c]);
        relu(out + self.bias.val().unsqueeze_dim(0))
    }
}

#[derive(Module, Debug)]
pub struct GatNet {
    /// [vocabulary, embedding_dim]: the learned class embedding (node input).
    pub embedding: Param<Tensor<2>>,
    pub layers: Vec<GatLayer>,
    /// Hidden FC layers then the classifier.
    pub head: Vec<Linear>,
    pub dropout: Dropout,
}

impl GatNet {
    /// A network drawn from `seed` on the host, so that every backend starts
    /// from the same weights: PyG's initialisation for the attention layers
    /// (Glorot weights, zero biases), PyTorch's for the embedding and head.
    pub fn init(arch: &GatArchitecture, seed: u64, device: &Device) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let g = &arch.gat;
        let embedding = param(
            normal(&mut rng, arch.vocabulary_size * g.embedding_dim),
            [arch.vocabulary_size, g.embedding_dim],
            device,
        );
        let mut layers = Vec::new();
        let mut din = g.embedding_dim;
        for &c in &g.widths {
            layers.push(GatLayer::init(&mut rng, din, c, arch.edge_dim, g, device));
            din = g.heads * c;
        }
        let mut head = Vec::new();
        for &f in g.fc.iter().chain(std::iter::once(&arch.classes)) {
            head.push(linear(&mut rng, din, f, device));
            din = f;
        }
        Self {
            embedding,
            layers,
            head,
            dropout: DropoutConfig::new(g.dropout).init(),
        }
    }

    /// The network of a checkpoint, with its weights, on `device`.
    pub fn from_checkpoint(ck: &crate::checkpoint::Checkpoint, device: &Device) -> Result<Self> {
        let arch = GatArchitecture::of_card(&ck.card)?;
        ck.network(arch.parameter_count(), || Self::init(&arch, 0, device))
    }

    /// Class logits of `graphs`, one forward pass per graph size (no
    /// padding), rows in the returned order (indices into `graphs`).
    pub fn forward_by_size(
        &self,
        graphs: &[&EncodedGraph],
        edge_distance: bool,
        device: &Device,
    ) -> (Tensor<2>, Vec<usize>) {
        by_size(graphs, edge_distance, device, |batch| self.forward(batch))
    }

    /// Class logits, [B, classes].
    pub fn forward(&self, batch: &Batch) -> Tensor<2> {
        let (b, n) = (batch.graphs, batch.nodes);
        let device = batch.edges.device();
        // Node i attends to every real node j ≠ i and to itself (a padded
        // slot only to itself, so that its softmax stays finite).
        let eye: Vec<bool> = (0..b * n * n).map(|x| (x % (n * n)) / n == x % n).collect();
        let eye = Tensor::<3, Bool>::from_data(TensorData::new(eye, [b, n, n]), &device);
        let allowed = batch.edge_mask.clone().bool_or(eye).reshape([b, n, n, 1]);
        let mut x = self.embedding.val().select(0, batch.classes.clone());
        for layer in &self.layers {
            x = layer.forward(x, batch, &allowed);
        }
        let d = x.dims()[1];
        let padding = batch.padding.clone().expand([b, n, d]);
        let mut y = x
            .reshape([b, n, d])
            .mask_fill(padding, f32::NEG_INFINITY)
            .max_dim(1)
            .reshape([b, d]);
        for (i, lin) in self.head.iter().enumerate() {
            y = lin.forward(self.dropout.forward(y));
            if i + 1 < self.head.len() {
                y = relu(y);
            }
        }
        y
    }
}
