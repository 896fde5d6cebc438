//! The GCN-GRU network on the CPU without a tensor runtime: one training
//! step with a hand-written backward pass (loss, logits and every
//! parameter's gradient, no autodiff tape), and the forward pass alone for
//! validation and evaluation. `tests` hold both to burn's autodiff and
//! forward pass (`network.rs`) on random sequences.
//!
//! **GCN.** A star graph's normalised adjacency has a closed form
//! (`StarGraph::normalized_adjacency`): with a_00 = 1/d_0, a_0j = w_j /
//! √(d_0·d_j) and a_jj = 1/d_j,
//!
//! ```text
//! (Â·Y)_0 = a_00·Y_0 + Σ_j a_0j·Y_j          (Â·Y)_j = a_0j·Y_0 + a_jj·Y_j
//! ```
//!
//! so a layer costs n·din·dout for Y = H·W and O(n·dout) for the propagation,
//! and Â is symmetric: the propagation's backward is the same propagation.
//! Layer 1's input is a class embedding (then positions and features), so
//! its class part E·W_1 is a per-class table computed once a step and looked
//! up per node; its gradient is Eᵀ times the per-class sums. With the
//! `centre` readout the last layer needs the centre's row only, so it
//! propagates first and multiplies after: (Σ_j a_0j·h_j)·W, one row a graph.
//!
//! **Step input.** A step's input x (`GcnGru::temporal`) is embeddings in
//! blocks of columns (the own view's, each robot slot's, or the mean of the
//! others') plus a few flags and the pose. Its input transform x·W_i is
//! computed block by block, only for the views that are there (a missing
//! view is a zero block), and so is its backward.
//!
//! **GRU** (burn's, PyTorch's equations, reset applied after the product):
//!
//! ```text
//! z = σ(x·W_iz + b_iz + h·W_hz + b_hz)     r = σ(x·W_ir + b_ir + h·W_hr + b_hr)
//! n = tanh(x·W_in + b_in + r ⊙ (h·W_hn + b_hn))     h' = (1 − z) ⊙ n + z ⊙ h
//! ```
//!
//! with the three gates' weights side by side, so each product is one GEMM
//! (matrixmultiply through ndarray: SIMD chosen at run time, no `unsafe`).
//!
//! Windows are cut into chunks of [`CHUNK`] in their given order, each chunk
//! computed on its own thread and the chunks summed in a fixed order: the
//! result does not depend on the number of threads.

// The kernels walk nodes, rows and channels by index, each index reading
// several arrays (coefficients, gates, caches) at once.
#![allow(clippy::needless_range_loop)]

use std::collections::{BTreeMap, HashMap};

use ndarray::{Array2, Axis};

use crate::checkpoint::weights::NamedTensor;
use crate::models::fused_ops::{
    Dense, LinearGrads, Tensors, add, broadcast, cols, cols_mut, cross_entropy, head_backward,
    head_forward, load_head, mm, on_threads, relu_back, rows, rows_mut,
};
use crate::models::gcn_gru::config::{Fusion, GcnReadout};
use crate::models::gcn_gru::encoding::{SequenceSet, StarGraph, Window};
use crate::models::gcn_gru::network::GcnGruArchitecture;
use crate::models::windows::StepViews;

/// Windows per chunk: each chunk's step products have 32 rows and its input
/// transforms 4 × 32 (T = 3), enough for the GEMM kernel's speed, and a batch
/// of 64 gives two threads a chunk each.
const CHUNK: usize = 32;

/// The GRU's gates in the order of the stacked weights' column blocks.
const GATES: [&str; 3] = ["update_gate", "reset_gate", "new_gate"];

/// Why the fused pass does not cover an architecture (then burn's forward
/// pass and autodiff run it); `training`: the step, which has no dropout.
pub fn unsupported(arch: &GcnGruArchitecture, training: bool) -> Option<&'static str> {
    if training && arch.temporal.dropout > 0.0 {
        Some("dropout (temporal.dropout)")
    } else {
        None
    }
}

/// One GCN layer: H' = ReLU(Â·H·W + b).
struct Gcn {
    /// [din, dout]; layer 1's rows after the embedding's are its extras'.
    w: Array2<f32>,
    bias: Vec<f32>,
}

/// The network's weights, laid out for the step.
pub struct FusedGcnGru {
    readout: GcnReadout,
    fusion: Fusion,
    steps: usize,
    stride: u64,
    robots: usize,
    pose_dim: usize,
    positions: bool,
    feat_dim: usize,
    /// [vocabulary, embedding_dim].
    embedding: Array2<f32>,
    gcn: Vec<Gcn>,
    /// [V, d1]: E·W_1's class rows, layer 1's product per class.
    table: Array2<f32>,
    /// The first column of each embedding block of a step input: the own
    /// view, then each robot's slot (`concat`) or the others' mean (`mean`).
    blocks: Vec<usize>,
    /// The columns of the step input that are not embeddings, in the order
    /// [`Gathered::small`] holds them: own seen, pose and its flag, then each
    /// robot's seen flag and the one-hot of the own robot (`concat`) or the
    /// share of others seen (`mean`).
    small: Vec<usize>,
    hidden: usize,
    /// [step width, 3H]: the update, reset and new gates' input transforms
    /// side by side, and their biases.
    wi: Array2<f32>,
    bi: Vec<f32>,
    /// `wi`'s rows of the `small` columns.
    wi_small: Array2<f32>,
    /// [H, 3H] and [3H]: the hidden transforms.
    wh: Array2<f32>,
    bh: Vec<f32>,
    head: Vec<Dense>,
}

/// What one step computed.
pub struct Step {
    /// The batch's mean (or class-weighted mean) cross-entropy.
    pub loss: f64,
    /// Logits, one row per window, in the windows' order.
    pub logits: Vec<f32>,
    /// The loss's gradient for every parameter, by parameter path
    /// (`gcn.0.weight`, `gru.update_gate.input_transform.weight`, …),
    /// flattened as the parameter is.
    pub gradients: BTreeMap<String, Vec<f32>>,
}

/// One use of a view's embedding in a step input: row `row` (step-major,
/// s·B + window) gets `scale` × graph `graph`'s embedding in the block.
#[derive(Clone, Copy)]
struct Use {
    row: usize,
    graph: usize,
    scale: f32,
}

/// A chunk of windows as the fused pass reads them.
/// `V`: a star graph (training, evaluation) or an embedding a robot holds
/// (`FusedGcnGru::logits_of_views`).
struct Gathered<V> {
    /// The distinct views the chunk uses, in first-use order.
    views: Vec<V>,
    /// Per embedding block, where its views go.
    uses: Vec<Vec<Use>>,
    /// [S·B, small columns], step-major.
    small: Array2<f32>,
    windows: usize,
}

/// The GCN's nodes of a chunk's views, stacked.
struct Nodes {
    /// Node range of each graph.
    offsets: Vec<usize>,
    /// Per node: its coefficient with the centre (a_00 for the centre, a_0j
    /// for leaf j) and its own (a_jj; 0 for the centre).
    with_centre: Vec<f32>,
    own: Vec<f32>,
    classes: Vec<usize>,
    /// [N, extra]: positions and / or features.
    extras: Array2<f32>,
}

/// A GCN layer's output (after the ReLU), and for a centre-only layer after
/// the first, its propagated input Σ_j a_0j·h_j.
enum LayerOut {
    Nodes(Array2<f32>),
    Centre {
        h: Array2<f32>,
        propagated: Option<Array2<f32>>,
    },
}

impl LayerOut {
    fn h(&self) -> &Array2<f32> {
        match self {
            LayerOut::Nodes(h) | LayerOut::Centre { h, .. } => h,
        }
    }
}

/// The GRU's state at one step, for the backward pass.
struct GruStep {
    h_prev: Array2<f32>,
    /// [B, 3H]: z, r and n side by side.
    gates: Array2<f32>,
    /// [B, H]: h·W_hn + b_hn.
    hn: Array2<f32>,
}

/// A chunk's forward pass: what its backward pass reads.
struct Forward {
    nodes: Nodes,
    layers: Vec<LayerOut>,
    embeddings: Array2<f32>,
    /// Per embedding block, the scaled embeddings of its uses.
    block_inputs: Vec<Array2<f32>>,
    gru: Vec<GruStep>,
    /// The head's inputs.
    xs: Vec<Array2<f32>>,
    logits: Array2<f32>,
}

/// What the GRU and the head computed, for the backward pass.
struct Temporal {
    block_inputs: Vec<Array2<f32>>,
    gru: Vec<GruStep>,
    xs: Vec<Array2<f32>>,
    logits: Array2<f32>,
}

/// One chunk's gradients.
struct Grads {
    /// Per GCN layer (dW, db); layer 1's dW holds its extras' rows only.
    gcn: Vec<LinearGrads>,
    /// [V, d1]: layer 1's gradient per class.
    table: Array2<f32>,
    wi: Array2<f32>,
    bi: Vec<f32>,
    wh: Array2<f32>,
    bh: Vec<f32>,
    head: Vec<LinearGrads>,
}

impl Grads {
    fn add(&mut self, o: &Grads) {
        for (a, b) in self.gcn.iter_mut().zip(&o.gcn) {
            a.0 += &b.0;
            add(&mut a.1, &b.1);
        }
        self.table += &o.table;
        self.wi += &o.wi;
        add(&mut self.bi, &o.bi);
        self.wh += &o.wh;
        add(&mut self.bh, &o.bh);
        for (a, b) in self.head.iter_mut().zip(&o.head) {
            a.0 += &b.0;
            add(&mut a.1, &b.1);
        }
    }
}

fn sigmoid(x: f32) -> f32 {
    1.0 / (1.0 + (-x).exp())
}

/// tanh through one `exp`: libm's `tanhf` (through `expm1f`) took a tenth
/// of a training step. (1 − e)/(1 + e) with e = exp(−2|x|) is within a few
/// f32 ulps of 1 of tanh, so its absolute error stays at f32 rounding.
fn tanh(x: f32) -> f32 {
    let e = (-2.0 * x.abs()).exp();
    ((1.0 - e) / (1.0 + e)).copysign(x)
}

impl FusedGcnGru {
    /// The weights of `tensors` (a network's [`crate::checkpoint::weights::collect`]).
    pub fn new(arch: &GcnGruArchitecture, tensors: &[NamedTensor]) -> anyhow::Result<Self> {
        let t = Tensors::new(tensors);
        let g = &arch.gcn;
        let embedding = t.matrix("embedding", arch.vocabulary_size, g.embedding_dim)?;
        let (positions, feat_dim) = arch.extra_inputs();
        let mut din = g.embedding_dim + if positions { 3 } else { 0 } + feat_dim;
        let mut gcn = Vec::new();
        for (l, &dout) in g.widths.iter().enumerate() {
            gcn.push(Gcn {
                w: t.matrix(&format!("gcn.{l}.weight"), din, dout)?,
                bias: t.vector(&format!("gcn.{l}.bias"), dout)?,
            });
            din = dout;
        }
        let e = din;
        let first = gcn.first().ok_or_else(|| anyhow::anyhow!("no GCN layer"))?;
        let mut table = Array2::zeros((arch.vocabulary_size, first.w.ncols()));
        mm(
            1.0,
            embedding.view(),
            rows(&first.w, ..g.embedding_dim),
            0.0,
            table.view_mut(),
        );
        let (r, p) = (arch.robots.len(), arch.pose_dim);
        let (mut blocks, mut small) = (vec![0], vec![e]);
        let mut col = e + 1;
        if p > 0 {
            small.extend(col..=col + p);
            col += p + 1;
        }
        if r > 1 {
            match arch.temporal.fusion {
                Fusion::Concat => {
                    for _ in 0..r {
                        blocks.push(col);
                        small.push(col + e);
                        col += e + 1;
                    }
                    small.extend(col..col + r);
                    col += r;
                }
                Fusion::Mean => {
                    blocks.push(col);
                    small.push(col + e);
                    col += e + 1;
                }
            }
        }
        let width = arch.step_width();
        anyhow::ensure!(col == width, "step layout {col} ≠ step width {width}");
        let hidden = arch.temporal.hidden;
        let stack = |side: &str, din: usize| -> anyhow::Result<(Array2<f32>, Vec<f32>)> {
            let mut w = Array2::zeros((din, 3 * hidden));
            let mut b = Vec::with_capacity(3 * hidden);
            for (k, gate) in GATES.iter().enumerate() {
                let name = format!("gru.{gate}.{side}");
                cols_mut(&mut w, k * hidden..(k + 1) * hidden).assign(&t.matrix(
                    &format!("{name}.weight"),
                    din,
                    hidden,
                )?);
                b.extend(t.vector(&format!("{name}.bias"), hidden)?);
            }
            Ok((w, b))
        };
        let (wi, bi) = stack("input_transform", width)?;
        let (wh, bh) = stack("hidden_transform", hidden)?;
        let wi_small = wi.select(Axis(0), &small);
        let head = load_head(
            &t,
            "head",
            hidden,
            arch.temporal.fc.iter().copied().chain([arch.classes]),
        )?;
        Ok(Self {
            readout: g.readout,
            fusion: arch.temporal.fusion,
            steps: arch.steps,
            stride: arch.stride,
            robots: r,
            pose_dim: p,
            positions,
            feat_dim,
            embedding,
            gcn,
            table,
            blocks,
            small,
            hidden,
            wi,
            bi,
            wi_small,
            wh,
            bh,
            head,
        })
    }

    /// The loss of `windows` of `set` against their sequences' labels
    /// (weighted by `class_weights[label]` when given, PyTorch's weighted
    /// mean), its gradients and the logits, on up to `threads` threads.
    pub fn step(
        &self,
        set: &SequenceSet,
        windows: &[Window],
        class_weights: Option<&[f32]>,
        threads: usize,
    ) -> Step {
        let label = |w: &Window| set.sequences[w.sequence].label.expect("labelled");
        let weight = |w: &Window| class_weights.map_or(1.0, |c| c[label(w)]);
        let total: f32 = windows.iter().map(weight).sum();
        let chunks: Vec<&[Window]> = windows.chunks(CHUNK).collect();
        let outs = on_threads(&chunks, threads, |chunk| {
            let labels: Vec<usize> = chunk.iter().map(label).collect();
            let weights: Vec<f32> = chunk.iter().map(|w| weight(w) / total).collect();
            let gathered = self.gather(set, chunk);
            let f = self.forward(&gathered);
            let (loss, da) = cross_entropy(&f.logits, &labels, &weights);
            let logits = f.logits.clone();
            let views = !gathered.views.is_empty();
            (loss, logits, self.backward(f, &gathered, da), views)
        });
        let mut loss = 0f64;
        let mut logits = Vec::with_capacity(windows.len() * self.head_classes());
        let mut total_grads: Option<Grads> = None;
        // A batch where no robot saw the worker has no view for the GCN:
        // burn's forward pass then feeds the GRU zeros, cut from the
        // embedding and the GCN, which get no gradient (and Adam leaves them,
        // and their moments, alone).
        let views = outs.iter().any(|o| o.3);
        for (l, lg, g, _) in outs {
            loss += l;
            logits.extend(lg.iter());
            match &mut total_grads {
                Some(t) => t.add(&g),
                None => total_grads = Some(g),
            }
        }
        Step {
            loss,
            logits,
            gradients: self.named(total_grads.expect("at least one window"), views),
        }
    }

    /// Class logits of `windows` of `set`, one row each in order, on up to
    /// `threads` threads.
    pub fn logits(&self, set: &SequenceSet, windows: &[Window], threads: usize) -> Vec<Vec<f32>> {
        let chunks: Vec<&[Window]> = windows.chunks(CHUNK).collect();
        on_threads(&chunks, threads, |chunk| {
            self.forward(&self.gather(set, chunk)).logits
        })
        .iter()
        .flat_map(|l| l.rows().into_iter().map(|r| r.to_vec()).collect::<Vec<_>>())
        .collect()
    }

    /// The GCN embedding of one robot's view (what a robot shares).
    pub fn embed(&self, star: &StarGraph) -> Vec<f32> {
        self.gcn_forward(&[star]).2.row(0).to_vec()
    }

    /// Class logits of one window seen from robot slot `own`, from the
    /// embeddings a robot holds (`models::windows::StepViews`, oldest step first).
    pub fn logits_of_views(&self, own: usize, steps: &[StepViews<'_>]) -> Vec<f32> {
        assert_eq!(steps.len(), self.steps, "one entry per step");
        let view = |_, step: usize, robot: usize| {
            let v: Option<&[f32]> = steps[step].0.get(robot).copied().flatten();
            v.map(|v| ((step, robot), v))
        };
        let c = self.arrange(&[own], view, |_, step| steps[step].1);
        let e = self.gcn.last().map_or(0, |l| l.bias.len());
        let mut embeddings = Array2::zeros((c.views.len(), e));
        for (mut row, v) in embeddings.rows_mut().into_iter().zip(&c.views) {
            row.assign(&ndarray::ArrayView1::from(*v));
        }
        self.temporal_forward(&embeddings, &c)
            .logits
            .row(0)
            .to_vec()
    }

    fn head_classes(&self) -> usize {
        self.head.last().map_or(0, |d| d.bias.len())
    }

    /// The views `windows` of `set` use and where each goes.
    fn gather<'a>(&self, set: &'a SequenceSet, windows: &[Window]) -> Gathered<&'a StarGraph> {
        let frame = |wi: usize, step: usize| {
            let back = (self.steps - 1 - step) as u64 * self.stride;
            windows[wi].end.checked_sub(back)
        };
        let graph = |wi: usize, step: usize, robot: usize| {
            let seq = &set.sequences[windows[wi].sequence];
            frame(wi, step).and_then(|f| seq.graph_at(f, robot))
        };
        let owns: Vec<usize> = windows.iter().map(|w| w.own).collect();
        self.arrange(
            &owns,
            |wi, step, robot| graph(wi, step, robot).map(|g| (g, &set.graphs[g as usize])),
            |wi, step| {
                graph(wi, step, owns[wi]).and_then(|g| set.graphs[g as usize].pose.as_deref())
            },
        )
    }

    /// Where each view of the windows goes (`WindowBatch::new`'s rule), for
    /// windows seen from robot slots `owns`: `view(window, step, robot)` is
    /// the view robot `robot` had at that step, if it saw the worker, under a
    /// key that tells repeats apart; `pose(window, step)` the own pose.
    fn arrange<'p, K: std::hash::Hash + Eq, V>(
        &self,
        owns: &[usize],
        view: impl Fn(usize, usize, usize) -> Option<(K, V)>,
        pose: impl Fn(usize, usize) -> Option<&'p [f32]>,
    ) -> Gathered<V> {
        let (b, s, r, p) = (owns.len(), self.steps, self.robots, self.pose_dim);
        let mut small = Array2::zeros((s * b, self.small.len()));
        let mut uses = vec![Vec::new(); self.blocks.len()];
        let mut local: HashMap<K, usize> = HashMap::new();
        let mut views = Vec::new();
        // Where the robots' flags start among the small columns.
        let flags = 1 + if p > 0 { p + 1 } else { 0 };
        let concat = r > 1 && self.fusion == Fusion::Concat;
        let mut others = Vec::new();
        for (wi, &own) in owns.iter().enumerate() {
            for step in 0..s {
                let row = step * b + wi;
                if concat {
                    small[(row, flags + r + own)] = 1.0;
                }
                if p > 0
                    && let Some(pose) = pose(wi, step)
                {
                    for (k, &v) in pose.iter().take(p).enumerate() {
                        small[(row, 1 + k)] = v;
                    }
                    small[(row, 1 + p)] = 1.0;
                }
                others.clear();
                for robot in 0..r {
                    let Some((key, v)) = view(wi, step, robot) else {
                        continue;
                    };
                    let li = *local.entry(key).or_insert_with(|| {
                        views.push(v);
                        views.len() - 1
                    });
                    let one = |graph| Use {
                        row,
                        graph,
                        scale: 1.0,
                    };
                    if robot == own {
                        uses[0].push(one(li));
                        small[(row, 0)] = 1.0;
                    } else if concat {
                        uses[1 + robot].push(one(li));
                        small[(row, flags + robot)] = 1.0;
                    } else {
                        others.push(li);
                    }
                }
                if !others.is_empty() {
                    let scale = 1.0 / others.len() as f32;
                    uses[1].extend(others.iter().map(|&graph| Use { row, graph, scale }));
                    small[(row, flags)] = others.len() as f32 / (r - 1) as f32;
                }
            }
        }
        Gathered {
            views,
            uses,
            small,
            windows: b,
        }
    }

    fn nodes(&self, graphs: &[&StarGraph]) -> Nodes {
        let total: usize = graphs.iter().map(|g| g.len()).sum();
        let extra = if self.positions { 3 } else { 0 } + self.feat_dim;
        let mut nodes = Nodes {
            offsets: Vec::with_capacity(graphs.len() + 1),
            with_centre: Vec::with_capacity(total),
            own: Vec::with_capacity(total),
            classes: Vec::with_capacity(total),
            extras: Array2::zeros((total, extra)),
        };
        let mut at = 0;
        for g in graphs {
            nodes.offsets.push(at);
            // The same arithmetic as `StarGraph::normalized_adjacency`.
            let d0 = 1.0 + g.weights.iter().sum::<f32>();
            nodes.with_centre.push(1.0 / d0);
            nodes.own.push(0.0);
            for &w in &g.weights {
                let dj = 1.0 + w;
                nodes.with_centre.push(w / (d0 * dj).sqrt());
                nodes.own.push(1.0 / dj);
            }
            for i in 0..g.len() {
                nodes.classes.push(g.classes[i] as usize);
                let mut c = 0;
                if self.positions {
                    for k in 0..3 {
                        nodes.extras[(at + i, k)] = g.positions[i][k];
                    }
                    c = 3;
                }
                for k in 0..self.feat_dim {
                    nodes.extras[(at + i, c + k)] = g.features[i * self.feat_dim + k];
                }
            }
            at += g.len();
        }
        nodes.offsets.push(at);
        nodes
    }

    /// The chunk through the network, keeping what the backward pass needs.
    fn forward(&self, c: &Gathered<&StarGraph>) -> Forward {
        let (nodes, layers, embeddings) = self.gcn_forward(&c.views);
        let t = self.temporal_forward(&embeddings, c);
        Forward {
            nodes,
            layers,
            embeddings,
            block_inputs: t.block_inputs,
            gru: t.gru,
            xs: t.xs,
            logits: t.logits,
        }
    }

    /// The GCN over `graphs`: their nodes, each layer's output and one
    /// embedding a graph.
    fn gcn_forward(&self, graphs: &[&StarGraph]) -> (Nodes, Vec<LayerOut>, Array2<f32>) {
        let nodes = self.nodes(graphs);
        let gs = graphs.len();
        let mut layers: Vec<LayerOut> = Vec::with_capacity(self.gcn.len());
        for (l, layer) in self.gcn.iter().enumerate() {
            let centre_only = l + 1 == self.gcn.len() && self.readout == GcnReadout::Centre;
            let out = if l == 0 {
                let y = self.first_product(&nodes);
                if centre_only {
                    LayerOut::Centre {
                        h: relu_biased(propagate_centre(&nodes, &y), &layer.bias),
                        propagated: None,
                    }
                } else {
                    LayerOut::Nodes(relu_biased(propagate(&nodes, &y), &layer.bias))
                }
            } else {
                let x = layers[l - 1].h();
                if centre_only {
                    let s = propagate_centre(&nodes, x);
                    let mut z = broadcast(&layer.bias, gs);
                    mm(1.0, s.view(), layer.w.view(), 1.0, z.view_mut());
                    z.mapv_inplace(|v| v.max(0.0));
                    LayerOut::Centre {
                        h: z,
                        propagated: Some(s),
                    }
                } else {
                    let mut y = Array2::zeros((x.nrows(), layer.w.ncols()));
                    mm(1.0, x.view(), layer.w.view(), 0.0, y.view_mut());
                    LayerOut::Nodes(relu_biased(propagate(&nodes, &y), &layer.bias))
                }
            };
            layers.push(out);
        }
        let embeddings = match layers.last().expect("at least one layer") {
            LayerOut::Centre { h, .. } => h.clone(),
            LayerOut::Nodes(h) => {
                let mut e = Array2::zeros((gs, h.ncols()));
                for g in 0..gs {
                    let (a, b) = (nodes.offsets[g], nodes.offsets[g + 1]);
                    let mean = rows(h, a..b).sum_axis(Axis(0)) / (b - a).max(1) as f32;
                    e.row_mut(g).assign(&mean);
                }
                e
            }
        };
        (nodes, layers, embeddings)
    }

    /// The GRU and the head over the step inputs of `c`, whose views are
    /// the rows of `embeddings`.
    fn temporal_forward<V>(&self, embeddings: &Array2<f32>, c: &Gathered<V>) -> Temporal {
        // The step inputs' transform: biases, flags and pose, then each
        // block's views.
        let (b, hd) = (c.windows, self.hidden);
        let mut gx = broadcast(&self.bi, self.steps * b);
        mm(
            1.0,
            c.small.view(),
            self.wi_small.view(),
            1.0,
            gx.view_mut(),
        );
        let mut block_inputs = Vec::with_capacity(self.blocks.len());
        for (k, uses) in c.uses.iter().enumerate() {
            let e = embeddings.ncols();
            let mut u = Array2::zeros((uses.len(), e));
            for (i, us) in uses.iter().enumerate() {
                let src = embeddings.row(us.graph);
                u.row_mut(i).zip_mut_with(&src, |a, &v| *a = us.scale * v);
            }
            let mut p = Array2::zeros((uses.len(), 3 * hd));
            let w = rows(&self.wi, self.blocks[k]..self.blocks[k] + e);
            mm(1.0, u.view(), w, 0.0, p.view_mut());
            for (i, us) in uses.iter().enumerate() {
                gx.row_mut(us.row).zip_mut_with(&p.row(i), |a, &v| *a += v);
            }
            block_inputs.push(u);
        }
        // The recurrence.
        let mut h = Array2::zeros((b, hd));
        let mut gru = Vec::with_capacity(self.steps);
        for s in 0..self.steps {
            let mut gh = broadcast(&self.bh, b);
            mm(1.0, h.view(), self.wh.view(), 1.0, gh.view_mut());
            let gxs = &slice(&gx)[s * b * 3 * hd..(s + 1) * b * 3 * hd];
            let mut gates = Array2::zeros((b, 3 * hd));
            let mut next = Array2::zeros((b, hd));
            let rows_of = gxs
                .chunks_exact(3 * hd)
                .zip(slice(&gh).chunks_exact(3 * hd))
                .zip(slice(&h).chunks_exact(hd))
                .zip(slice_mut(&mut gates).chunks_exact_mut(3 * hd))
                .zip(slice_mut(&mut next).chunks_exact_mut(hd));
            for ((((x, g), h), gates), next) in rows_of {
                for j in 0..hd {
                    let z = sigmoid(x[j] + g[j]);
                    let r = sigmoid(x[hd + j] + g[hd + j]);
                    let n = tanh(x[2 * hd + j] + r * g[2 * hd + j]);
                    gates[j] = z;
                    gates[hd + j] = r;
                    gates[2 * hd + j] = n;
                    next[j] = (1.0 - z) * n + z * h[j];
                }
            }
            let hn = cols(&gh, 2 * hd..).to_owned();
            gru.push(GruStep {
                h_prev: std::mem::replace(&mut h, next),
                gates,
                hn,
            });
        }
        let (xs, logits) = head_forward(&self.head, h);
        Temporal {
            block_inputs,
            gru,
            xs,
            logits,
        }
    }

    /// Layer 1's Y = H·W per node: the class table's row plus the extras'
    /// product.
    fn first_product(&self, nodes: &Nodes) -> Array2<f32> {
        let mut y = self.table.select(Axis(0), &nodes.classes);
        if nodes.extras.ncols() > 0 {
            let e = self.embedding.ncols();
            mm(
                1.0,
                nodes.extras.view(),
                rows(&self.gcn[0].w, e..),
                1.0,
                y.view_mut(),
            );
        }
        y
    }

    /// A chunk's gradients from its forward pass and the gradient `da` at
    /// its logits.
    fn backward(&self, f: Forward, c: &Gathered<&StarGraph>, da: Array2<f32>) -> Grads {
        let (b, hd) = (c.windows, self.hidden);
        let (head, mut dh) = head_backward(&self.head, &f.xs, da);
        // The recurrence, last step first.
        let mut dgx = Array2::zeros((self.steps * b, 3 * hd));
        let mut dwh = Array2::zeros(self.wh.dim());
        let mut dbh = vec![0f32; 3 * hd];
        for (s, st) in f.gru.iter().enumerate().rev() {
            let mut dgh = Array2::zeros((b, 3 * hd));
            let dgxs = &mut slice_mut(&mut dgx)[s * b * 3 * hd..(s + 1) * b * 3 * hd];
            let rows_of = dgxs
                .chunks_exact_mut(3 * hd)
                .zip(slice_mut(&mut dgh).chunks_exact_mut(3 * hd))
                .zip(slice_mut(&mut dh).chunks_exact_mut(hd))
                .zip(slice(&st.gates).chunks_exact(3 * hd))
                .zip(
                    slice(&st.h_prev)
                        .chunks_exact(hd)
                        .zip(slice(&st.hn).chunks_exact(hd)),
                );
            for ((((dx, dg), dh), gates), (h_prev, hn)) in rows_of {
                for j in 0..hd {
                    let (z, r, n) = (gates[j], gates[hd + j], gates[2 * hd + j]);
                    let d = dh[j];
                    let dan = d * (1.0 - z) * (1.0 - n * n);
                    let daz = d * (h_prev[j] - n) * z * (1.0 - z);
                    let dar = dan * hn[j] * r * (1.0 - r);
                    dx[j] = daz;
                    dx[hd + j] = dar;
                    dx[2 * hd + j] = dan;
                    dg[j] = daz;
                    dg[hd + j] = dar;
                    dg[2 * hd + j] = dan * r;
                    dh[j] = d * z;
                }
            }
            mm(1.0, st.h_prev.t(), dgh.view(), 1.0, dwh.view_mut());
            add(
                &mut dbh,
                dgh.sum_axis(Axis(0)).as_slice().expect("standard"),
            );
            mm(1.0, dgh.view(), self.wh.t(), 1.0, dh.view_mut());
        }
        // The step inputs' transform.
        let bi = dgx.sum_axis(Axis(0)).to_vec();
        let mut wi = Array2::zeros(self.wi.dim());
        let mut d_small = Array2::zeros(self.wi_small.dim());
        mm(1.0, c.small.t(), dgx.view(), 0.0, d_small.view_mut());
        for (k, &col) in self.small.iter().enumerate() {
            wi.row_mut(col).assign(&d_small.row(k));
        }
        let e = f.embeddings.ncols();
        let mut demb = Array2::zeros(f.embeddings.dim());
        for (k, uses) in c.uses.iter().enumerate() {
            let at = self.blocks[k];
            let d = dgx.select(Axis(0), &uses.iter().map(|u| u.row).collect::<Vec<_>>());
            mm(
                1.0,
                f.block_inputs[k].t(),
                d.view(),
                1.0,
                rows_mut(&mut wi, at..at + e),
            );
            let mut du = Array2::zeros((uses.len(), e));
            mm(
                1.0,
                d.view(),
                rows(&self.wi, at..at + e).t(),
                0.0,
                du.view_mut(),
            );
            for (i, us) in uses.iter().enumerate() {
                demb.row_mut(us.graph)
                    .zip_mut_with(&du.row(i), |a, &v| *a += us.scale * v);
            }
        }
        let (gcn, table) = self.gcn_backward(&f, demb);
        Grads {
            gcn,
            table,
            wi,
            bi,
            wh: dwh,
            bh: dbh,
            head,
        }
    }

    /// The GCN layers' gradients (layer 1's as its per-class table's and
    /// its extras' rows) from the gradient at the embeddings.
    fn gcn_backward(&self, f: &Forward, demb: Array2<f32>) -> (Vec<LinearGrads>, Array2<f32>) {
        let nodes = &f.nodes;
        // The gradient at the last layer's output.
        let mut dout = match f.layers.last().expect("at least one layer") {
            LayerOut::Centre { .. } => demb,
            LayerOut::Nodes(h) => {
                let mut d = Array2::zeros(h.dim());
                for g in 0..nodes.offsets.len() - 1 {
                    let (a, b) = (nodes.offsets[g], nodes.offsets[g + 1]);
                    let row = &demb.row(g) / (b - a).max(1) as f32;
                    for i in a..b {
                        d.row_mut(i).assign(&row);
                    }
                }
                d
            }
        };
        let mut grads = Vec::with_capacity(self.gcn.len());
        let mut table = Array2::zeros(self.table.dim());
        for l in (0..self.gcn.len()).rev() {
            let layer = &self.gcn[l];
            relu_back(&mut dout, f.layers[l].h());
            let db = dout.sum_axis(Axis(0)).to_vec();
            let mut dw = Array2::zeros(layer.w.dim());
            if l == 0 {
                let dy = match &f.layers[0] {
                    LayerOut::Centre { .. } => unpropagate_centre(nodes, &dout),
                    LayerOut::Nodes(_) => propagate(nodes, &dout),
                };
                for (i, &class) in nodes.classes.iter().enumerate() {
                    table
                        .row_mut(class)
                        .zip_mut_with(&dy.row(i), |a, &v| *a += v);
                }
                let e = self.embedding.ncols();
                let mut dextra = rows_mut(&mut dw, e..);
                mm(1.0, nodes.extras.t(), dy.view(), 0.0, dextra.view_mut());
                grads.push((dw.slice_axis(Axis(0), (e..).into()).to_owned(), db));
                break;
            }
            let x = f.layers[l - 1].h();
            let dx = match &f.layers[l] {
                LayerOut::Centre {
                    propagated: Some(s),
                    ..
                } => {
                    mm(1.0, s.t(), dout.view(), 0.0, dw.view_mut());
                    let mut ds = Array2::zeros(s.dim());
                    mm(1.0, dout.view(), layer.w.t(), 0.0, ds.view_mut());
                    unpropagate_centre(nodes, &ds)
                }
                _ => {
                    let dy = propagate(nodes, &dout);
                    mm(1.0, x.t(), dy.view(), 0.0, dw.view_mut());
                    let mut dx = Array2::zeros(x.dim());
                    mm(1.0, dy.view(), layer.w.t(), 0.0, dx.view_mut());
                    dx
                }
            };
            grads.push((dw, db));
            dout = dx;
        }
        grads.reverse();
        (grads, table)
    }

    /// Chunk gradients summed, by parameter path.
    /// (The embedding's and the GCN's only if the batch had `views`.)
    fn named(&self, g: Grads, views: bool) -> BTreeMap<String, Vec<f32>> {
        let flat = |a: Array2<f32>| {
            a.as_standard_layout()
                .into_owned()
                .into_raw_vec_and_offset()
                .0
        };
        let mut out = BTreeMap::new();
        let first = &self.gcn[0];
        let e = self.embedding.ncols();
        // Layer 1's class rows: table = E·W_e, so dW_e = Eᵀ·dT and dE = dT·W_eᵀ.
        let mut dw0 = Array2::zeros(first.w.dim());
        mm(
            1.0,
            self.embedding.t(),
            g.table.view(),
            0.0,
            rows_mut(&mut dw0, ..e),
        );
        let mut de = Array2::zeros(self.embedding.dim());
        mm(
            1.0,
            g.table.view(),
            rows(&first.w, ..e).t(),
            0.0,
            de.view_mut(),
        );
        out.insert("embedding".to_string(), flat(de));
        for (l, (dw, db)) in g.gcn.into_iter().enumerate() {
            let dw = if l == 0 {
                rows_mut(&mut dw0, e..).assign(&dw);
                std::mem::take(&mut dw0)
            } else {
                dw
            };
            out.insert(format!("gcn.{l}.weight"), flat(dw));
            out.insert(format!("gcn.{l}.bias"), db);
        }
        let hd = self.hidden;
        for (side, w, b) in [
            ("input_transform", &g.wi, &g.bi),
            ("hidden_transform", &g.wh, &g.bh),
        ] {
            for (k, gate) in GATES.iter().enumerate() {
                let name = format!("gru.{gate}.{side}");
                out.insert(
                    format!("{name}.weight"),
                    column_block(w, k * hd, (k + 1) * hd),
                );
                out.insert(format!("{name}.bias"), b[k * hd..(k + 1) * hd].to_vec());
            }
        }
        for (i, (dw, db)) in g.head.into_iter().enumerate() {
            out.insert(format!("head.{i}.weight"), flat(dw));
            out.insert(format!("head.{i}.bias"), db);
        }
        if !views {
            out.retain(|name, _| name != "embedding" && !name.starts_with("gcn."));
        }
        out
    }
}

/// A standard-layout matrix's values, row-major.
fn slice(a: &Array2<f32>) -> &[f32] {
    a.as_slice().expect("a standard-layout matrix")
}

fn slice_mut(a: &mut Array2<f32>) -> &mut [f32] {
    a.as_slice_mut().expect("a standard-layout matrix")
}

/// Columns `from..to` of `a`, row-major.
fn column_block(a: &Array2<f32>, from: usize, to: usize) -> Vec<f32> {
    let mut out = Vec::with_capacity(a.nrows() * (to - from));
    for row in slice(a).chunks_exact(a.ncols()) {
        out.extend_from_slice(&row[from..to]);
    }
    out
}

/// ReLU(z + b), row by row.
fn relu_biased(mut z: Array2<f32>, bias: &[f32]) -> Array2<f32> {
    for mut row in z.rows_mut() {
        row.zip_mut_with(&ndarray::ArrayView1::from(bias), |a, &b| {
            *a = (*a + b).max(0.0)
        });
    }
    z
}

/// Â·Y for every node of every star graph (Â is symmetric, so this is
/// also the propagation's backward).
fn propagate(nodes: &Nodes, y: &Array2<f32>) -> Array2<f32> {
    let mut z = Array2::zeros(y.dim());
    let d = y.ncols();
    let (ys, zs) = (slice(y), slice_mut(&mut z));
    for g in 0..nodes.offsets.len() - 1 {
        let (a, b) = (nodes.offsets[g], nodes.offsets[g + 1]);
        let centre = &mut zs[a * d..(a + 1) * d];
        for i in a..b {
            let c = nodes.with_centre[i];
            for (z, &y) in centre.iter_mut().zip(&ys[i * d..(i + 1) * d]) {
                *z += c * y;
            }
        }
        let y0 = &ys[a * d..(a + 1) * d];
        for i in a + 1..b {
            let (c, own) = (nodes.with_centre[i], nodes.own[i]);
            let zi = &mut zs[i * d..(i + 1) * d];
            for ((z, &y0), &yi) in zi.iter_mut().zip(y0).zip(&ys[i * d..(i + 1) * d]) {
                *z = c * y0 + own * yi;
            }
        }
    }
    z
}

/// (Â·Y)'s centre rows, one per graph.
fn propagate_centre(nodes: &Nodes, y: &Array2<f32>) -> Array2<f32> {
    let gs = nodes.offsets.len() - 1;
    let mut z = Array2::zeros((gs, y.ncols()));
    for g in 0..gs {
        for i in nodes.offsets[g]..nodes.offsets[g + 1] {
            let c = nodes.with_centre[i];
            z.row_mut(g).zip_mut_with(&y.row(i), |a, &v| *a += c * v);
        }
    }
    z
}

/// The backward of [`propagate_centre`]: each node's share of its graph's
/// centre-row gradient.
fn unpropagate_centre(nodes: &Nodes, dz: &Array2<f32>) -> Array2<f32> {
    let total = *nodes.offsets.last().expect("offsets");
    let mut dy = Array2::zeros((total, dz.ncols()));
    for g in 0..nodes.offsets.len() - 1 {
        for i in nodes.offsets[g]..nodes.offsets[g + 1] {
            let c = nodes.with_centre[i];
            dy.row_mut(i).zip_mut_with(&dz.row(g), |a, &v| *a = c * v);
        }
    }
    dy
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::checkpoint::weights;
    use crate::config::Config;
    use crate::models::fused_ops::testing::{autodiff_gradients, close, matches_autodiff};
    use crate::models::gcn_gru::config::GcnConfig;
    use crate::models::gcn_gru::config::TemporalConfig;
    use crate::models::gcn_gru::encoding::{Sequence, WindowBatch};
    use crate::models::gcn_gru::network::{GcnGru, RobotSlots};
    use burn::tensor::{Device, Tensor, TensorData};
    use proptest::prelude::*;
    use std::collections::HashMap;

    /// The shapes a case varies.
    #[derive(Debug, Clone)]
    struct Shape {
        robots: usize,
        fusion: Fusion,
        readout: GcnReadout,
        widths: Vec<usize>,
        fc: Vec<usize>,
        pose_dim: usize,
        positions: bool,
        feat_dim: usize,
    }

    fn arch(s: &Shape) -> GcnGruArchitecture {
        let mut temporal = Config::default().section::<TemporalConfig>().clone();
        temporal.fusion = s.fusion;
        temporal.pose = s.pose_dim > 0;
        temporal.pose_dim = s.pose_dim;
        temporal.hidden = 6;
        temporal.fc = s.fc.clone();
        GcnGruArchitecture {
            vocabulary_size: 4,
            classes: 3,
            robots: (0..s.robots).map(|r| format!("r{r}")).collect(),
            steps: 3,
            stride: 2,
            pose_dim: s.pose_dim,
            feat_dim: s.feat_dim,
            gcn: GcnConfig {
                embedding_dim: 5,
                widths: s.widths.clone(),
                node_position: s.positions,
                node_features: s.feat_dim > 0,
                readout: s.readout,
                ..GcnConfig::default()
            },
            temporal,
            robot_slots: RobotSlots::Fixed,
        }
    }

    fn shape() -> impl Strategy<Value = Shape> {
        (
            1usize..4,
            prop_oneof![Just(Fusion::Concat), Just(Fusion::Mean)],
            prop_oneof![Just(GcnReadout::Centre), Just(GcnReadout::Mean)],
            prop_oneof![Just(vec![7]), Just(vec![7, 4]), Just(vec![3, 5, 4])],
            prop_oneof![Just(vec![]), Just(vec![5])],
            prop_oneof![Just(0usize), Just(2)],
            any::<bool>(),
            prop_oneof![Just(0usize), Just(2)],
        )
            .prop_map(
                |(robots, fusion, readout, widths, fc, pose_dim, positions, feat_dim)| Shape {
                    robots,
                    fusion,
                    readout,
                    widths,
                    fc,
                    pose_dim,
                    positions,
                    feat_dim,
                },
            )
    }

    /// Sequences of frames 0..8 where each robot sees the worker at random
    /// frames (a star of 0-4 leaves, classes of 4, positions within 3 m,
    /// weights up to 3 m), and every window of T = 2 steps of 2 frames.
    fn sequences(
        s: &Shape,
        count: std::ops::Range<usize>,
    ) -> impl Strategy<Value = (SequenceSet, Vec<Window>)> + use<> {
        let (robots, pose_dim, feat_dim) = (s.robots, s.pose_dim, s.feat_dim);
        let star = (0usize..5).prop_flat_map(move |leaves| {
            let n = leaves + 1;
            (
                proptest::collection::vec(0u32..4, n),
                proptest::collection::vec(prop::array::uniform3(-3.0f32..3.0), n),
                proptest::collection::vec(0.0f32..3.0, leaves),
                proptest::collection::vec(-1.0f32..1.0, n * feat_dim),
                proptest::option::of(proptest::collection::vec(-1.0f32..1.0, pose_dim)),
            )
                .prop_map(move |(classes, positions, weights, features, pose)| {
                    StarGraph {
                        classes,
                        positions,
                        features,
                        weights,
                        pose: pose.filter(|_| pose_dim > 0),
                    }
                })
        });
        let sequence = (
            proptest::collection::vec(proptest::option::of(star), 9 * robots),
            0usize..3,
        );
        proptest::collection::vec(sequence, count).prop_map(move |seqs| {
            let mut set = SequenceSet::default();
            for (i, (views, label)) in seqs.into_iter().enumerate() {
                let mut seq = Sequence::new(format!("s{i}"), Some(label), 1);
                for (k, view) in views.into_iter().enumerate() {
                    let (frame, robot) = ((k / robots) as u64, k % robots);
                    match view {
                        Some(g) => {
                            set.graphs.push(g);
                            seq.observe(frame, robot, robots, set.graphs.len() as u32 - 1);
                        }
                        None => seq.tick(frame, robots),
                    }
                }
                set.sequences.push(seq);
            }
            let views: Vec<usize> = (0..robots).collect();
            let windows = set.windows(2, 2, 1, &views);
            (set, windows)
        })
    }

    /// Loss, logits and gradients through burn's forward pass and autodiff.
    fn through_burn(
        a: &GcnGruArchitecture,
        net: &GcnGru,
        set: &SequenceSet,
        windows: &[Window],
        class_weights: Option<&[f32]>,
        device: &Device,
    ) -> (f32, Vec<f32>, HashMap<String, Vec<f32>>) {
        let batch = WindowBatch::new(set, windows, a.layout(), a.extra_inputs(), device);
        let logits = net.forward(&batch, a.layout());
        let truth: Vec<usize> = windows
            .iter()
            .map(|w| set.sequences[w.sequence].label.unwrap())
            .collect();
        let targets = crate::train::targets(&truth, device);
        let loss = match class_weights {
            Some(w) => crate::train::weighted_cross_entropy(
                logits.clone(),
                targets,
                Tensor::from_data(TensorData::new(w.to_vec(), [w.len()]), device),
            ),
            None => crate::train::cross_entropy(logits.clone(), targets),
        };
        let grads = loss.backward();
        let l = loss.into_data().try_to_vec::<f32>().unwrap()[0];
        let flat = logits.into_data().try_to_vec::<f32>().unwrap();
        (l, flat, autodiff_gradients(net, &grads))
    }

    /// The largest error that f32 rounding allows here, relative to each
    /// tensor's scale (see [`close`]): 1e-5, times (1 + L) for the logits'
    /// magnitude L, whose rounding reaches every gradient through the softmax.
    fn tolerance(logits: &[f32]) -> f32 {
        let l = logits.iter().fold(0f32, |m, v| m.max(v.abs()));
        1e-5 * (1.0 + l)
    }

    fn check(
        s: &Shape,
        set: &SequenceSet,
        windows: &[Window],
        seed: u64,
        class_weights: Option<&[f32]>,
        threads: usize,
    ) -> Result<(), TestCaseError> {
        let a = arch(s);
        let device = Device::flex().autodiff();
        let net = GcnGru::init(&a, seed, &device);
        let (loss, logits, expected) = through_burn(&a, &net, set, windows, class_weights, &device);
        let tol = tolerance(&logits);
        let fused = FusedGcnGru::new(&a, &weights::collect(&net)).unwrap();
        let step = fused.step(set, windows, class_weights, threads);
        matches_autodiff(
            (step.loss, &step.logits, &step.gradients),
            loss,
            &logits,
            &expected,
            tol,
        )?;
        let forward: Vec<f32> = fused.logits(set, windows, threads).concat();
        prop_assert!(close(&forward, &logits, tol), "forward pass alone");
        // A robot's way: each view embedded alone, then each window from the
        // embeddings it holds.
        let classes = a.classes;
        for (wi, w) in windows.iter().enumerate() {
            let seq = &set.sequences[w.sequence];
            let graph = |step: usize, robot: usize| {
                let back = (a.steps - 1 - step) as u64 * a.stride;
                w.end.checked_sub(back).and_then(|f| seq.graph_at(f, robot))
            };
            let embedded: Vec<Vec<Option<Vec<f32>>>> = (0..a.steps)
                .map(|step| {
                    (0..s.robots)
                        .map(|r| graph(step, r).map(|g| fused.embed(&set.graphs[g as usize])))
                        .collect()
                })
                .collect();
            let steps: Vec<StepViews<'_>> = embedded
                .iter()
                .enumerate()
                .map(|(step, views)| {
                    let pose =
                        graph(step, w.own).and_then(|g| set.graphs[g as usize].pose.as_deref());
                    (views.iter().map(|v| v.as_deref()).collect(), pose)
                })
                .collect();
            let got = fused.logits_of_views(w.own, &steps);
            let want = &logits[wi * classes..(wi + 1) * classes];
            prop_assert!(
                close(&got, want, tol),
                "window {wi} from a robot's embeddings"
            );
        }
        Ok(())
    }

    /// Whether the network at `seed` is, on `set`, within rounding of a ReLU
    /// kink (a GCN layer's or the head's), where the gradient is not unique
    /// and the two paths may take different valid sub-gradients (as in the
    /// ECC test, `models::ecc::fused::tests::near_a_kink`): the pattern of
    /// active ReLUs changes when the views' positions, features and poses
    /// move by 1e-4 of themselves either way. Without it 1 case in 18 384
    /// failed at fresh seeds (an embedding gradient off by a routed value).
    fn near_a_kink(s: &Shape, set: &SequenceSet, windows: &[Window], seed: u64) -> bool {
        const NUDGE: f32 = 1e-4;
        let a = arch(s);
        let net = GcnGru::init(&a, seed, &Device::flex());
        let fused = FusedGcnGru::new(&a, &weights::collect(&net)).unwrap();
        let pattern = |set: &SequenceSet| -> Vec<bool> {
            let f = fused.forward(&fused.gather(set, windows));
            f.layers
                .iter()
                .map(|l| l.h())
                .chain(f.xs.iter().skip(1))
                .flat_map(|h| h.iter().map(|&v| v > 0.0))
                .collect()
        };
        let nudged = |k: f32| {
            let mut set = set.clone();
            for g in &mut set.graphs {
                g.positions.iter_mut().for_each(|p| *p = p.map(|v| v * k));
                g.features.iter_mut().for_each(|v| *v *= k);
                if let Some(pose) = &mut g.pose {
                    pose.iter_mut().for_each(|v| *v *= k);
                }
            }
            set
        };
        let here = pattern(set);
        [1.0 + NUDGE, 1.0 - NUDGE]
            .iter()
            .any(|&k| pattern(&nudged(k)) != here)
    }

    proptest! {
        #![proptest_config(crate::testutil::proptest_config(64))]

        /// Every gradient, the loss and the logits equal burn's autodiff, for
        /// one to three robots, both fusions, both readouts, one to three GCN
        /// layers, a hidden FC layer or none, pose, positions and features or
        /// none, with and without class weights, on 1-3 threads.
        #[test]
        fn gradients_equal_burn_autodiff(
            (s, (set, windows)) in shape().prop_flat_map(|s| (Just(s.clone()), sequences(&s, 1..4))),
            seed in 0u64..1000,
            weighted in any::<bool>(),
            threads in 1usize..4,
        ) {
            prop_assume!(!windows.is_empty());
            prop_assume!(!near_a_kink(&s, &set, &windows, seed), "within rounding of a kink");
            let class_weights = [0.5f32, 2.0, 1.25];
            check(&s, &set, &windows, seed, weighted.then_some(&class_weights[..]), threads)?;
        }
    }

    /// The seed's shape (concat fusion of 3 robots, pose, centre readout).
    fn seed_shape() -> Shape {
        Shape {
            robots: 3,
            fusion: Fusion::Concat,
            readout: GcnReadout::Centre,
            widths: vec![7, 4],
            fc: vec![],
            pose_dim: 2,
            positions: true,
            feat_dim: 0,
        }
    }

    /// Enough windows for several chunks: chunk sums add up to burn's batch,
    /// and the thread count changes no bit of the result.
    #[test]
    fn chunks_add_up_and_threads_change_nothing() {
        let s = seed_shape();
        use proptest::strategy::ValueTree;
        let mut runner = proptest::test_runner::TestRunner::deterministic();
        let (set, mut windows) = sequences(&s, 30..31)
            .new_tree(&mut runner)
            .unwrap()
            .current();
        windows.truncate(3 * CHUNK + 5);
        assert!(windows.len() > 2 * CHUNK, "{} windows", windows.len());
        check(&s, &set, &windows, 7, None, 2).unwrap();
        let a = arch(&s);
        let net = GcnGru::init(&a, 7, &Device::flex());
        let fused = FusedGcnGru::new(&a, &weights::collect(&net)).unwrap();
        let one = fused.step(&set, &windows, None, 1);
        let three = fused.step(&set, &windows, None, 3);
        assert_eq!(one.loss, three.loss);
        assert_eq!(one.logits, three.logits);
        assert_eq!(one.gradients, three.gradients);
    }

    /// Windows in which no robot saw the worker: burn cuts the GCN out of
    /// the graph (its embeddings become zeros), so neither side has a
    /// gradient for it, and the rest still agrees.
    #[test]
    fn a_batch_without_views_has_no_gcn_gradient() {
        let s = Shape {
            robots: 2,
            ..seed_shape()
        };
        let mut set = SequenceSet::default();
        for (i, label) in [0, 2].into_iter().enumerate() {
            let mut seq = Sequence::new(format!("s{i}"), Some(label), 1);
            for frame in 0..9 {
                seq.tick(frame, s.robots);
            }
            set.sequences.push(seq);
        }
        let windows = set.windows(2, 2, 1, &[0, 1]);
        assert_eq!(windows.len(), 20);
        check(&s, &set, &windows, 3, None, 2).unwrap();
        let a = arch(&s);
        let net = GcnGru::init(&a, 3, &Device::flex());
        let step = FusedGcnGru::new(&a, &weights::collect(&net))
            .unwrap()
            .step(&set, &windows, None, 1);
        assert!(!step.gradients.contains_key("embedding"));
        assert!(
            step.gradients
                .contains_key("gru.new_gate.input_transform.weight")
        );
    }

    #[test]
    fn dropout_in_training_is_not_covered() {
        let mut a = arch(&seed_shape());
        assert_eq!(unsupported(&a, true), None);
        a.temporal.dropout = 0.3;
        assert!(unsupported(&a, true).is_some());
        assert_eq!(unsupported(&a, false), None, "inference has no dropout");
    }
}
