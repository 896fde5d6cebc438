//! The ECC network on the CPU without a tensor runtime: one training step
//! with a hand-written backward pass (the loss, the logits and every
//! parameter's gradient, no autodiff tape), and the forward pass alone for
//! batched inference. `tests` hold the gradients to burn's autodiff and the
//! logits to burn's forward pass on random graphs.
//!
//! It covers the seed's architecture: a one-Linear edge network Θ(L) =
//! Σ_k L_k·A_k + B on L_ji = p_j − p_i (no edge distance), mean or sum
//! aggregation, max or mean readout, no dropout. For graphs of n nodes
//! (s = 1/(n − 1) for the mean, 1 for the sum, 0 for a lone node):
//!
//! ```text
//! z_i = s·( Σ_{j≠i} Σ_k (p_jk − p_ik)·x_j·A_k + x_j·B ) + x_i·W_root + b
//!     = s·( u − Σ_k p_ik·t_k ) + x_i·(W_root − s·B) + b
//! u   = Σ_k P_k·A_k + X·B,   t_k = X·A_k,   P_k = Σ_j p_jk·x_j,   X = Σ_j x_j
//! ```
//!
//! so a graph costs (7 + n)·in·out multiply-adds per layer instead of the
//! 5n·in·out of the per-node factorised form (`network.rs`, PyTorch's
//! `torch_fact_ecc.py`), and its backward 2·(7 + n)·in·out. The per-graph
//! sums of one size bucket stack into matrices, so every product is one
//! matrix multiplication over the bucket (matrixmultiply, through ndarray:
//! SIMD chosen at run time, AVX-512 / FMA where the CPU has it). Layer 1's
//! input is a class embedding E, so its products are computed once per step
//! for the V classes (E·A_k, E·B, E·W_root) and looked up per node, and its
//! weight gradients are Eᵀ times the per-class sums of the node gradients.
//!
//! Graphs are cut into chunks of one size, each chunk's gradients computed on
//! its own thread, and the chunks summed in a fixed order: the result does not
//! depend on the number of threads, so a seed gives the same weights on any
//! number of cores (another CPU's kernel may round differently).

// The kernels walk a graph's nodes and channels by index, each index reading
// several arrays (positions, rows, sums) at once.
#![allow(clippy::needless_range_loop)]

use std::collections::BTreeMap;

use ndarray::{Array2, Axis};

use crate::checkpoint::weights::NamedTensor;
use crate::models::ecc::config::{Aggregation, Readout};
use crate::models::ecc::network::EccArchitecture;
use crate::models::fused_ops::{
    Dense, LinearGrads, Tensors, add, cols, cols_mut, cross_entropy, head_backward, head_forward,
    load_head, mm, on_threads, relu_back, rows, rows_mut,
};
use crate::models::scene::encoding::EncodedGraph;

/// Graphs per chunk: large enough that a chunk's products run at the
/// multiplication kernel's speed, small enough that two threads share a
/// batch of 1 000 graphs in 2-9 size buckets evenly.
const CHUNK: usize = 128;

/// The edge attribute's size: the relative position.
const K: usize = 3;

struct Layer {
    din: usize,
    dout: usize,
    /// [A_0; A_1; A_2; B], [4·din, dout]: the edge network's weight rows and
    /// bias, as burn stores them (`edge_net.0.weight` [3, din·dout] then
    /// `edge_net.0.bias` [din·dout]).
    wq: Array2<f32>,
    /// W_root [din, dout].
    root: Array2<f32>,
    bias: Vec<f32>,
}

/// The network's weights, laid out for the step.
pub struct FusedEcc {
    aggregation: Aggregation,
    readout: Readout,
    /// [vocabulary, embedding_dim].
    embedding: Array2<f32>,
    /// False for fixed word vectors: no gradient is returned for them.
    train_embedding: bool,
    layers: Vec<Layer>,
    head: Vec<Dense>,
    /// [V, 5·d1]: E·A_0, E·A_1, E·A_2, E·B, E·W_root of layer 1, side by side.
    table: Array2<f32>,
}

/// What one step computed.
pub struct Step {
    /// The batch's mean (or class-weighted mean) cross-entropy.
    pub loss: f64,
    /// Logits, one row per graph, in `order`.
    pub logits: Vec<f32>,
    /// Indices into the step's graphs, in the rows' order.
    pub order: Vec<usize>,
    /// The loss's gradient for every trained parameter, by parameter path
    /// (`layers.0.root`, …), flattened as the parameter is.
    pub gradients: BTreeMap<String, Vec<f32>>,
}

/// Why the fused pass does not cover an architecture (then burn's forward
/// pass and autodiff run it); `training`: the step, which has no dropout.
pub fn unsupported(
    arch: &EccArchitecture,
    edge_distance: bool,
    training: bool,
) -> Option<&'static str> {
    let e = &arch.ecc;
    if !e.edge_hidden.is_empty() {
        Some("an MLP edge network (ecc.edge_hidden)")
    } else if e.aggregation == Aggregation::Max {
        Some("max aggregation")
    } else if edge_distance {
        Some("graph.edge_distance")
    } else if training && e.dropout > 0.0 {
        Some("dropout")
    } else {
        None
    }
}

impl FusedEcc {
    /// The weights of `tensors` (a network's [`crate::checkpoint::weights::collect`]).
    pub fn new(
        arch: &EccArchitecture,
        tensors: &[NamedTensor],
        train_embedding: bool,
    ) -> anyhow::Result<Self> {
        let t = Tensors::new(tensors);
        let e = &arch.ecc;
        // Its rows from the tensor: word vectors may have added classes after
        // training (`GraphModel::learn_classes`).
        let embedding = t.matrix("embedding", t.rows_of("embedding"), e.embedding_dim)?;
        let mut layers = Vec::new();
        let mut din = e.embedding_dim;
        for (l, &dout) in e.widths.iter().enumerate() {
            let a = t.matrix(&format!("layers.{l}.edge_net.0.weight"), K * din, dout)?;
            let b = t.matrix(&format!("layers.{l}.edge_net.0.bias"), din, dout)?;
            let wq = ndarray::concatenate(Axis(0), &[a.view(), b.view()])?;
            layers.push(Layer {
                din,
                dout,
                wq,
                root: t.matrix(&format!("layers.{l}.root"), din, dout)?,
                bias: t.vector(&format!("layers.{l}.bias"), dout)?,
            });
            din = dout;
        }
        let head = load_head(&t, "head", din, e.fc.iter().copied().chain([arch.classes]))?;
        let table = first_layer_table(&embedding, &layers[0]);
        Ok(Self {
            aggregation: e.aggregation,
            readout: e.readout,
            embedding,
            train_embedding,
            layers,
            head,
            table,
        })
    }

    /// The loss of `graphs` against their labels (weighted by
    /// `class_weights[label]` when given, PyTorch's weighted mean), its
    /// gradients and the logits, on up to `threads` threads.
    pub fn step(
        &self,
        graphs: &[&EncodedGraph],
        class_weights: Option<&[f32]>,
        threads: usize,
    ) -> Step {
        let weight = |g: &EncodedGraph| {
            let y = g.label.expect("training graphs are labelled");
            class_weights.map_or(1.0, |w| w[y])
        };
        let total: f32 = graphs.iter().map(|g| weight(g)).sum();
        let (outs, order) = by_chunks(graphs, threads, |picked| {
            let weights: Vec<f32> = picked.iter().map(|g| weight(g) / total).collect();
            self.backward(self.forward(picked), picked, &weights)
        });
        self.reduce(outs, order)
    }

    /// Class logits of `graphs` (no gradients), one row each, in the
    /// returned order (indices into `graphs`), on up to `threads` threads.
    pub fn logits(&self, graphs: &[&EncodedGraph], threads: usize) -> (Vec<f32>, Vec<usize>) {
        let (outs, order) = by_chunks(graphs, threads, |picked| self.forward(picked).logits);
        (outs.iter().flat_map(|l| l.iter().copied()).collect(), order)
    }

    fn scale(&self, n: usize) -> f32 {
        match (self.aggregation, n) {
            (_, 0 | 1) => 0.0,
            (Aggregation::Mean, n) => 1.0 / (n - 1) as f32,
            _ => 1.0,
        }
    }

    /// One chunk of equal-sized graphs through the network, keeping what the
    /// backward pass needs.
    fn forward(&self, graphs: &[&EncodedGraph]) -> Forward {
        let (g, n) = (graphs.len(), graphs[0].classes.len());
        let s = self.scale(n);
        let pos: Vec<[f32; 3]> = graphs
            .iter()
            .flat_map(|gr| gr.pos.iter().copied())
            .collect();
        let classes: Vec<usize> = graphs
            .iter()
            .flat_map(|gr| gr.classes.iter().map(|&c| c as usize))
            .collect();
        // Each layer's output h (after the ReLU) and, for layers 2.., its
        // W_root − s·B and the stacked sums Q = [P_0 P_1 P_2 X] of its input.
        let mut hs = vec![first_layer(
            &self.table,
            &classes,
            &pos,
            g,
            n,
            s,
            &self.layers[0],
        )];
        let (mut folds, mut qs) = (Vec::new(), Vec::new());
        for l in &self.layers[1..] {
            let folded = folded_root(l, s);
            let x = hs.last().expect("layer 1 ran");
            let (h, q) = layer_forward(l, &folded, x, &pos, g, n, s);
            hs.push(h);
            folds.push(folded);
            qs.push(q);
        }
        let last = hs.last().expect("at least one layer");
        let pooled = readout(self.readout, last, g, n);
        let (xs, logits) = head_forward(&self.head, pooled);
        Forward {
            n,
            s,
            pos,
            classes,
            hs,
            folds,
            qs,
            xs,
            logits,
        }
    }

    /// The loss and gradients of a chunk from its forward pass; `weights`
    /// is each graph's share of the loss.
    fn backward(&self, f: Forward, graphs: &[&EncodedGraph], weights: &[f32]) -> ChunkOut {
        let Forward {
            n,
            s,
            pos,
            classes,
            hs,
            folds,
            qs,
            xs,
            logits,
        } = f;
        let g = graphs.len();
        let last = hs.last().expect("at least one layer");
        let labels: Vec<usize> = graphs.iter().map(|g| g.label.expect("labelled")).collect();
        let (loss, da) = cross_entropy(&logits, &labels, weights);
        let (head_grads, da) = head_backward(&self.head, &xs, da);
        // Readout backward, then the layers in reverse.
        let mut dh = unpool(self.readout, &da, last, &xs[0], n);
        let mut layer_grads = Vec::with_capacity(self.layers.len() - 1);
        for li in (1..self.layers.len()).rev() {
            let (grads, dx) = layer_backward(
                &self.layers[li],
                &hs[li],
                &mut dh,
                &hs[li - 1],
                &folds[li - 1],
                &qs[li - 1],
                &pos,
                g,
                n,
                s,
            );
            layer_grads.push(grads);
            dh = dx;
        }
        layer_grads.reverse();
        let (table_grad, bias1) =
            first_layer_backward(&hs[0], &mut dh, &classes, &pos, self.table.nrows(), g, n, s);
        ChunkOut {
            loss,
            logits,
            table_grad,
            bias1,
            layers: layer_grads,
            head: head_grads,
        }
    }

    /// Sums the chunks' gradients in chunk order and turns layer 1's per-class
    /// gradients into its weights' (and the embedding's).
    fn reduce(&self, outs: Vec<ChunkOut>, order: Vec<usize>) -> Step {
        let mut it = outs.into_iter();
        let mut acc = it.next().expect("at least one graph");
        let mut logits: Vec<f32> = acc.logits.iter().copied().collect();
        for o in it {
            acc.loss += o.loss;
            logits.extend(o.logits.iter());
            acc.table_grad += &o.table_grad;
            add(&mut acc.bias1, &o.bias1);
            for (a, b) in acc.layers.iter_mut().zip(&o.layers) {
                a.wq += &b.wq;
                a.root += &b.root;
                add(&mut a.bias, &b.bias);
            }
            for (a, b) in acc.head.iter_mut().zip(&o.head) {
                a.0 += &b.0;
                add(&mut a.1, &b.1);
            }
        }
        let mut gradients = BTreeMap::new();
        let flat = |a: Array2<f32>| a.as_standard_layout().iter().copied().collect::<Vec<f32>>();
        // Layer 1: table = E·[A_0 A_1 A_2 B W_root], so its blocks' gradients are
        // Eᵀ·dT_blk and the embedding's Σ_blk dT_blk·W_blkᵀ.
        let l = &self.layers[0];
        let d = l.dout;
        let dt = &acc.table_grad;
        let mut dwq = Array2::zeros(l.wq.dim());
        for blk in 0..4 {
            mm(
                1.0,
                self.embedding.t(),
                cols(dt, blk * d..(blk + 1) * d),
                0.0,
                rows_mut(&mut dwq, blk * l.din..(blk + 1) * l.din),
            );
        }
        let mut droot = Array2::zeros(l.root.dim());
        mm(
            1.0,
            self.embedding.t(),
            cols(dt, 4 * d..),
            0.0,
            droot.view_mut(),
        );
        if self.train_embedding {
            let mut de = Array2::zeros(self.embedding.dim());
            for blk in 0..4 {
                let w = rows(&l.wq, blk * l.din..(blk + 1) * l.din);
                mm(
                    1.0,
                    cols(dt, blk * d..(blk + 1) * d),
                    w.t(),
                    1.0,
                    de.view_mut(),
                );
            }
            mm(1.0, cols(dt, 4 * d..), l.root.t(), 1.0, de.view_mut());
            gradients.insert("embedding".to_string(), flat(de));
        }
        let mut layer_grads = vec![LayerGrads {
            wq: dwq,
            root: droot,
            bias: acc.bias1,
        }];
        layer_grads.extend(acc.layers);
        for (i, (lg, layer)) in layer_grads.into_iter().zip(&self.layers).enumerate() {
            let split = K * layer.din;
            let wq = flat(lg.wq);
            gradients.insert(
                format!("layers.{i}.edge_net.0.weight"),
                wq[..split * layer.dout].to_vec(),
            );
            gradients.insert(
                format!("layers.{i}.edge_net.0.bias"),
                wq[split * layer.dout..].to_vec(),
            );
            gradients.insert(format!("layers.{i}.root"), flat(lg.root));
            gradients.insert(format!("layers.{i}.bias"), lg.bias);
        }
        for (i, (dw, db)) in acc.head.into_iter().enumerate() {
            gradients.insert(format!("head.{i}.weight"), flat(dw));
            gradients.insert(format!("head.{i}.bias"), db);
        }
        Step {
            loss: acc.loss,
            logits,
            order,
            gradients,
        }
    }
}

/// [V, 5·d1]: E·A_0, E·A_1, E·A_2, E·B, E·W_root of layer 1 `l`, side by side.
fn first_layer_table(embedding: &Array2<f32>, l: &Layer) -> Array2<f32> {
    let (v, d) = (embedding.nrows(), l.dout);
    let mut t = Array2::zeros((v, 5 * d));
    for blk in 0..4 {
        let w = rows(&l.wq, blk * l.din..(blk + 1) * l.din);
        mm(
            1.0,
            embedding.view(),
            w,
            0.0,
            cols_mut(&mut t, blk * d..(blk + 1) * d),
        );
    }
    mm(
        1.0,
        embedding.view(),
        l.root.view(),
        0.0,
        cols_mut(&mut t, 4 * d..),
    );
    t
}

struct LayerGrads {
    wq: Array2<f32>,
    root: Array2<f32>,
    bias: Vec<f32>,
}

/// A chunk's forward pass: what its backward pass reads.
struct Forward {
    n: usize,
    s: f32,
    pos: Vec<[f32; 3]>,
    classes: Vec<usize>,
    /// Each layer's output (after the ReLU).
    hs: Vec<Array2<f32>>,
    /// Layers 2..: W_root − s·B.
    folds: Vec<Array2<f32>>,
    /// Layers 2..: the stacked sums Q of their input.
    qs: Vec<Array2<f32>>,
    /// The head's inputs: the pooled graph vectors, then each hidden layer's output.
    xs: Vec<Array2<f32>>,
    logits: Array2<f32>,
}

/// `work` on the chunks of `graphs` (equal-sized, up to [`CHUNK`] each), on up
/// to `threads` threads; the results in chunk order, and the graphs' order
/// (indices into `graphs`) the chunks follow.
fn by_chunks<T: Send>(
    graphs: &[&EncodedGraph],
    threads: usize,
    work: impl Fn(&[&EncodedGraph]) -> T + Sync,
) -> (Vec<T>, Vec<usize>) {
    let mut order: Vec<usize> = (0..graphs.len()).collect();
    order.sort_by_key(|&i| graphs[i].classes.len());
    let chunks: Vec<&[usize]> = order
        .chunk_by(|&a, &b| graphs[a].classes.len() == graphs[b].classes.len())
        .flat_map(|same| same.chunks(CHUNK))
        .collect();
    let outs = on_threads(&chunks, threads, |idx| {
        let picked: Vec<&EncodedGraph> = idx.iter().map(|&i| graphs[i]).collect();
        work(&picked)
    });
    (outs, order)
}

struct ChunkOut {
    loss: f64,
    logits: Array2<f32>,
    /// Layer 1's gradient per class, [V, 5·d1] like the table.
    table_grad: Array2<f32>,
    bias1: Vec<f32>,
    /// Layers 2...
    layers: Vec<LayerGrads>,
    head: Vec<LinearGrads>,
}

/// Layer 1 from the table: h_i = ReLU(s·(u − Σ_k p_ik·t_k − y_B,i) + y_root,i + b)
/// with u = Σ_j (Σ_k p_jk·y_k,j + y_B,j) and t_k = Σ_j y_k,j.
fn first_layer(
    table: &Array2<f32>,
    classes: &[usize],
    pos: &[[f32; 3]],
    g: usize,
    n: usize,
    s: f32,
    l: &Layer,
) -> Array2<f32> {
    let d = l.dout;
    let mut h = Array2::zeros((g * n, d));
    let (mut u, mut t) = (vec![0f32; d], vec![0f32; K * d]);
    for gi in 0..g {
        u.fill(0.0);
        t.fill(0.0);
        for j in gi * n..(gi + 1) * n {
            let y = table.row(classes[j]);
            let y = y.as_slice().expect("table rows are contiguous");
            for k in 0..K {
                let p = pos[j][k];
                for c in 0..d {
                    t[k * d + c] += y[k * d + c];
                    u[c] += p * y[k * d + c];
                }
            }
            for c in 0..d {
                u[c] += y[3 * d + c];
            }
        }
        for i in gi * n..(gi + 1) * n {
            let y = table.row(classes[i]);
            let y = y.as_slice().expect("table rows are contiguous");
            let mut out = h.row_mut(i);
            for c in 0..d {
                let mut m = u[c] - y[3 * d + c];
                for k in 0..K {
                    m -= pos[i][k] * t[k * d + c];
                }
                out[c] = (s * m + y[4 * d + c] + l.bias[c]).max(0.0);
            }
        }
    }
    h
}

/// A layer on input x [g·n, din]: its output h and the stacked sums
/// Q = [P_0 P_1 P_2 X] [g, 4·din] (kept for the backward).
fn layer_forward(
    l: &Layer,
    folded: &Array2<f32>,
    x: &Array2<f32>,
    pos: &[[f32; 3]],
    g: usize,
    n: usize,
    s: f32,
) -> (Array2<f32>, Array2<f32>) {
    let (din, dout) = (l.din, l.dout);
    let mut q = Array2::<f32>::zeros((g, 4 * din));
    for gi in 0..g {
        let mut row = q.row_mut(gi);
        let row = row.as_slice_mut().expect("fresh rows are contiguous");
        for j in gi * n..(gi + 1) * n {
            let xj = x.row(j);
            let xj = xj.as_slice().expect("rows are contiguous");
            let p = pos[j];
            for r in 0..din {
                let v = xj[r];
                row[r] += p[0] * v;
                row[din + r] += p[1] * v;
                row[2 * din + r] += p[2] * v;
                row[3 * din + r] += v;
            }
        }
    }
    let mut u = Array2::zeros((g, dout));
    mm(1.0, q.view(), l.wq.view(), 0.0, u.view_mut());
    let xs = cols(&q, 3 * din..);
    let mut t = Array2::zeros((g, K * dout));
    for k in 0..K {
        let a = rows(&l.wq, k * din..(k + 1) * din);
        mm(1.0, xs, a, 0.0, cols_mut(&mut t, k * dout..(k + 1) * dout));
    }
    let mut h = Array2::zeros((g * n, dout));
    mm(1.0, x.view(), folded.view(), 0.0, h.view_mut());
    for gi in 0..g {
        let (ug, tg) = (u.row(gi), t.row(gi));
        for i in gi * n..(gi + 1) * n {
            let p = pos[i];
            let mut out = h.row_mut(i);
            for c in 0..dout {
                let m = ug[c] - p[0] * tg[c] - p[1] * tg[dout + c] - p[2] * tg[2 * dout + c];
                out[c] = (out[c] + s * m + l.bias[c]).max(0.0);
            }
        }
    }
    (h, q)
}

/// W_root − s·B.
fn folded_root(l: &Layer, s: f32) -> Array2<f32> {
    let b = rows(&l.wq, K * l.din..);
    &l.root - &(&b * s)
}

/// The gradients of layer l ≥ 2 and the gradient at its input, from the
/// gradient `dh` at its output h (turned into the one at z in place).
#[allow(clippy::too_many_arguments)]
fn layer_backward(
    l: &Layer,
    h: &Array2<f32>,
    dh: &mut Array2<f32>,
    x: &Array2<f32>,
    folded: &Array2<f32>,
    q: &Array2<f32>,
    pos: &[[f32; 3]],
    g: usize,
    n: usize,
    s: f32,
) -> (LayerGrads, Array2<f32>) {
    let (din, dout) = (l.din, l.dout);
    relu_back(dh, h);
    let dz = &*dh;
    let bias = dz.sum_axis(Axis(0)).to_vec();
    // Root path: z gets x·(W_root − s·B).
    let mut droot = Array2::zeros((din, dout));
    mm(1.0, x.t(), dz.view(), 0.0, droot.view_mut());
    let mut dwq = Array2::zeros((4 * din, dout));
    rows_mut(&mut dwq, K * din..).scaled_add(-s, &droot);
    let mut dx = Array2::zeros((g * n, din));
    mm(1.0, dz.view(), folded.t(), 0.0, dx.view_mut());
    // Message path: z_i gets s·(u − Σ_k p_ik·t_k).
    let mut du = Array2::<f32>::zeros((g, dout));
    let mut dt = Array2::<f32>::zeros((g, K * dout));
    for gi in 0..g {
        let (mut dug, mut dtg) = (du.row_mut(gi), dt.row_mut(gi));
        for i in gi * n..(gi + 1) * n {
            let p = pos[i];
            let dzi = dz.row(i);
            for c in 0..dout {
                let v = s * dzi[c];
                dug[c] += v;
                dtg[c] -= p[0] * v;
                dtg[dout + c] -= p[1] * v;
                dtg[2 * dout + c] -= p[2] * v;
            }
        }
    }
    mm(1.0, q.t(), du.view(), 1.0, dwq.view_mut());
    let mut dq = Array2::zeros((g, 4 * din));
    mm(1.0, du.view(), l.wq.t(), 0.0, dq.view_mut());
    let xs = cols(q, 3 * din..);
    for k in 0..K {
        let dtk = cols(&dt, k * dout..(k + 1) * dout);
        mm(
            1.0,
            xs.t(),
            dtk,
            1.0,
            rows_mut(&mut dwq, k * din..(k + 1) * din),
        );
        let a = rows(&l.wq, k * din..(k + 1) * din);
        mm(1.0, dtk, a.t(), 1.0, cols_mut(&mut dq, 3 * din..));
    }
    // Q's rows are sums over the graph's nodes: each node gets its graph's row.
    for gi in 0..g {
        let dqg = dq.row(gi);
        let dqg = dqg.as_slice().expect("fresh rows are contiguous");
        for j in gi * n..(gi + 1) * n {
            let p = pos[j];
            let mut row = dx.row_mut(j);
            for r in 0..din {
                row[r] += dqg[3 * din + r]
                    + p[0] * dqg[r]
                    + p[1] * dqg[din + r]
                    + p[2] * dqg[2 * din + r];
            }
        }
    }
    (
        LayerGrads {
            wq: dwq,
            root: droot,
            bias,
        },
        dx,
    )
}

/// Layer 1's gradients as per-class sums [V, 5·d1] over the table's blocks,
/// and its bias's.
#[allow(clippy::too_many_arguments)]
fn first_layer_backward(
    h: &Array2<f32>,
    dh: &mut Array2<f32>,
    classes: &[usize],
    pos: &[[f32; 3]],
    vocabulary: usize,
    g: usize,
    n: usize,
    s: f32,
) -> (Array2<f32>, Vec<f32>) {
    relu_back(dh, h);
    let dz = &*dh;
    let d = h.ncols();
    let bias = dz.sum_axis(Axis(0)).to_vec();
    let mut dtab = Array2::<f32>::zeros((vocabulary, 5 * d));
    let (mut du, mut dt) = (vec![0f32; d], vec![0f32; K * d]);
    for gi in 0..g {
        du.fill(0.0);
        dt.fill(0.0);
        for i in gi * n..(gi + 1) * n {
            let dzi = dz.row(i);
            let mut row = dtab.row_mut(classes[i]);
            for c in 0..d {
                let v = s * dzi[c];
                du[c] += v;
                for k in 0..K {
                    dt[k * d + c] -= pos[i][k] * v;
                }
                row[3 * d + c] -= v;
                row[4 * d + c] += dzi[c];
            }
        }
        for j in gi * n..(gi + 1) * n {
            let mut row = dtab.row_mut(classes[j]);
            for c in 0..d {
                for k in 0..K {
                    row[k * d + c] += pos[j][k] * du[c] + dt[k * d + c];
                }
                row[3 * d + c] += du[c];
            }
        }
    }
    (dtab, bias)
}

/// The graph readout [g, d]: the max or mean over each graph's nodes.
///
/// Rows at a time, with no argmax kept: the max is then one vector max per
/// value, where a branch per value (is it the largest yet?) down strided
/// columns was mispredicted often enough to be 4 % of a training step.
/// [`unpool`] finds the node again from the pooled value.
fn readout(kind: Readout, h: &Array2<f32>, g: usize, n: usize) -> Array2<f32> {
    let d = h.ncols();
    let mut out = Array2::zeros((g, d));
    let h = h.as_slice().expect("layer outputs are contiguous");
    let rows = out.as_slice_mut().expect("fresh rows are contiguous");
    for (pooled, nodes) in rows.chunks_exact_mut(d).zip(h.chunks_exact(n * d)) {
        let mut nodes = nodes.chunks_exact(d);
        pooled.copy_from_slice(nodes.next().expect("graphs have nodes"));
        for node in nodes {
            for (p, &v) in pooled.iter_mut().zip(node) {
                *p = match kind {
                    Readout::Max => p.max(v),
                    Readout::Mean => *p + v,
                };
            }
        }
        if kind == Readout::Mean {
            pooled.iter_mut().for_each(|p| *p /= n as f32);
        }
    }
    out
}

/// The gradient at the last layer's nodes `h` from the one at the readout
/// `pooled`: the mean's shared evenly; the max's to the first node holding
/// the pooled value (burn's argmax), found again by comparing with it.
fn unpool(
    kind: Readout,
    dr: &Array2<f32>,
    h: &Array2<f32>,
    pooled: &Array2<f32>,
    n: usize,
) -> Array2<f32> {
    let d = h.ncols();
    let mut dh = Array2::zeros(h.raw_dim());
    let grad = dh.as_slice_mut().expect("fresh rows are contiguous");
    let h = h.as_slice().expect("layer outputs are contiguous");
    let pooled = pooled.as_slice().expect("fresh rows are contiguous");
    let dr = dr.as_slice().expect("fresh rows are contiguous");
    let mut rest = vec![0f32; d];
    for gi in 0..dr.len() / d.max(1) {
        let (dr, best) = (&dr[gi * d..][..d], &pooled[gi * d..][..d]);
        let nodes = gi * n * d..(gi + 1) * n * d;
        match kind {
            Readout::Mean => {
                for grad in grad[nodes].chunks_exact_mut(d) {
                    for (g, &v) in grad.iter_mut().zip(dr) {
                        *g = v / n as f32;
                    }
                }
            }
            Readout::Max => {
                // `rest`: the gradient not yet given to a node. Taken by a
                // 0 / 1 factor, not a branch, so the loop stays a vector loop.
                rest.copy_from_slice(dr);
                let rows = grad[nodes.clone()]
                    .chunks_exact_mut(d)
                    .zip(h[nodes].chunks_exact(d));
                for (grad, node) in rows {
                    for c in 0..d {
                        let take = f32::from(u8::from(node[c] == best[c])) * rest[c];
                        grad[c] = take;
                        rest[c] -= take;
                    }
                }
            }
        }
    }
    dh
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::checkpoint::weights;
    use crate::models::ecc::config::EccConfig;
    use crate::models::ecc::network::EccNet;
    use crate::models::fused_ops::testing::{autodiff_gradients, close, matches_autodiff};
    use burn::tensor::{Device, Tensor};
    use proptest::prelude::*;
    use std::collections::HashMap;

    fn arch(aggregation: Aggregation, readout: Readout, fc: Vec<usize>) -> EccArchitecture {
        EccArchitecture {
            vocabulary_size: 6,
            classes: 3,
            edge_dim: 3,
            ecc: EccConfig {
                embedding_dim: 7,
                widths: vec![5, 6, 4],
                fc,
                aggregation,
                readout,
                ..EccConfig::default()
            },
        }
    }

    /// Loss, logits (in the step's order) and gradients through burn.
    fn through_burn(
        net: &EccNet,
        graphs: &[&EncodedGraph],
        class_weights: Option<&[f32]>,
        device: &Device,
    ) -> (f32, Vec<f32>, Vec<usize>, HashMap<String, Vec<f32>>) {
        let (logits, order) = net.forward_by_size(graphs, false, device);
        let truth: Vec<usize> = order.iter().map(|&i| graphs[i].label.unwrap()).collect();
        let targets = crate::train::targets(&truth, device);
        let loss = match class_weights {
            Some(w) => crate::train::weighted_cross_entropy(
                logits.clone(),
                targets,
                Tensor::from_data(burn::tensor::TensorData::new(w.to_vec(), [w.len()]), device),
            ),
            None => crate::train::cross_entropy(logits.clone(), targets),
        };
        let grads = loss.backward();
        let l = loss.into_data().try_to_vec::<f32>().unwrap()[0];
        let flat = logits.into_data().try_to_vec::<f32>().unwrap();
        (l, flat, order, autodiff_gradients(net, &grads))
    }

    /// 1e-5, times two growths of f32 rounding that the inputs cause:
    /// * a logit's rounding is 2^-24 of the magnitudes summed into it, and it
    ///   reaches every gradient through the softmax, so the error grows with
    ///   the logits' magnitude L: × (1 + L);
    /// * sum aggregation adds a node's n − 1 messages undivided, so through
    ///   the layers the intermediate values, and their rounding, grow up to
    ///   (n − 1)-fold beside the result: × (n_max − 1).
    ///
    /// Measured over 6 000 cases (graphs of up to 6 nodes): the worst error
    /// was 1.2e-6 of the scale with the mean, and 1.5e-5 × (1 + L) with the
    /// sum. Not a tolerance matter: a ReLU input or a max-readout pair within
    /// rounding of a tie, where the two sides may route the gradient
    /// differently (a kink, not an error); [`near_a_kink`] keeps such cases
    /// out of the comparison (64 000 fresh cases, `HOI_PROPTEST_SCALE=1000`,
    /// 0 failures).
    fn tolerance(aggregation: Aggregation, graphs: &[EncodedGraph], logits: &[f32]) -> f32 {
        let l = logits.iter().fold(0f32, |m, v| m.max(v.abs()));
        let n_max = graphs.iter().map(|g| g.classes.len()).max().unwrap_or(1);
        let growth = match aggregation {
            Aggregation::Sum => n_max.saturating_sub(1).max(1) as f32,
            _ => 1.0,
        };
        1e-5 * (1.0 + l) * growth
    }

    fn check(
        arch: &EccArchitecture,
        graphs: &[EncodedGraph],
        seed: u64,
        class_weights: Option<&[f32]>,
        threads: usize,
    ) -> Result<(), TestCaseError> {
        let device = Device::flex().autodiff();
        let net = EccNet::init(arch, seed, &device);
        let refs: Vec<&EncodedGraph> = graphs.iter().collect();
        let (loss, logits, order, expected) = through_burn(&net, &refs, class_weights, &device);
        let tol = tolerance(arch.ecc.aggregation, graphs, &logits);
        let fused = FusedEcc::new(arch, &weights::collect(&net), true).unwrap();
        let step = fused.step(&refs, class_weights, threads);
        prop_assert_eq!(&step.order, &order);
        matches_autodiff(
            (step.loss, &step.logits, &step.gradients),
            loss,
            &logits,
            &expected,
            tol,
        )
    }

    /// Whether the network at `seed` is, on `graphs`, within rounding of a
    /// kink, where the gradient is not unique and the two paths may each
    /// take a different valid sub-gradient: a ReLU input at 0, or two nodes
    /// tied for a channel's max (the paths' last bits decide which gets the
    /// gradient). Such cases are compared nowhere: the gradients would differ
    /// by the whole routed value, not by rounding. Seen in the fused forward
    /// pass two ways, each far above both paths' f32 rounding (a few 1e-7 of
    /// the values, see [`tolerance`]):
    /// * the pattern of active ReLUs and of each channel's max node changes
    ///   when the positions move by 1e-4 of themselves either way (a ReLU
    ///   input near 0, from either side; 1e-5 let through a case where the
    ///   paths' rounding moved an input across 0 further than the nudge did);
    /// * a ReLU output in (0, 1e-4 of the scale], or a channel's top two
    ///   nodes within that of each other.
    ///
    /// Measured: without the first rule 1 case in 43 725 failed (sum
    /// aggregation, a ReLU input just below 0 in one path and above it in the
    /// other; `proptest-regressions` keeps it).
    fn near_a_kink(arch: &EccArchitecture, graphs: &[EncodedGraph], seed: u64) -> bool {
        const MARGIN: f32 = 1e-4;
        const NUDGE: f32 = 1e-4;
        let net = EccNet::init(arch, seed, &Device::flex());
        let fused = FusedEcc::new(arch, &weights::collect(&net), true).unwrap();
        let max_readout = fused.readout == Readout::Max;
        // Which ReLUs are on, and which node holds each channel's max.
        let pattern = |g: &EncodedGraph| -> Vec<usize> {
            let f = fused.forward(&[g]);
            let mut out: Vec<usize> =
                f.hs.iter()
                    .chain(f.xs.iter().skip(1))
                    .flat_map(|h| h.iter().map(|&v| usize::from(v > 0.0)))
                    .collect();
            if max_readout {
                let last = f.hs.last().expect("a layer");
                for c in 0..last.ncols() {
                    let column = last.column(c);
                    let first_max = (0..column.len())
                        .max_by(|&a, &b| column[a].total_cmp(&column[b]).then(b.cmp(&a)))
                        .unwrap_or(0);
                    out.push(first_max);
                }
            }
            out
        };
        let scaled = |g: &EncodedGraph, k: f32| EncodedGraph {
            pos: g.pos.iter().map(|p| p.map(|v| v * k)).collect(),
            ..g.clone()
        };
        graphs.iter().any(|g| {
            let here = pattern(g);
            if [1.0 + NUDGE, 1.0 - NUDGE]
                .iter()
                .any(|&k| pattern(&scaled(g, k)) != here)
            {
                return true;
            }
            let f = fused.forward(&[g]);
            let scale =
                f.hs.iter()
                    .chain(&f.xs)
                    .flat_map(|h| h.iter())
                    .fold(1f32, |m, v| m.max(v.abs()));
            let eps = MARGIN * scale;
            let relu =
                f.hs.iter()
                    .chain(f.xs.iter().skip(1))
                    .flat_map(|h| h.iter())
                    .any(|&v| v > 0.0 && v <= eps);
            let tie = max_readout && {
                let last = f.hs.last().expect("a layer");
                (0..last.ncols()).any(|c| {
                    let mut column: Vec<f32> = last.column(c).to_vec();
                    column.sort_by(|a, b| b.total_cmp(a));
                    column.len() > 1 && column[0] > 0.0 && column[0] - column[1] <= eps
                })
            };
            relu || tie
        })
    }

    fn labelled_graph() -> impl Strategy<Value = EncodedGraph> {
        (1usize..7).prop_flat_map(|n| {
            (
                proptest::collection::vec(0u32..6, n),
                proptest::collection::vec(proptest::array::uniform3(-2.0f32..2.0), n),
                0usize..3,
            )
                .prop_map(|(classes, pos, label)| EncodedGraph {
                    classes,
                    pos,
                    label: Some(label),
                })
        })
    }

    proptest! {
        #![proptest_config(crate::testutil::proptest_config(64))]

        /// The hand-written gradients are burn autodiff's, for both
        /// aggregations and readouts, with and without a hidden FC layer and
        /// class weights, on graphs of 1-6 nodes in one or more chunks.
        #[test]
        fn gradients_equal_burn_autodiff(
            graphs in proptest::collection::vec(labelled_graph(), 1..12),
            mean in any::<bool>(),
            max_readout in any::<bool>(),
            hidden in any::<bool>(),
            weighted in any::<bool>(),
            threads in 1usize..4,
            seed in 0u64..1000,
        ) {
            let a = arch(
                if mean { Aggregation::Mean } else { Aggregation::Sum },
                if max_readout { Readout::Max } else { Readout::Mean },
                if hidden { vec![5] } else { vec![] },
            );
            prop_assume!(!near_a_kink(&a, &graphs, seed), "within rounding of a kink");
            let w = [0.5f32, 2.0, 1.25];
            check(&a, &graphs, seed, weighted.then_some(&w[..]), threads)?;
        }
    }

    /// More graphs of one size than a chunk holds: the chunks' sums add up.
    #[test]
    fn many_chunks_add_up() {
        let graphs: Vec<EncodedGraph> = (0..3 * CHUNK + 5)
            .map(|i| EncodedGraph {
                classes: vec![(i % 6) as u32, ((i + 1) % 6) as u32, 2, 4],
                pos: (0..4)
                    .map(|j| {
                        let x = (i * 7 + j * 3) as f32;
                        [(x * 0.37).sin(), (x * 0.11).cos(), 1.0 + 0.1 * j as f32]
                    })
                    .collect(),
                label: Some(i % 3),
            })
            .collect();
        let a = arch(Aggregation::Mean, Readout::Max, vec![5]);
        check(&a, &graphs, 7, None, 2).unwrap();
    }

    /// The thread count never changes a bit of the result.
    #[test]
    fn threads_do_not_change_the_result() {
        let graphs: Vec<EncodedGraph> = (0..2 * CHUNK + 3)
            .map(|i| EncodedGraph {
                classes: (0..2 + i % 5).map(|j| ((i + j) % 6) as u32).collect(),
                pos: (0..2 + i % 5)
                    .map(|j| [j as f32 * 0.3, (i as f32 * 0.7).sin(), 0.9])
                    .collect(),
                label: Some(i % 3),
            })
            .collect();
        let a = arch(Aggregation::Mean, Readout::Max, vec![5]);
        let net = EccNet::init(&a, 3, &Device::flex());
        let fused = FusedEcc::new(&a, &weights::collect(&net), true).unwrap();
        let refs: Vec<&EncodedGraph> = graphs.iter().collect();
        let one = fused.step(&refs, None, 1);
        let three = fused.step(&refs, None, 3);
        assert_eq!(one.loss, three.loss);
        assert_eq!(one.logits, three.logits);
        assert_eq!(one.gradients, three.gradients);
    }

    /// Inference alone (`logits`) is the step's forward pass and burn's.
    #[test]
    fn logits_equal_the_burn_forward() {
        let graphs: Vec<EncodedGraph> = (0..CHUNK + 40)
            .map(|i| EncodedGraph {
                classes: (0..1 + i % 7).map(|j| ((i * 3 + j) % 6) as u32).collect(),
                pos: (0..1 + i % 7)
                    .map(|j| [(j as f32 * 0.9).cos(), (i as f32 * 0.3).sin(), 1.2])
                    .collect(),
                label: Some(i % 3),
            })
            .collect();
        let refs: Vec<&EncodedGraph> = graphs.iter().collect();
        for (agg, readout) in [
            (Aggregation::Mean, Readout::Max),
            (Aggregation::Sum, Readout::Mean),
        ] {
            let a = arch(agg, readout, vec![5]);
            let device = Device::flex();
            let net = EccNet::init(&a, 11, &device);
            let fused = FusedEcc::new(&a, &weights::collect(&net), false).unwrap();
            let (logits, order) = fused.logits(&refs, 2);
            let (expected, expected_order) = net.forward_by_size(&refs, false, &device);
            let expected = expected.into_data().try_to_vec::<f32>().unwrap();
            assert_eq!(order, expected_order);
            assert!(close(
                &logits,
                &expected,
                tolerance(agg, &graphs, &expected)
            ));
            assert_eq!(logits, fused.step(&refs, None, 1).logits);
        }
    }

    #[test]
    fn fixed_embedding_gets_no_gradient() {
        let a = arch(Aggregation::Mean, Readout::Max, vec![]);
        let net = EccNet::init(&a, 3, &Device::flex());
        let fused = FusedEcc::new(&a, &weights::collect(&net), false).unwrap();
        let g = EncodedGraph {
            classes: vec![0, 1],
            pos: vec![[0.0; 3], [1.0, 0.0, 0.0]],
            label: Some(1),
        };
        let step = fused.step(&[&g], None, 1);
        assert!(!step.gradients.contains_key("embedding"));
        assert!(step.gradients.contains_key("layers.0.root"));
    }
}
