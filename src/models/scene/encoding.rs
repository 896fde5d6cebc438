//! Scene graphs as tensors.
//!
//! Every graph is fully connected: each ordered pair of distinct nodes (j → i) is
//! an edge whose attribute is `pos_j − pos_i` (source minus destination, as
//! PyTorch Geometric's `edge_attr = pos[src] − pos[dst]`), optionally followed by
//! the distance. A batch pads graphs to its largest node count and carries masks,
//! so the network runs as a few large tensor operations with no per-graph loop.
//! (Dense padding beats index-scatter here: scene graphs are small, 2–10 nodes, so
//! an N×N block per graph costs less than gathers and scatters over edge lists.)

use anyhow::Result;
use burn::tensor::{Bool, Device, Int, Tensor, TensorData};
use rand::Rng;
use rand_chacha::ChaCha8Rng;

use crate::data::{DataError, Graph, Vocabulary};

/// A graph with its names resolved to indices, ready to batch.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct EncodedGraph {
    pub classes: Vec<u32>,
    pub pos: Vec<[f32; 3]>,
    pub label: Option<usize>,
}

/// How graphs are encoded: the vocabularies and the limits.
#[derive(Debug, Clone)]
pub struct Encoder<'a> {
    pub objects: &'a Vocabulary,
    pub labels: &'a Vocabulary,
    pub min_nodes: usize,
    pub max_nodes: usize,
    /// `data.max_position`: a node farther out is a data error.
    pub max_position: f32,
    /// A training class that unknown objects map to, if the config allows it.
    pub unknown_object: Option<usize>,
}

impl Encoder<'_> {
    /// Resolves names; `file` is used for error messages only.
    pub fn encode(&self, g: &Graph, file: &std::path::Path) -> Result<EncodedGraph, DataError> {
        self.encode_with(g, file, true)
    }

    /// As [`Encoder::encode`], ignoring any label (inference: a label the model
    /// does not know is no error there).
    pub fn encode_unlabelled(
        &self,
        g: &Graph,
        file: &std::path::Path,
    ) -> Result<EncodedGraph, DataError> {
        self.encode_with(g, file, false)
    }

    fn encode_with(
        &self,
        g: &Graph,
        file: &std::path::Path,
        with_label: bool,
    ) -> Result<EncodedGraph, DataError> {
        let fail = |line, message: String| {
            let (file, line) = crate::data::source_of(file, g, line, false);
            DataError {
                file,
                line,
                column: 0,
                message,
            }
        };
        if g.nodes.len() < self.min_nodes {
            return Err(fail(
                g.line(),
                format!(
                    "{} has {} node(s): the model needs at least {} (data.min_nodes)",
                    g.described(),
                    g.nodes.len(),
                    self.min_nodes
                ),
            ));
        }
        if g.nodes.len() > self.max_nodes {
            return Err(fail(
                g.line(),
                format!(
                    "{} has {} nodes, above the limit of {} (raise data.max_nodes)",
                    g.described(),
                    g.nodes.len(),
                    self.max_nodes
                ),
            ));
        }
        crate::data::room::check(g, self.max_position, file)?;
        let mut classes = Vec::with_capacity(g.nodes.len());
        for n in &g.nodes {
            let c = self
                .objects
                .get(&n.object)
                .or(self.unknown_object)
                .ok_or_else(|| {
                    fail(n.line, crate::data::unknown_object(&n.object, self.objects))
                })?;
            classes.push(c as u32);
        }
        let label = match g.label.as_ref().filter(|_| with_label) {
            Some(l) => Some(self.labels.get(l).ok_or_else(|| {
                let (file, line) = crate::data::source_of(file, g, g.line(), true);
                DataError {
                    file,
                    line,
                    column: 0,
                    message: format!(
                        "unknown label {:?} (sample {:?}): the model knows {}",
                        l,
                        g.sample,
                        self.labels.names().join(", ")
                    ),
                }
            })?),
            None => None,
        };
        Ok(EncodedGraph {
            classes,
            pos: g.nodes.iter().map(|n| n.pos).collect(),
            label,
        })
    }
}

/// Number of edge attributes: the relative position, plus the distance if asked.
pub fn edge_dim(edge_distance: bool) -> usize {
    3 + usize::from(edge_distance)
}

/// A padded batch of graphs on a device.
///
/// Shapes use B = graphs, N = nodes of the largest graph, K = edge attributes.
#[derive(Debug, Clone)]
pub struct Batch {
    pub graphs: usize,
    pub nodes: usize,
    pub edge_dim: usize,
    /// [B·N] class index per node slot (0 for padding).
    pub classes: Tensor<1, Int>,
    /// [B, N, N, K+1]: attributes of edge j → i at [b, i, j], and a last channel of
    /// 1; all zero where the edge does not exist (i = j, or a padded node). The
    /// constant channel carries the edge network's bias through the same matmul.
    pub edges: Tensor<4>,
    /// [B, N, N] true where edge j → i exists.
    pub edge_mask: Tensor<3, Bool>,
    /// [B, N, 1] 1 / in-degree (0 for padding and isolated nodes).
    pub inv_degree: Tensor<3>,
    /// [B, N, 1] true for padded node slots.
    pub padding: Tensor<3, Bool>,
    /// [B, 1] node count per graph, as float, for mean readout.
    pub node_count: Tensor<2>,
    /// [B] class targets, when every graph has a label.
    pub targets: Option<Tensor<1, Int>>,
}

impl Batch {
    pub fn new(graphs: &[&EncodedGraph], edge_distance: bool, device: &Device) -> Self {
        let b = graphs.len();
        let n = graphs
            .iter()
            .map(|g| g.classes.len())
            .max()
            .unwrap_or(1)
            .max(1);
        let k = edge_dim(edge_distance);
        let mut classes = vec![0i64; b * n];
        let mut edges = vec![0f32; b * n * n * (k + 1)];
        let mut edge_mask = vec![false; b * n * n];
        let mut inv_degree = vec![0f32; b * n];
        let mut padding = vec![true; b * n];
        let mut count = vec![0f32; b];
        for (gi, g) in graphs.iter().enumerate() {
            let m = g.classes.len();
            count[gi] = m as f32;
            for i in 0..m {
                classes[gi * n + i] = i64::from(g.classes[i]);
                padding[gi * n + i] = false;
                inv_degree[gi * n + i] = if m > 1 { 1.0 / (m - 1) as f32 } else { 0.0 };
                for j in 0..m {
                    if i == j {
                        continue;
                    }
                    edge_mask[(gi * n + i) * n + j] = true;
                    let base = ((gi * n + i) * n + j) * (k + 1);
                    let d = [
                        g.pos[j][0] - g.pos[i][0],
                        g.pos[j][1] - g.pos[i][1],
                        g.pos[j][2] - g.pos[i][2],
                    ];
                    edges[base..base + 3].copy_from_slice(&d);
                    if edge_distance {
                        edges[base + 3] = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
                    }
                    edges[base + k] = 1.0;
                }
            }
        }
        let targets = graphs
            .iter()
            .map(|g| g.label.map(|l| l as i64))
            .collect::<Option<Vec<_>>>()
            .map(|t| Tensor::from_data(TensorData::new(t, [b]), device));
        Self {
            graphs: b,
            nodes: n,
            edge_dim: k,
            classes: Tensor::from_data(TensorData::new(classes, [b * n]), device),
            edges: Tensor::from_data(TensorData::new(edges, [b, n, n, k + 1]), device),
            edge_mask: Tensor::from_data(TensorData::new(edge_mask, [b, n, n]), device),
            inv_degree: Tensor::from_data(TensorData::new(inv_degree, [b, n, 1]), device),
            padding: Tensor::from_data(TensorData::new(padding, [b, n, 1]), device),
            node_count: Tensor::from_data(TensorData::new(count, [b, 1]), device),
            targets,
        }
    }
}

/// Class logits of `graphs` through `forward`, one padded batch per graph
/// size (so no graph is padded), rows in the returned order (indices into
/// `graphs`, smallest graphs first). A mixed batch would pad every graph to
/// the largest: on homecare data 40 % of node slots and two thirds of edge
/// slots would be padding. Padding never changes a graph's logits, so a loss
/// over these rows is the padded batch's.
pub fn by_size(
    graphs: &[&EncodedGraph],
    edge_distance: bool,
    device: &Device,
    forward: impl Fn(&Batch) -> Tensor<2>,
) -> (Tensor<2>, Vec<usize>) {
    let mut order: Vec<usize> = (0..graphs.len()).collect();
    order.sort_by_key(|&i| graphs[i].classes.len());
    let parts = order
        .chunk_by(|&a, &b| graphs[a].classes.len() == graphs[b].classes.len())
        .map(|same| {
            let sub: Vec<&EncodedGraph> = same.iter().map(|&i| graphs[i]).collect();
            forward(&Batch::new(&sub, edge_distance, device))
        })
        .collect();
    (Tensor::cat(parts, 0), order)
}

/// Class logits of every graph, in order, at most `batch_size` graphs a call
/// of `forward_by_size` (a network's [`by_size`]).
pub fn logits_in_batches(
    graphs: &[EncodedGraph],
    batch_size: usize,
    forward_by_size: impl Fn(&[&EncodedGraph]) -> (Tensor<2>, Vec<usize>),
) -> Vec<Vec<f32>> {
    let batch_size = batch_size.max(1);
    let mut out = vec![Vec::new(); graphs.len()];
    for (c, chunk) in graphs.chunks(batch_size).enumerate() {
        let refs: Vec<&EncodedGraph> = chunk.iter().collect();
        let (logits, order) = forward_by_size(&refs);
        for (i, row) in order
            .into_iter()
            .zip(crate::models::logits::logit_rows(logits))
        {
            out[c * batch_size + i] = row;
        }
    }
    out
}

/// Drops each removable node with probability `p`, keeping at least `min_nodes`
/// (never fewer than 2) nodes: training-time removal of objects (`[augment]`),
/// as if the camera had missed them.
pub fn drop_random(
    g: &EncodedGraph,
    removable: &[bool],
    p: f64,
    min_nodes: usize,
    rng: &mut ChaCha8Rng,
) -> EncodedGraph {
    let floor = min_nodes.max(2);
    let mut out = EncodedGraph {
        classes: Vec::new(),
        pos: Vec::new(),
        label: g.label,
    };
    let mut left = g.classes.len();
    for (i, &c) in g.classes.iter().enumerate() {
        // Draw for every node, so the stream stays aligned whatever is dropped.
        let draw = rng.random_bool(p);
        if draw && removable[c as usize] && left > floor {
            left -= 1;
            continue;
        }
        out.classes.push(c);
        out.pos.push(g.pos[i]);
    }
    out
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    fn g(classes: &[u32], pos: &[[f32; 3]]) -> EncodedGraph {
        EncodedGraph {
            classes: classes.to_vec(),
            pos: pos.to_vec(),
            label: Some(0),
        }
    }

    #[test]
    fn vocabulary_is_sorted_and_deduplicated() {
        let v = Vocabulary::from_names(["laptop", "face", "book", "face"]);
        assert_eq!(v.names(), ["book", "face", "laptop"]);
        assert_eq!(v.get("face"), Some(1));
        assert_eq!(v.get("cup"), None);
    }

    pub(crate) mod properties {
        use super::*;
        use proptest::prelude::*;

        /// Any valid encoded graph: 1-8 nodes of 6 classes anywhere in a 10 m cube.
        pub(crate) fn encoded_graph() -> impl Strategy<Value = EncodedGraph> {
            (1usize..=8).prop_flat_map(|m| {
                (
                    proptest::collection::vec(0u32..6, m),
                    proptest::collection::vec(prop::array::uniform3(-5.0f32..5.0), m),
                    proptest::option::of(0usize..3),
                )
                    .prop_map(|(classes, pos, label)| EncodedGraph {
                        classes,
                        pos,
                        label,
                    })
            })
        }

        /// Graph `b` of a batch back out of its tensors. Edges hold only relative
        /// positions (the model is translation-free), so positions come back
        /// relative to node 0: the input is compared after the same translation.
        fn unbatch(batch: &Batch, b: usize) -> EncodedGraph {
            let (n, k) = (batch.nodes, batch.edge_dim);
            let classes = batch.classes.clone().into_data().convert::<i64>();
            let classes = classes.as_slice::<i64>().unwrap();
            let padding = batch.padding.clone().into_data();
            let padding = padding.as_slice::<bool>().unwrap();
            let edges = batch.edges.clone().into_data();
            let edges = edges.as_slice::<f32>().unwrap();
            let m = (0..n).take_while(|&i| !padding[b * n + i]).count();
            assert!(
                padding[b * n + m..(b + 1) * n].iter().all(|&p| p),
                "padding is a suffix"
            );
            let edge = |i: usize, j: usize| &edges[((b * n + i) * n + j) * (k + 1)..][..k + 1];
            let mut pos = vec![[0f32; 3]];
            for j in 1..m {
                pos.push(edge(0, j)[..3].try_into().unwrap());
            }
            let targets = batch
                .targets
                .clone()
                .map(|t| t.into_data().convert::<i64>().try_to_vec::<i64>().unwrap());
            EncodedGraph {
                classes: classes[b * n..b * n + m]
                    .iter()
                    .map(|&c| c as u32)
                    .collect(),
                pos,
                label: targets.map(|t| t[b] as usize),
            }
        }

        fn relative_to_first(g: &EncodedGraph) -> EncodedGraph {
            let o = g.pos[0];
            let mut g = g.clone();
            for (j, p) in g.pos.iter_mut().enumerate() {
                *p = if j == 0 {
                    [0.0; 3]
                } else {
                    [p[0] - o[0], p[1] - o[1], p[2] - o[2]]
                };
            }
            g
        }

        proptest! {
            #![proptest_config(crate::testutil::proptest_config(64))]

            /// Batching loses nothing and invents nothing: every graph comes back,
            /// every edge is the difference of its end points (antisymmetric, with
            /// the constant channel), and padded slots are all zero.
            #[test]
            fn any_graphs_batch_and_unbatch_to_themselves(
                graphs in proptest::collection::vec(encoded_graph(), 1..6),
                edge_distance in any::<bool>(),
            ) {
                let refs: Vec<&EncodedGraph> = graphs.iter().collect();
                let batch = Batch::new(&refs, edge_distance, &Device::flex());
                let n = graphs.iter().map(|g| g.classes.len()).max().unwrap();
                prop_assert_eq!((batch.graphs, batch.nodes), (graphs.len(), n));
                let all_labelled = graphs.iter().all(|g| g.label.is_some());
                prop_assert_eq!(batch.targets.is_some(), all_labelled);
                let k = batch.edge_dim;
                let edges = batch.edges.clone().into_data().try_to_vec::<f32>().unwrap();
                let mask = batch.edge_mask.clone().into_data().try_to_vec::<bool>().unwrap();
                for (b, g) in graphs.iter().enumerate() {
                    let mut back = unbatch(&batch, b);
                    let mut want = relative_to_first(g);
                    if !all_labelled {
                        back.label = None;
                        want.label = None;
                    }
                    prop_assert_eq!(back, want);
                    let m = g.classes.len();
                    for i in 0..n {
                        for j in 0..n {
                            let at = ((b * n + i) * n + j) * (k + 1);
                            let e = &edges[at..at + k + 1];
                            let real = i < m && j < m && i != j;
                            prop_assert_eq!(mask[(b * n + i) * n + j], real);
                            if !real {
                                prop_assert!(e.iter().all(|&v| v == 0.0));
                                continue;
                            }
                            let back_at = ((b * n + j) * n + i) * (k + 1);
                            for a in 0..3 {
                                prop_assert_eq!(e[a], g.pos[j][a] - g.pos[i][a]);
                                prop_assert_eq!(edges[back_at + a], -e[a]);
                            }
                            prop_assert_eq!(e[k], 1.0);
                        }
                    }
                }
            }
        }
    }

    #[test]
    fn batch_pads_and_masks() {
        let device = Device::flex();
        let a = g(&[1, 2], &[[0.0, 0.0, 1.0], [1.0, 2.0, 3.0]]);
        let b = g(&[0, 1, 2], &[[0.0; 3], [0.0; 3], [0.0; 3]]);
        let batch = Batch::new(&[&a, &b], true, &device);
        assert_eq!((batch.graphs, batch.nodes, batch.edge_dim), (2, 3, 4));
        let edges = batch.edges.into_data().try_to_vec::<f32>().unwrap();
        // Graph 0, edge 1 -> 0 (i = 0, j = 1): pos_1 - pos_0, distance, constant.
        let at = |b: usize, i: usize, j: usize| &edges[((b * 3 + i) * 3 + j) * 5..][..5];
        assert_eq!(at(0, 0, 1), &[1.0, 2.0, 2.0, 3.0, 1.0]);
        assert_eq!(at(0, 1, 0), &[-1.0, -2.0, -2.0, 3.0, 1.0]);
        assert_eq!(at(0, 0, 0), &[0.0; 5]);
        assert_eq!(at(0, 0, 2), &[0.0; 5], "padded source");
        let inv = batch.inv_degree.into_data().try_to_vec::<f32>().unwrap();
        assert_eq!(inv, vec![1.0, 1.0, 0.0, 0.5, 0.5, 0.5]);
        let pad = batch.padding.into_data().try_to_vec::<bool>().unwrap();
        assert_eq!(pad, vec![false, false, true, false, false, false]);
    }

    #[test]
    fn random_removal_keeps_the_anchor_and_the_floor() {
        use rand::SeedableRng;
        let g = EncodedGraph {
            classes: vec![0, 1, 2, 3],
            pos: vec![[0.0; 3]; 4],
            label: Some(0),
        };
        let removable = [false, true, true, true];
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let mut sizes = std::collections::BTreeSet::new();
        for _ in 0..200 {
            let d = drop_random(&g, &removable, 0.6, 2, &mut rng);
            assert_eq!(d.classes[0], 0, "the anchor stays");
            assert!(d.classes.len() >= 2);
            sizes.insert(d.classes.len());
        }
        assert_eq!(sizes.into_iter().collect::<Vec<_>>(), vec![2, 3, 4]);
    }
}
