//! The edge-conditioned convolution network (Simonovsky & Komodakis, 2017), as the
//! homecare seed uses it:
//!
//! ```text
//! x_i' = ReLU( W_root·x_i + AGG_{j → i} Θ(L_ji)·x_j + b )
//! ```
//!
//! where Θ is an edge network that turns the edge attribute L_ji into an in×out
//! matrix. The model is backend-agnostic: the `Device` its tensors live on decides.
//!
//! **Fast path.** When Θ is one Linear layer, Θ(L)·x = Σ_k L_k·(A_k·x) + B·x, so no
//! per-edge matrix has to exist: one matmul computes X·[A_1 … A_K | B | W_root]
//! for every node, and one batched matmul with the [B, N, N·(K+1)] edge tensor
//! aggregates. With a class-embedding input, layer 1's node transform is applied
//! to the |vocabulary|-row embedding table and then gathered.
//!
//! **Exact path.** An MLP edge network (or `exact = true`) materialises Θ(L_ji) for
//! every edge, as PyTorch Geometric's `NNConv` does. Tests hold the two paths equal.

use anyhow::Result;
use burn::module::{Module, Param};
use burn::nn::{Dropout, DropoutConfig, Linear};
use burn::tensor::activation::relu;
use burn::tensor::{Device, Int, Tensor, TensorData};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::models::ecc::config::{Aggregation, EccConfig, Readout};
use crate::models::init::{
    check_dims, check_dropout, linear, linear_parameters, normal, param, uniform,
};
use crate::models::scene::encoding::{Batch, EncodedGraph, by_size};

/// Everything needed to rebuild the network's shape (saved with every checkpoint).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EccArchitecture {
    pub vocabulary_size: usize,
    pub classes: usize,
    pub edge_dim: usize,
    pub ecc: EccConfig,
}

impl EccArchitecture {
    /// The architecture a checkpoint's card holds.
    pub fn of_card(card: &crate::checkpoint::Card) -> Result<Self> {
        card.architecture.parse("ecc")
    }

    /// The number of parameters [`EccNet::init`] allocates, counted without
    /// allocating, or why `init` could not build this architecture: a
    /// checkpoint's card is held against its tensors with it before a network
    /// is built, so an altered card cannot ask for terabytes or panic burn.
    pub fn parameter_count(&self) -> Result<u128> {
        let e = &self.ecc;
        if e.widths.is_empty() {
            anyhow::bail!("ecc.widths is empty: expected at least one layer");
        }
        let sizes = [
            ("vocabulary size", self.vocabulary_size),
            ("classes", self.classes),
            ("edge_dim", self.edge_dim),
            ("ecc.embedding_dim", e.embedding_dim),
        ];
        let lists: [(&str, &[usize]); 3] = [
            ("ecc.widths", &e.widths),
            ("ecc.edge_hidden", &e.edge_hidden),
            ("ecc.fc", &e.fc),
        ];
        check_dims(&sizes, &lists)?;
        check_dropout("ecc.dropout", e.dropout)?;
        let mut n = (self.vocabulary_size as u128) * (e.embedding_dim as u128);
        let mut din = e.embedding_dim;
        for &dout in &e.widths {
            let mut fan_in = self.edge_dim;
            for &h in e.edge_hidden.iter().chain(std::iter::once(&(din * dout))) {
                n += linear_parameters(fan_in, h);
                fan_in = h;
            }
            n += linear_parameters(din, dout);
            din = dout;
        }
        for &h in e.fc.iter().chain(std::iter::once(&self.classes)) {
            n += linear_parameters(din, h);
            din = h;
        }
        Ok(n)
    }
}

#[derive(Module, Debug)]
pub struct EccLayer {
    /// Hidden layers (ReLU between), then the layer producing in·out values.
    pub edge_net: Vec<Linear>,
    /// [in, out]
    pub root: Param<Tensor<2>>,
    /// [out]
    pub bias: Param<Tensor<1>>,
    #[module(skip)]
    pub in_dim: usize,
    #[module(skip)]
    pub out_dim: usize,
    #[module(skip)]
    pub aggregation: Aggregation,
}

/// A layer's input: either node features, or an embedding table and the class of
/// each node slot (layer 1, so that its transform runs on |vocabulary| rows).
// One short-lived value per layer call: the variants' sizes do not matter.
#[allow(clippy::large_enum_variant)]
pub enum NodeInput {
    Features(Tensor<2>),
    Table {
        table: Tensor<2>,
        classes: Tensor<1, Int>,
    },
}

impl NodeInput {
    fn features(self) -> Tensor<2> {
        match self {
            NodeInput::Features(x) => x,
            NodeInput::Table { table, classes } => table.select(0, classes),
        }
    }

    /// x · w for every node slot.
    fn transform(self, w: Tensor<2>) -> Tensor<2> {
        match self {
            NodeInput::Features(x) => x.matmul(w),
            NodeInput::Table { table, classes } => table.matmul(w).select(0, classes),
        }
    }
}

impl EccLayer {
    /// True when the edge network is one Linear layer, so the factorised form applies.
    pub fn is_linear(&self) -> bool {
        self.edge_net.len() == 1
    }

    /// Returns [B·N, out].
    pub fn forward(&self, input: NodeInput, batch: &Batch, exact: bool) -> Tensor<2> {
        let (agg, root) = if self.is_linear() && !exact {
            self.forward_factorised(input, batch)
        } else {
            self.forward_exact(input, batch)
        };
        relu(agg + root + self.bias.val().unsqueeze_dim(0))
    }

    fn forward_factorised(&self, input: NodeInput, batch: &Batch) -> (Tensor<2>, Tensor<2>) {
        let (b, n, k) = (batch.graphs, batch.nodes, batch.edge_dim);
        let (din, dout) = (self.in_dim, self.out_dim);
        let lin = &self.edge_net[0];
        // PyG's Θ(L) = (W L + c).view(in, out): W is [K, in·out] here (burn's row
        // layout), so A_k = W[k].view(in, out) and B = c.view(in, out).
        let a = lin
            .weight
            .val()
            .reshape([k, din, dout])
            .swap_dims(0, 1)
            .reshape([din, k * dout]);
        let c = lin
            .bias
            .as_ref()
            .expect("edge network has a bias")
            .val()
            .reshape([din, dout]);
        let w = Tensor::cat(vec![a, c, self.root.val()], 1);
        let y = input.transform(w).reshape([b, n, k + 2, dout]);
        let messages = y
            .clone()
            .narrow(2, 0, k + 1)
            .reshape([b, n * (k + 1), dout]);
        let root = y.narrow(2, k + 1, 1).reshape([b * n, dout]);
        let agg = match self.aggregation {
            Aggregation::Sum | Aggregation::Mean => {
                let agg = batch
                    .edges
                    .clone()
                    .reshape([b, n, n * (k + 1)])
                    .matmul(messages);
                if self.aggregation == Aggregation::Mean {
                    agg * batch.inv_degree.clone()
                } else {
                    agg
                }
            }
            Aggregation::Max => {
                // Per-edge messages are needed for a max, but only [B, N, N, out]:
                // each mixes K+1 vectors, no in×out matrix per edge.
                let e = batch.edges.clone().reshape([b, n, n, k + 1, 1]);
                let m = messages.reshape([b, 1, n, k + 1, dout]);
                let per_edge = (e * m).sum_dim(3).reshape([b, n, n, dout]);
                masked_max(per_edge, batch)
            }
        };
        (agg.reshape([b * n, dout]), root)
    }

    fn forward_exact(&self, input: NodeInput, batch: &Batch) -> (Tensor<2>, Tensor<2>) {
        let (b, n, k) = (batch.graphs, batch.nodes, batch.edge_dim);
        let (din, dout) = (self.in_dim, self.out_dim);
        let x = input.features();
        let mut theta = batch.edges.clone().narrow(3, 0, k).reshape([b * n * n, k]);
        for (i, lin) in self.edge_net.iter().enumerate() {
            theta = lin.forward(theta);
            if i + 1 < self.edge_net.len() {
                theta = relu(theta);
            }
        }
        let theta = theta.reshape([b * n * n, din, dout]);
        // x_j for edge j → i sits at [b, i, j].
        let xj = x
            .clone()
            .reshape([b, 1, n, din])
            .expand([b, n, n, din])
            .reshape([b * n * n, 1, din]);
        let per_edge = xj.matmul(theta).reshape([b, n, n, dout]);
        let mask = batch
            .edge_mask
            .clone()
            .unsqueeze_dim::<4>(3)
            .expand([b, n, n, dout]);
        let agg = match self.aggregation {
            Aggregation::Sum | Aggregation::Mean => {
                let s = per_edge
                    .mask_fill(mask.bool_not(), 0.0)
                    .sum_dim(2)
                    .reshape([b, n, dout]);
                if self.aggregation == Aggregation::Mean {
                    s * batch.inv_degree.clone()
                } else {
                    s
                }
            }
            Aggregation::Max => masked_max(per_edge, batch),
        };
        (agg.reshape([b * n, dout]), x.matmul(self.root.val()))
    }
}

/// Max over existing edges of [B, N(i), N(j), out]; 0 for a node with no edge (as
/// PyG's scatter-max).
fn masked_max(per_edge: Tensor<4>, batch: &Batch) -> Tensor<3> {
    let [b, n, _, dout] = per_edge.dims();
    let mask = batch
        .edge_mask
        .clone()
        .unsqueeze_dim::<4>(3)
        .expand([b, n, n, dout]);
    let max = per_edge
        .mask_fill(mask.bool_not(), f32::NEG_INFINITY)
        .max_dim(2)
        .reshape([b, n, dout]);
    let isolated = batch
        .inv_degree
        .clone()
        .equal_elem(0.0)
        .expand([b, n, dout]);
    max.mask_fill(isolated, 0.0)
}

#[derive(Module, Debug)]
pub struct EccNet {
    /// [vocabulary, embedding_dim]: the learned class embedding (node input).
    pub embedding: Param<Tensor<2>>,
    pub layers: Vec<EccLayer>,
    /// Hidden FC layers then the classifier.
    pub head: Vec<Linear>,
    pub dropout: Dropout,
    #[module(skip)]
    pub readout: Readout,
    /// Force the exact (per-edge matrix) path, for tests and checks.
    #[module(skip)]
    pub exact: bool,
}

impl EccNet {
    /// The network of a checkpoint, with its weights, on `device`.
    pub fn from_checkpoint(ck: &crate::checkpoint::Checkpoint, device: &Device) -> Result<Self> {
        let arch = EccArchitecture::of_card(&ck.card)?;
        ck.network(arch.parameter_count(), || Self::init(&arch, 0, device))
    }

    /// A network with PyTorch's default initialisation, drawn from `seed` on the
    /// host so that every backend starts from the same weights.
    pub fn init(arch: &EccArchitecture, seed: u64, device: &Device) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let e = &arch.ecc;
        let embedding = param(
            normal(&mut rng, arch.vocabulary_size * e.embedding_dim),
            [arch.vocabulary_size, e.embedding_dim],
            device,
        );
        let mut layers = Vec::new();
        let mut din = e.embedding_dim;
        for &dout in &e.widths {
            let mut edge_net = Vec::new();
            let mut fan_in = arch.edge_dim;
            for &h in e.edge_hidden.iter().chain(std::iter::once(&(din * dout))) {
                edge_net.push(linear(&mut rng, fan_in, h, device));
                fan_in = h;
            }
            let bound = 1.0 / (din as f32).sqrt();
            layers.push(EccLayer {
                edge_net,
                root: param(uniform(&mut rng, din * dout, bound), [din, dout], device),
                bias: param(vec![0.0; dout], [dout], device),
                in_dim: din,
                out_dim: dout,
                aggregation: e.aggregation,
            });
            din = dout;
        }
        let mut head = Vec::new();
        for &h in e.fc.iter().chain(std::iter::once(&arch.classes)) {
            head.push(linear(&mut rng, din, h, device));
            din = h;
        }
        Self {
            embedding,
            layers,
            head,
            dropout: DropoutConfig::new(e.dropout).init(),
            readout: e.readout,
            exact: false,
        }
    }

    /// Replaces the embedding by fixed rows (word vectors): no gradient reaches it.
    pub fn with_fixed_embedding(mut self, rows: Vec<f32>) -> Self {
        let [v, d] = self.embedding.dims();
        assert_eq!(rows.len(), v * d, "one row per class");
        let device = self.embedding.device();
        self.embedding =
            Param::from_tensor(Tensor::from_data(TensorData::new(rows, [v, d]), &device))
                .set_require_grad(false);
        self
    }

    /// Appends embedding rows for classes added after training (word vectors).
    pub fn append_embedding_rows(&mut self, rows: Vec<f32>) {
        let [_, d] = self.embedding.dims();
        let device = self.embedding.device();
        let n = rows.len() / d;
        let extra = Tensor::from_data(TensorData::new(rows, [n, d]), &device);
        let table = Tensor::cat(vec![self.embedding.val(), extra], 0);
        self.embedding = Param::from_tensor(table).set_require_grad(false);
    }

    /// Class logits of `graphs`, one forward pass per graph size
    /// ([`by_size`]: rows in its order, no graph padded).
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
        let mut input = NodeInput::Table {
            table: self.embedding.val(),
            classes: batch.classes.clone(),
        };
        let mut h = None;
        for layer in &self.layers {
            let out = layer.forward(input, batch, self.exact);
            input = NodeInput::Features(out.clone());
            h = Some(out);
        }
        let h = h.expect("at least one ECC layer");
        let d = h.dims()[1];
        let h = h.reshape([b, n, d]);
        let padding = batch.padding.clone().expand([b, n, d]);
        let mut x = match self.readout {
            Readout::Max => h
                .mask_fill(padding, f32::NEG_INFINITY)
                .max_dim(1)
                .reshape([b, d]),
            Readout::Mean => {
                h.mask_fill(padding, 0.0).sum_dim(1).reshape([b, d]) / batch.node_count.clone()
            }
        };
        for (i, lin) in self.head.iter().enumerate() {
            x = lin.forward(self.dropout.forward(x));
            if i + 1 < self.head.len() {
                x = relu(x);
            }
        }
        x
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::models::scene::encoding::EncodedGraph;

    fn graphs() -> Vec<EncodedGraph> {
        vec![
            EncodedGraph {
                classes: vec![0, 1, 2],
                pos: vec![[0.1, -0.2, 1.0], [0.4, 0.3, 0.7], [-0.3, 0.2, 0.9]],
                label: Some(0),
            },
            EncodedGraph {
                classes: vec![1, 3],
                pos: vec![[0.0, 0.0, 1.2], [0.2, 0.5, 0.6]],
                label: Some(1),
            },
            EncodedGraph {
                classes: vec![3, 0, 2, 1],
                pos: vec![
                    [0.5, 0.1, 0.8],
                    [0.1, 0.1, 1.1],
                    [-0.2, 0.4, 0.5],
                    [0.0, -0.3, 1.4],
                ],
                label: Some(0),
            },
        ]
    }

    fn arch(aggregation: Aggregation, edge_distance: bool) -> EccArchitecture {
        EccArchitecture {
            vocabulary_size: 4,
            classes: 3,
            edge_dim: crate::models::scene::encoding::edge_dim(edge_distance),
            ecc: EccConfig {
                embedding_dim: 6,
                widths: vec![5, 7],
                fc: vec![4],
                aggregation,
                ..EccConfig::default()
            },
        }
    }

    fn logits(net: &EccNet, graphs: &[&EncodedGraph], edge_distance: bool) -> Vec<f32> {
        let batch = Batch::new(graphs, edge_distance, &Device::flex());
        net.forward(&batch).into_data().try_to_vec::<f32>().unwrap()
    }

    fn assert_close(a: &[f32], b: &[f32], tol: f32) {
        assert_eq!(a.len(), b.len());
        for (x, y) in a.iter().zip(b) {
            assert!((x - y).abs() <= tol, "{a:?} vs {b:?}");
        }
    }

    /// One ECC layer on a two-node graph, computed by hand.
    ///
    /// x = [1, 2] (1-d embeddings), p_0 = (0,0,0), p_1 = (1,0,0). Edge network
    /// Θ(L) = 2·L_x + 0.5 (a 1×1 matrix), root weight 3, bias 0.25.
    /// Node 0 receives from node 1 with L = p_1 − p_0 = (1,0,0): Θ = 2.5, message
    /// 2.5·2 = 5; root 3·1 = 3; output 5 + 3 + 0.25 = 8.25.
    /// Node 1 receives L = (−1,0,0): Θ = −1.5, message −1.5·1 = −1.5; root 3·2 = 6;
    /// output −1.5 + 6 + 0.25 = 4.75.
    #[test]
    fn ecc_layer_matches_hand_computation() {
        let device = Device::flex();
        let layer = EccLayer {
            edge_net: vec![Linear {
                weight: param(vec![2.0, 0.0, 0.0], [3, 1], &device),
                bias: Some(param(vec![0.5], [1], &device)),
            }],
            root: param(vec![3.0], [1, 1], &device),
            bias: param(vec![0.25], [1], &device),
            in_dim: 1,
            out_dim: 1,
            aggregation: Aggregation::Mean,
        };
        let g = EncodedGraph {
            classes: vec![0, 1],
            pos: vec![[0.0; 3], [1.0, 0.0, 0.0]],
            label: None,
        };
        let batch = Batch::new(&[&g], false, &device);
        for exact in [false, true] {
            let input = NodeInput::Table {
                table: Tensor::from_data(TensorData::new(vec![1.0f32, 2.0], [2, 1]), &device),
                classes: batch.classes.clone(),
            };
            let out = layer
                .forward(input, &batch, exact)
                .into_data()
                .try_to_vec::<f32>()
                .unwrap();
            assert_close(&out, &[8.25, 4.75], 1e-6);
        }
    }

    #[test]
    fn fast_path_equals_exact_path() {
        for agg in [Aggregation::Mean, Aggregation::Sum, Aggregation::Max] {
            for dist in [false, true] {
                let mut net = EccNet::init(&arch(agg, dist), 3, &Device::flex());
                let gs = graphs();
                let refs: Vec<_> = gs.iter().collect();
                let fast = logits(&net, &refs, dist);
                net.exact = true;
                let exact = logits(&net, &refs, dist);
                assert_close(&fast, &exact, 1e-5);
            }
        }
    }

    #[test]
    fn padding_never_changes_a_prediction() {
        let net = EccNet::init(&arch(Aggregation::Mean, false), 5, &Device::flex());
        let gs = graphs();
        let together = logits(&net, &gs.iter().collect::<Vec<_>>(), false);
        let alone: Vec<f32> = gs.iter().flat_map(|g| logits(&net, &[g], false)).collect();
        assert_close(&together, &alone, 1e-5);
    }

    mod properties {
        use super::*;
        use crate::models::scene::encoding::tests::properties::encoded_graph;
        use proptest::prelude::*;

        /// Equal up to f32 rounding at the scale of the vectors compared: each
        /// logit is a sum of a few hundred products whose rounding errors (2^-24
        /// relative each) scale with the largest magnitudes in the sum, so a
        /// small logit beside a large one may differ by a fraction of the large
        /// one (a per-element tolerance failed 3 runs in 101: 0.80257225 vs
        /// 0.80259514 beside -76.49). The largest logit does not bound those
        /// magnitudes where the layers' activations cancel: at 1e-5 a fresh
        /// run failed on -1.0451936 vs -1.0451638, 1.46e-5 of (1 + largest
        /// logit), the case kept in proptest-regressions. Over 3000 cases
        /// (that one first) the next worst was 8.5e-6 and the 99.9th
        /// percentile 2.3e-6, so a 48-case run drew such a case now and
        /// then. 1e-4 is 7× the worst seen.
        fn close(a: &[f32], b: &[f32]) -> bool {
            let scale = a.iter().chain(b).fold(0f32, |m, v| m.max(v.abs()));
            a.len() == b.len()
                && a.iter()
                    .zip(b)
                    .all(|(x, y)| (x - y).abs() <= 1e-4 * (1.0 + scale))
        }

        fn any_aggregation() -> impl Strategy<Value = Aggregation> {
            prop_oneof![
                Just(Aggregation::Mean),
                Just(Aggregation::Sum),
                Just(Aggregation::Max)
            ]
        }

        fn any_readout() -> impl Strategy<Value = Readout> {
            prop_oneof![Just(Readout::Max), Just(Readout::Mean)]
        }

        proptest! {
            #![proptest_config(crate::testutil::proptest_config(48))]

            /// A graph's logits are the same alone as beside bigger graphs (whose
            /// size pads it), for every aggregation and readout, on both paths.
            #[test]
            fn padding_never_changes_any_prediction(
                graphs in proptest::collection::vec(encoded_graph(), 1..5),
                aggregation in any_aggregation(),
                readout in any_readout(),
                edge_distance in any::<bool>(),
                exact in any::<bool>(),
                seed in 0u64..1000,
            ) {
                let mut a = arch(aggregation, edge_distance);
                a.vocabulary_size = 6;
                a.ecc.readout = readout;
                let mut net = EccNet::init(&a, seed, &Device::flex());
                net.exact = exact;
                let together = logits(&net, &graphs.iter().collect::<Vec<_>>(), edge_distance);
                let alone: Vec<f32> = graphs
                    .iter()
                    .flat_map(|g| logits(&net, &[g], edge_distance))
                    .collect();
                prop_assert!(close(&together, &alone), "{:?} vs {:?}", together, alone);
            }

            /// The factorised fast path and the per-edge exact path agree on any
            /// graphs and weights, to f32 rounding ([`close`]).
            #[test]
            fn fast_path_equals_exact_path_on_any_graphs(
                graphs in proptest::collection::vec(encoded_graph(), 1..5),
                aggregation in any_aggregation(),
                edge_distance in any::<bool>(),
                seed in 0u64..1000,
            ) {
                let mut a = arch(aggregation, edge_distance);
                a.vocabulary_size = 6;
                let mut net = EccNet::init(&a, seed, &Device::flex());
                let refs: Vec<_> = graphs.iter().collect();
                let fast = logits(&net, &refs, edge_distance);
                net.exact = true;
                let exact = logits(&net, &refs, edge_distance);
                prop_assert!(close(&fast, &exact), "{:?} vs {:?}", fast, exact);
            }
        }
    }

    #[test]
    fn parameter_count_is_what_init_allocates() {
        for (agg, dist, hidden) in [
            (Aggregation::Mean, false, vec![]),
            (Aggregation::Max, true, vec![8, 3]),
        ] {
            let mut a = arch(agg, dist);
            a.ecc.edge_hidden = hidden;
            let net = EccNet::init(&a, 0, &Device::flex());
            let allocated: usize = crate::checkpoint::weights::collect(&net)
                .iter()
                .map(|t| t.values.len())
                .sum();
            assert_eq!(a.parameter_count().unwrap(), allocated as u128);
        }
        let mut a = arch(Aggregation::Mean, false);
        a.ecc.widths = vec![8, 1 << 40];
        let e = a.parameter_count().unwrap_err().to_string();
        assert!(e.contains("ecc.widths = 1099511627776"), "{e}");
    }

    #[test]
    fn same_seed_same_weights_other_seed_other_weights() {
        let a = arch(Aggregation::Mean, false);
        let gs = graphs();
        let refs: Vec<_> = gs.iter().collect();
        let x = logits(&EccNet::init(&a, 1, &Device::flex()), &refs, false);
        let y = logits(&EccNet::init(&a, 1, &Device::flex()), &refs, false);
        let z = logits(&EccNet::init(&a, 2, &Device::flex()), &refs, false);
        assert_eq!(x, y);
        assert_ne!(x, z);
    }

    #[test]
    fn mlp_edge_network_runs() {
        let mut a = arch(Aggregation::Mean, false);
        a.ecc.edge_hidden = vec![8];
        let net = EccNet::init(&a, 0, &Device::flex());
        let gs = graphs();
        let out = logits(&net, &gs.iter().collect::<Vec<_>>(), false);
        assert_eq!(out.len(), 9);
        assert!(out.iter().all(|v| v.is_finite()));
    }
}
