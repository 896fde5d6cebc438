//! Inference on the host without a tensor runtime, for a robot that answers one
//! graph at a time: the ECC network with a one-Linear edge network, evaluated in
//! loops over buffers allocated once ([`Workspace`]), so a call allocates
//! nothing and pays no per-operation dispatch.
//!
//! Same factorisation as the tensor path (`network.rs`): layer 1 is a lookup in
//! the precomputed embedding·W table; every layer then goes through per-graph
//! sums (`first_layer_by_sums`, `layer_by_sums`: linear in the nodes) or,
//! where messages are not linear in the edge attributes or the graph is too
//! small for the sums to pay, per-node products x·[A_1 … A_K | B | W_root]
//! mixed per edge.
//! A call runs at the widest SIMD level the CPU has (`models::simd`, picked
//! at run time), with the weights laid out for sequential reads (`Quad`).
//! `tests` hold it equal to the burn forward pass.

use anyhow::{Result, bail};

use crate::checkpoint::weights::NamedTensor;
use crate::models::ecc::config::{Aggregation, Readout};
use crate::models::ecc::network::EccArchitecture;
use crate::models::scene::encoding::{EncodedGraph, edge_dim};
use crate::models::simd::{self, Mat, Scalar, Simd, WithSimd};

struct Layer {
    din: usize,
    dout: usize,
    /// [din, (K+2)·dout] row-major: A_1 … A_K, B, W_root.
    w: Vec<f32>,
    bias: Vec<f32>,
    /// For [`HostEcc::layer_by_sums`]: W_root − s·B, [din, dout] row-major, for
    /// graphs of n = 0..=FOLDED_MAX nodes (s = 1/(n − 1) for mean aggregation,
    /// 1 for sum; empty below 3 nodes and where messages are not linear).
    folded: Vec<Vec<f32>>,
    /// A_1 … A_3 and B packed for [`sums_products`] (empty for layer 1 and
    /// where messages are not linear).
    quad: Quad,
}

/// The largest graph whose W_root − s·B is precomputed (the seed's have 2-9
/// nodes); larger ones fold it per call.
const FOLDED_MAX: usize = 16;

struct Dense {
    din: usize,
    dout: usize,
    /// [din, dout] row-major.
    w: Vec<f32>,
    bias: Vec<f32>,
}

/// The network, laid out for loops.
pub struct HostEcc {
    k: usize,
    edge_distance: bool,
    aggregation: Aggregation,
    readout: Readout,
    /// [vocabulary, (K+2)·width_1]: embedding · W of layer 1.
    table: Vec<f32>,
    layers: Vec<Layer>,
    head: Vec<Dense>,
}

/// Reusable buffers for one graph of up to `max_nodes` nodes.
pub struct Workspace {
    x: Vec<f32>,
    y: Vec<f32>,
    h: Vec<f32>,
    a: Vec<f32>,
    b: Vec<f32>,
    /// Per-graph sums of [`HostEcc::layer_by_sums`]: inputs, then outputs.
    sums: Vec<f32>,
    projected: Vec<f32>,
    /// W_root − s·B of a graph larger than [`FOLDED_MAX`].
    fold: Vec<f32>,
}

impl HostEcc {
    /// Builds from checkpoint tensors; `None` when the architecture has an MLP
    /// edge network (the tensor path handles those).
    pub fn new(
        arch: &EccArchitecture,
        edge_distance: bool,
        tensors: &[NamedTensor],
    ) -> Result<Option<Self>> {
        if !arch.ecc.edge_hidden.is_empty() {
            return Ok(None);
        }
        let get = |name: &str| -> Result<&NamedTensor> {
            tensors
                .iter()
                .find(|t| t.name == name)
                .ok_or_else(|| anyhow::anyhow!("tensor {name:?} missing"))
        };
        let k = edge_dim(edge_distance);
        let lanes = simd::width();
        let mut layers = Vec::new();
        let mut din = arch.ecc.embedding_dim;
        for (l, &dout) in arch.ecc.widths.iter().enumerate() {
            let ew = get(&format!("layers.{l}.edge_net.0.weight"))?;
            let eb = get(&format!("layers.{l}.edge_net.0.bias"))?;
            let root = get(&format!("layers.{l}.root"))?;
            let bias = get(&format!("layers.{l}.bias"))?;
            if ew.shape != [k, din * dout] || root.shape != [din, dout] {
                bail!(
                    "layer {l}: unexpected shapes {:?} / {:?}",
                    ew.shape,
                    root.shape
                );
            }
            let (w, folded) = laid_out(
                [&ew.values, &eb.values, &root.values],
                (din, dout, k),
                edge_distance,
                arch.ecc.aggregation,
            );
            // Layer 1 is a table lookup; the sums need linear messages.
            let by_sums = l > 0 && linear_messages(edge_distance, arch.ecc.aggregation);
            let quad = Quad::new(&w, din, dout, lanes, by_sums);
            layers.push(Layer {
                din,
                dout,
                quad,
                w,
                bias: bias.values.clone(),
                folded,
            });
            din = dout;
        }
        let emb = get("embedding")?;
        let vocab = emb.shape[0];
        let first = &layers[0];
        let cols = (k + 2) * first.dout;
        if emb.shape != [vocab, first.din] {
            bail!("embedding: unexpected shape {:?}", emb.shape);
        }
        let mut table = vec![0f32; vocab * cols];
        simd::gemm(
            Mat::dense(&emb.values, first.din),
            Mat::dense(&first.w, cols),
            &mut table,
        );
        let mut head = Vec::new();
        for i in 0..=arch.ecc.fc.len() {
            let w = get(&format!("head.{i}.weight"))?;
            let b = get(&format!("head.{i}.bias"))?;
            head.push(Dense {
                din: w.shape[0],
                dout: w.shape[1],
                w: w.values.clone(),
                bias: b.values.clone(),
            });
        }
        Ok(Some(Self {
            k,
            edge_distance,
            aggregation: arch.ecc.aggregation,
            readout: arch.ecc.readout,
            table,
            layers,
            head,
        }))
    }

    pub fn workspace(&self, max_nodes: usize) -> Workspace {
        let widest = self
            .layers
            .iter()
            .map(|l| l.din.max(l.dout))
            .max()
            .unwrap_or(1);
        let widest_cols = self
            .layers
            .iter()
            .map(|l| (self.k + 2) * l.dout)
            .max()
            .unwrap_or(1);
        let head = self
            .head
            .iter()
            .map(|d| d.din.max(d.dout))
            .max()
            .unwrap_or(1);
        Workspace {
            x: vec![0.0; max_nodes * widest],
            y: vec![0.0; max_nodes * widest_cols],
            h: vec![0.0; max_nodes * widest],
            a: vec![0.0; head.max(widest)],
            b: vec![0.0; head.max(widest)],
            sums: vec![0.0; 4 * widest],
            projected: vec![0.0; 4 * widest],
            fold: vec![
                0.0;
                self.layers
                    .iter()
                    .map(|l| l.din * l.dout)
                    .max()
                    .unwrap_or(0)
            ],
        }
    }

    pub fn classes(&self) -> usize {
        self.head.last().map_or(0, |d| d.dout)
    }

    /// Class logits of one graph into `logits` (length [`HostEcc::classes`]),
    /// at the widest SIMD level this CPU has.
    pub fn logits(&self, g: &EncodedGraph, ws: &mut Workspace, logits: &mut [f32]) {
        simd::dispatch(Forward {
            host: self,
            g,
            ws,
            logits,
        });
    }

    #[inline(always)]
    fn logits_at<S: Simd>(&self, g: &EncodedGraph, ws: &mut Workspace, logits: &mut [f32]) {
        let n = g.classes.len();
        let linear = linear_messages(self.edge_distance, self.aggregation);
        for (l, layer) in self.layers.iter().enumerate() {
            // Sums per graph cost fewer multiply-adds than messages per node
            // from five nodes on in layer 1 (a table lookup either way) and
            // from three nodes on in the later layers.
            if l == 0 && n >= 5 && linear {
                self.first_layer_by_sums(layer, g, ws);
            } else if l > 0 && n >= 3 && linear {
                self.layer_by_sums::<S>(layer, &g.pos, ws, n);
            } else {
                self.layer_by_messages::<S>(l, layer, g, ws);
            }
        }
        self.pool(ws, n);
        self.head::<S>(ws, logits);
    }

    /// One layer from each node's messages: x·[A_1 … A_K | B | W_root] per
    /// node (layer 1: the table row of its class), mixed per edge by its
    /// attributes, aggregated, plus the root term and bias, ReLU.
    #[inline(always)]
    fn layer_by_messages<S: Simd>(
        &self,
        l: usize,
        layer: &Layer,
        g: &EncodedGraph,
        ws: &mut Workspace,
    ) {
        let (n, k) = (g.classes.len(), self.k);
        let (dout, cols) = (layer.dout, (k + 2) * layer.dout);
        let y = &mut ws.y[..n * cols];
        if l == 0 {
            for (i, &c) in g.classes.iter().enumerate() {
                y[i * cols..(i + 1) * cols]
                    .copy_from_slice(&self.table[c as usize * cols..(c as usize + 1) * cols]);
            }
        } else {
            y.fill(0.0);
            let x = Mat::dense(&ws.x[..n * layer.din], layer.din);
            simd::gemm_acc::<S>(x, Mat::dense(&layer.w, cols), y);
        }
        let h = &mut ws.h[..n * dout];
        for i in 0..n {
            let out = &mut h[i * dout..(i + 1) * dout];
            let init = if self.aggregation == Aggregation::Max {
                f32::NEG_INFINITY
            } else {
                0.0
            };
            out.fill(init);
            let mut attr = [0f32; 5];
            for j in 0..n {
                if i == j {
                    continue;
                }
                let d = [
                    g.pos[j][0] - g.pos[i][0],
                    g.pos[j][1] - g.pos[i][1],
                    g.pos[j][2] - g.pos[i][2],
                ];
                attr[..3].copy_from_slice(&d);
                if self.edge_distance {
                    attr[3] = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
                }
                attr[k] = 1.0;
                let yj = &y[j * cols..(j + 1) * cols];
                match self.aggregation {
                    Aggregation::Max => {
                        for o in 0..dout {
                            let mut m = 0.0;
                            for (kk, a) in attr[..=k].iter().enumerate() {
                                m += a * yj[kk * dout + o];
                            }
                            out[o] = out[o].max(m);
                        }
                    }
                    _ => {
                        for (kk, a) in attr[..=k].iter().enumerate() {
                            for (acc, v) in out.iter_mut().zip(&yj[kk * dout..(kk + 1) * dout]) {
                                *acc += a * v;
                            }
                        }
                    }
                }
            }
            if n == 1 {
                out.fill(0.0);
            } else if self.aggregation == Aggregation::Mean {
                let s = 1.0 / (n - 1) as f32;
                out.iter_mut().for_each(|v| *v *= s);
            }
            let root = &y[i * cols + (k + 1) * dout..(i + 1) * cols];
            for o in 0..dout {
                out[o] = (out[o] + root[o] + layer.bias[o]).max(0.0);
            }
        }
        ws.x[..n * dout].copy_from_slice(h);
    }

    /// Layer 1 from per-graph sums of its table rows (mean or sum
    /// aggregation, L_ji = p_j − p_i). With Y_j = [Y_j1 … Y_j3 | Y_jB |
    /// Y_jroot] the table row of node j's class (its input times A_1 … A_3, B,
    /// W_root), the messages node i receives sum to
    ///
    /// ```text
    /// U − Y_iB − Σ_k q_ik·S_k,   U = Σ_j (Σ_k q_jk·Y_jk + Y_jB),   S_k = Σ_j Y_jk
    /// ```
    ///
    /// (the j = i term's edge part is zero), which costs 12n multiply-adds
    /// per output column where the messages cost 4n(n − 1): linear in the
    /// nodes, and fewer from five nodes on. q are the positions relative to
    /// their mean, as in [`HostEcc::layer_by_sums`].
    #[inline(always)]
    fn first_layer_by_sums(&self, layer: &Layer, g: &EncodedGraph, ws: &mut Workspace) {
        let (n, d) = (g.classes.len(), layer.dout);
        let cols = 5 * d; // Y_1, Y_2, Y_3, Y_B, Y_root
        let rel = centred(&g.pos);
        let row = |i: usize| &self.table[g.classes[i] as usize * cols..][..cols];
        let (u, s_k) = ws.projected[..4 * d].split_at_mut(d);
        u.fill(0.0);
        s_k.fill(0.0);
        for j in 0..n {
            let (q, y) = (rel(j), row(j));
            for (a, sum) in s_k.chunks_exact_mut(d).enumerate() {
                for ((u, sum), &v) in u.iter_mut().zip(sum).zip(&y[a * d..(a + 1) * d]) {
                    *u += q[a] * v;
                    *sum += v;
                }
            }
            for (u, &v) in u.iter_mut().zip(&y[3 * d..4 * d]) {
                *u += v;
            }
        }
        let scale = sum_scale(self.aggregation, n);
        let (s1, rest) = s_k.split_at(d);
        let (s2, s3) = rest.split_at(d);
        for (i, out) in ws.x[..n * d].chunks_exact_mut(d).enumerate() {
            let (q, y) = (rel(i), row(i));
            let (b, root) = y[3 * d..].split_at(d);
            for o in 0..d {
                let m = u[o] - b[o] - q[0] * s1[o] - q[1] * s2[o] - q[2] * s3[o];
                out[o] = (scale * m + root[o] + layer.bias[o]).max(0.0);
            }
        }
    }

    /// The readout of the last layer's node vectors into `ws.a`.
    #[inline(always)]
    fn pool(&self, ws: &mut Workspace, n: usize) {
        let d = self.layers.last().map_or(0, |l| l.dout);
        let pooled = &mut ws.a[..d];
        match self.readout {
            Readout::Max => {
                pooled.fill(f32::NEG_INFINITY);
                for i in 0..n {
                    for (p, v) in pooled.iter_mut().zip(&ws.x[i * d..(i + 1) * d]) {
                        *p = p.max(*v);
                    }
                }
            }
            Readout::Mean => {
                pooled.fill(0.0);
                for i in 0..n {
                    for (p, v) in pooled.iter_mut().zip(&ws.x[i * d..(i + 1) * d]) {
                        *p += v / n as f32;
                    }
                }
            }
        }
    }

    /// The fully connected head from `ws.a`, ReLU between its layers.
    #[inline(always)]
    fn head<S: Simd>(&self, ws: &mut Workspace, logits: &mut [f32]) {
        let (mut cur, mut next) = (&mut ws.a, &mut ws.b);
        for (i, dense) in self.head.iter().enumerate() {
            let out = &mut next[..dense.dout];
            out.copy_from_slice(&dense.bias);
            let x = Mat::dense(&cur[..dense.din], dense.din);
            simd::gemm_acc::<S>(x, Mat::dense(&dense.w, dense.dout), out);
            if i + 1 < self.head.len() {
                out.iter_mut().for_each(|v| *v = v.max(0.0));
            }
            std::mem::swap(&mut cur, &mut next);
        }
        logits.copy_from_slice(&cur[..logits.len()]);
    }

    /// One layer from per-graph sums instead of per-edge messages (mean or sum
    /// aggregation, L_ji = p_j − p_i). With Θ(L)·x = Σ_k L_k·A_k·x + B·x, the
    /// messages node i receives sum to
    ///
    /// ```text
    /// Σ_k (P_k − p_ik·X)·A_k + (X − x_i)·B,   P_k = Σ_j p_jk·x_j,   X = Σ_j x_j
    /// ```
    ///
    /// (the j = i terms cancel), so the A_k meet 2K vectors per graph instead of
    /// every node's input; with x_i·B folded into the root weight (W_root − s·B
    /// per graph size) that is (2K + 1 + n)·in·out multiply-adds
    /// where messages cost (K + 2)·n·in·out: half at the seed's 5 nodes. Positions
    /// are taken relative to their mean, which keeps P_k and p_ik·X small and
    /// their difference accurate; `tests` hold the result to the tensor path.
    #[inline(always)]
    fn layer_by_sums<S: Simd>(
        &self,
        layer: &Layer,
        pos: &[[f32; 3]],
        ws: &mut Workspace,
        n: usize,
    ) {
        let (din, dout) = (layer.din, layer.dout);
        let cols = 5 * dout; // A_1, A_2, A_3, B, W_root
        let rel = centred(pos);
        // P_1, P_2, P_3, X side by side: the row that meets the stacked
        // A_1, A_2, A_3, B.
        let sums = &mut ws.sums[..4 * din];
        sums.fill(0.0);
        for j in 0..n {
            let q = rel(j);
            let xj = &ws.x[j * din..(j + 1) * din];
            let (p, x) = sums.split_at_mut(3 * din);
            for (a, part) in p.chunks_exact_mut(din).enumerate() {
                for (s, &v) in part.iter_mut().zip(xj) {
                    *s += q[a] * v;
                }
            }
            for (s, &v) in x.iter_mut().zip(xj) {
                *s += v;
            }
        }
        // G = Σ_k P_k·A_k + X·B, and H_k = X·A_k.
        let projected = &mut ws.projected[..4 * dout];
        let (g, h) = projected.split_at_mut(dout);
        sums_products::<S>(&layer.quad, &layer.w, (din, dout), sums, g, h);
        let scale = sum_scale(self.aggregation, n);
        // Per node: x_i·(W_root − s·B), the fold precomputed for this graph
        // size or made now (din·dout multiply-adds, against n·din·dout for
        // the product it saves).
        let folded: &[f32] = match layer.folded.get(n).filter(|m| !m.is_empty()) {
            Some(m) => m,
            None => {
                let fold = &mut ws.fold[..din * dout];
                for (c, row) in fold.chunks_exact_mut(dout).enumerate() {
                    let w = &layer.w[c * cols + 3 * dout..][..2 * dout];
                    let (b, root) = w.split_at(dout);
                    for (f, (b, r)) in row.iter_mut().zip(b.iter().zip(root)) {
                        *f = r - scale * b;
                    }
                }
                fold
            }
        };
        let own = &mut ws.y[..n * dout];
        own.fill(0.0);
        let x = Mat::dense(&ws.x[..n * din], din);
        simd::gemm_acc::<S>(x, Mat::dense(folded, dout), own);
        // Node i's output is relu(s·G + bias − Σ_k q_ik·s·H_k + own_i): the
        // per-graph parts scaled once, then one pass per node.
        for (g, b) in g.iter_mut().zip(&layer.bias) {
            *g = scale * *g + b;
        }
        h.iter_mut().for_each(|v| *v *= scale);
        let (h1, rest) = h.split_at(dout);
        let (h2, h3) = rest.split_at(dout);
        for (i, (out, mine)) in ws.h[..n * dout]
            .chunks_exact_mut(dout)
            .zip(own.chunks_exact(dout))
            .enumerate()
        {
            let q = rel(i);
            for (o, (out, m)) in out.iter_mut().zip(mine).enumerate() {
                *out = (g[o] - q[0] * h1[o] - q[1] * h2[o] - q[2] * h3[o] + m).max(0.0);
            }
        }
        ws.x[..n * dout].copy_from_slice(&ws.h[..n * dout]);
    }

    /// Class probabilities of one graph (softmax of the logits).
    pub fn probabilities(&self, g: &EncodedGraph, ws: &mut Workspace, out: &mut [f32]) {
        self.logits(g, ws, out);
        let m = out.iter().copied().fold(f32::NEG_INFINITY, f32::max);
        let mut z = 0.0;
        for v in out.iter_mut() {
            *v = (*v - m).exp();
            z += *v;
        }
        out.iter_mut().for_each(|v| *v /= z);
    }
}

/// Whether the messages a node receives are linear in the edge attribute and
/// summed: mean or sum aggregation over the relative position alone (what
/// [`HostEcc::layer_by_sums`] needs).
fn linear_messages(edge_distance: bool, aggregation: Aggregation) -> bool {
    !edge_distance && aggregation != Aggregation::Max
}

/// Node i's position relative to the mean of the graph's: the sums paths take
/// positions so, which keeps Σ_j q_j·x_j and q_i·Σ_j x_j small and their
/// difference accurate for a scene far from the origin.
fn centred(pos: &[[f32; 3]]) -> impl Fn(usize) -> [f32; 3] + '_ {
    let n = pos.len() as f32;
    let mut c = [0f32; 3];
    for p in pos {
        for a in 0..3 {
            c[a] += p[a] / n;
        }
    }
    move |i| std::array::from_fn(|a| pos[i][a] - c[a])
}

/// The factor on a node's summed messages: 1/(n − 1) for mean aggregation
/// over the other n − 1 nodes, 1 for sum.
fn sum_scale(aggregation: Aggregation, n: usize) -> f32 {
    if aggregation == Aggregation::Mean {
        1.0 / (n - 1) as f32
    } else {
        1.0
    }
}

/// A_1 … A_3 and B of a layer laid out for [`sums_products`]: for each block
/// of output columns (two SIMD vectors wide, then one), for each input c, the
/// block's slices of A_1, A_2, A_3, B side by side. A block's pass then reads
/// one sequential stream, where W's rows would give four streams 2.5 KB apart
/// (the seed's last layer), each using half of every cache line it pulls.
struct Quad {
    /// The SIMD width the blocks were cut for.
    lanes: usize,
    /// Blocks of 2·lanes columns from column 0, then at most one of `lanes`.
    wide: usize,
    data: Vec<f32>,
}

impl Quad {
    fn new(w: &[f32], din: usize, dout: usize, lanes: usize, linear: bool) -> Self {
        let (wide, narrow) = if linear {
            (dout / (2 * lanes), dout % (2 * lanes) / lanes)
        } else {
            (0, 0)
        };
        let widths = std::iter::repeat_n(2 * lanes, wide).chain(std::iter::repeat_n(lanes, narrow));
        let mut data = Vec::with_capacity((2 * wide + narrow) * lanes * din * 4);
        let mut col = 0;
        for width in widths {
            for c in 0..din {
                for kk in 0..4 {
                    let at = c * 5 * dout + kk * dout + col;
                    data.extend_from_slice(&w[at..at + width]);
                }
            }
            col += width;
        }
        Self { lanes, wide, data }
    }
}

/// G = Σ_k P_k·A_k + X·B and H_k = X·A_k (k = 1..3) for
/// [`HostEcc::layer_by_sums`], from `sums` = [P_1 | P_2 | P_3 | X] into `g`
/// (dout) and `h` (3·dout); the columns past `quad`'s blocks from the layer's
/// W = [A_1 | A_2 | A_3 | B | W_root] rows.
///
/// One pass over A_1 … A_3 and B serves both (as the scalar loop before it
/// did). These are matrix-vector products, so each weight is used once per
/// graph and the time is the weights' trip from L2 (128 KB in the seed's last
/// layer): hence [`Quad`]'s sequential layout.
#[inline(always)]
fn sums_products<S: Simd>(
    quad: &Quad,
    w: &[f32],
    (din, dout): (usize, usize),
    sums: &[f32],
    g: &mut [f32],
    h: &mut [f32],
) {
    let l = simd::lanes::<S>();
    let mut col = 0;
    if quad.lanes == l {
        let (wide, narrow) = quad.data.split_at(quad.wide * 2 * l * din * 4);
        for pack in wide.chunks_exact(2 * l * din * 4) {
            quad_block::<S, 2>(pack, din, sums, (g, h), dout, col);
            col += 2 * l;
        }
        for pack in narrow.chunks_exact(l * din * 4) {
            quad_block::<S, 1>(pack, din, sums, (g, h), dout, col);
            col += l;
        }
    }
    let (p, x) = sums.split_at(3 * din);
    for o in col..dout {
        let mut acc = [0f32; 4];
        for c in 0..din {
            let row = &w[c * 5 * dout..];
            acc[0] +=
                p[c] * row[o] + p[din + c] * row[dout + o] + p[2 * din + c] * row[2 * dout + o];
            acc[0] += x[c] * row[3 * dout + o];
            for k in 0..3 {
                acc[1 + k] += x[c] * row[k * dout + o];
            }
        }
        g[o] = acc[0];
        for k in 0..3 {
            h[k * dout + o] = acc[1 + k];
        }
    }
}

/// One block of `V` vectors of columns from `col` for [`sums_products`]. Each
/// broadcast of P_k[c] and X[c] serves all `V` vectors, and G's four terms
/// go to two accumulators: with `V` = 2 that is ten FMA chains, as many as
/// AVX2's sixteen registers hold beside the broadcasts.
#[inline(always)]
#[allow(clippy::needless_range_loop)] // `v` indexes five accumulator rows at once
fn quad_block<S: Simd, const V: usize>(
    pack: &[f32],
    din: usize,
    sums: &[f32],
    (g, h): (&mut [f32], &mut [f32]),
    dout: usize,
    col: usize,
) {
    let l = simd::lanes::<S>();
    let pw = V * l;
    let (p, x) = sums.split_at(3 * din);
    let mut acc = [[0f32.splat::<S>(); V]; 5];
    for (c, row) in pack.chunks_exact(4 * pw).enumerate() {
        let p1 = p[c].splat::<S>();
        let p2 = p[din + c].splat::<S>();
        let p3 = p[2 * din + c].splat::<S>();
        let xc = x[c].splat::<S>();
        for v in 0..V {
            let a1 = simd::load::<S>(&row[v * l..]);
            let a2 = simd::load::<S>(&row[pw + v * l..]);
            let a3 = simd::load::<S>(&row[2 * pw + v * l..]);
            let b = simd::load::<S>(&row[3 * pw + v * l..]);
            acc[0][v] = p2.mul_add(a2, p1.mul_add(a1, acc[0][v]));
            acc[1][v] = xc.mul_add(b, p3.mul_add(a3, acc[1][v]));
            acc[2][v] = xc.mul_add(a1, acc[2][v]);
            acc[3][v] = xc.mul_add(a2, acc[3][v]);
            acc[4][v] = xc.mul_add(a3, acc[4][v]);
        }
    }
    for v in 0..V {
        let o = col + v * l;
        simd::store::<S>(acc[0][v] + acc[1][v], &mut g[o..]);
        for k in 0..3 {
            simd::store::<S>(acc[2 + k][v], &mut h[k * dout + o..]);
        }
    }
}

/// One graph's forward pass as a [`WithSimd`] operation.
struct Forward<'a> {
    host: &'a HostEcc,
    g: &'a EncodedGraph,
    ws: &'a mut Workspace,
    logits: &'a mut [f32],
}

impl WithSimd for Forward<'_> {
    type Output = ();
    #[inline(always)]
    fn with_simd<S: Simd>(self) {
        self.host.logits_at::<S>(self.g, self.ws, self.logits)
    }
}

/// One layer's weights laid out for the loops: [din, (K+2)·dout] rows of
/// A_1 … A_K | B | W_root (from the edge network's weight and bias and the
/// root weight), and W_root − s·B per graph size for
/// [`HostEcc::layer_by_sums`].
fn laid_out(
    [ew, eb, root]: [&[f32]; 3],
    (din, dout, k): (usize, usize, usize),
    edge_distance: bool,
    aggregation: Aggregation,
) -> (Vec<f32>, Vec<Vec<f32>>) {
    let cols = (k + 2) * dout;
    let mut w = vec![0f32; din * cols];
    for c in 0..din {
        for o in 0..dout {
            for kk in 0..k {
                w[c * cols + kk * dout + o] = ew[kk * din * dout + c * dout + o];
            }
            w[c * cols + k * dout + o] = eb[c * dout + o];
            w[c * cols + (k + 1) * dout + o] = root[c * dout + o];
        }
    }
    let linear = linear_messages(edge_distance, aggregation);
    let folded = (0..=FOLDED_MAX)
        .map(|n| {
            if n < 3 || !linear {
                return Vec::new();
            }
            let scale = sum_scale(aggregation, n);
            let mut m = vec![0f32; din * dout];
            for c in 0..din {
                for o in 0..dout {
                    m[c * dout + o] =
                        w[c * cols + (k + 1) * dout + o] - scale * w[c * cols + k * dout + o];
                }
            }
            m
        })
        .collect();
    (w, folded)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::checkpoint::weights;
    use crate::models::ecc::config::EccConfig;
    use crate::models::ecc::network::EccNet;
    use crate::models::scene::encoding::Batch;
    use burn::tensor::Device;

    #[test]
    fn equals_the_tensor_path() {
        let gs = crate::synth::homecare(10, 4);
        let objects = crate::data::Vocabulary::from_names(
            gs.iter()
                .flat_map(|g| g.nodes.iter().map(|n| n.object.as_str())),
        );
        let labels = crate::data::Vocabulary::from_names(["eating", "reading", "working"]);
        let enc = crate::models::scene::encoding::Encoder {
            objects: &objects,
            labels: &labels,
            min_nodes: 1,
            max_nodes: 64,
            max_position: f32::INFINITY,
            unknown_object: None,
        };
        let mut encoded: Vec<EncodedGraph> = gs
            .iter()
            .map(|g| enc.encode(g, std::path::Path::new("x")).unwrap())
            .collect();
        // One graph above FOLDED_MAX nodes, far from the origin (the sums path
        // centres positions; its fold is made per call).
        let n = FOLDED_MAX + 4;
        encoded.push(EncodedGraph {
            classes: (0..n).map(|i| (i % objects.len()) as u32).collect(),
            pos: (0..n)
                .map(|i| [40.0 + 0.3 * i as f32, -25.0 + 0.1 * (i * i % 7) as f32, 1.5])
                .collect(),
            label: Some(0),
        });
        for (aggregation, readout, dist) in [
            (Aggregation::Mean, Readout::Max, false),
            (Aggregation::Sum, Readout::Mean, false),
            (Aggregation::Sum, Readout::Mean, true),
            (Aggregation::Max, Readout::Max, true),
        ] {
            let arch = EccArchitecture {
                vocabulary_size: objects.len(),
                classes: 3,
                edge_dim: edge_dim(dist),
                ecc: EccConfig {
                    embedding_dim: 20,
                    // Layers 2 and 3 (the sums path) cover whole blocks of two
                    // vectors, one vector and single columns on AVX2 (44 =
                    // 2·16 + 8 + 4, 12 = 8 + 4); other levels cut them otherwise.
                    widths: vec![8, 44, 12],
                    fc: vec![10],
                    aggregation,
                    readout,
                    ..EccConfig::default()
                },
            };
            let device = Device::flex();
            let net = EccNet::init(&arch, 9, &device);
            let host = HostEcc::new(&arch, dist, &weights::collect(&net))
                .unwrap()
                .unwrap();
            let mut ws = host.workspace(64);
            let refs: Vec<&EncodedGraph> = encoded.iter().collect();
            let expected = net
                .forward(&Batch::new(&refs, dist, &device))
                .into_data()
                .try_to_vec::<f32>()
                .unwrap();
            let mut got = vec![0f32; 3];
            for (i, g) in encoded.iter().enumerate() {
                host.logits(g, &mut ws, &mut got);
                for c in 0..3 {
                    let e = expected[i * 3 + c];
                    assert!(
                        (got[c] - e).abs() <= 1e-4 * (1.0 + e.abs()),
                        "{aggregation:?} graph {i}: {got:?} vs {:?}",
                        &expected[i * 3..i * 3 + 3]
                    );
                }
            }
        }
    }
}
