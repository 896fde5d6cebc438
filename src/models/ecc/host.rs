//! Inference on the host without a tensor runtime, for a robot that answers one
//! graph at a time: the ECC network with a one-Linear edge network, evaluated in
//! plain loops over buffers allocated once ([`Workspace`]), so a call allocates
//! nothing and pays no per-operation dispatch.
//!
//! Same factorisation as the tensor path (`model.rs`): every node computes
//! x·[A_1 … A_K | B | W_root] once (layer 1: a lookup in the precomputed
//! embedding·W table), and each edge only mixes K+1 vectors of size `out`.
//! `tests` hold it equal to the burn forward pass.

use anyhow::{Result, bail};

use crate::checkpoint::weights::NamedTensor;
use crate::config::{Aggregation, Readout};
use crate::models::ecc::encoding::{EncodedGraph, edge_dim};
use crate::models::ecc::network::EccArchitecture;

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
}

/// The largest graph whose W_root − s·B is precomputed (the seed's have 2-9
/// nodes); larger ones take x·B and x·W_root separately.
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
            layers.push(Layer {
                din,
                dout,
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
        let mut table = vec![0f32; vocab * cols];
        for v in 0..vocab {
            matvec_acc(
                &emb.values[v * first.din..(v + 1) * first.din],
                &first.w,
                cols,
                &mut table[v * cols..(v + 1) * cols],
            );
        }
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
        }
    }

    pub fn classes(&self) -> usize {
        self.head.last().map_or(0, |d| d.dout)
    }

    /// Class logits of one graph into `logits` (length [`HostEcc::classes`]).
    pub fn logits(&self, g: &EncodedGraph, ws: &mut Workspace, logits: &mut [f32]) {
        let n = g.classes.len();
        for (l, layer) in self.layers.iter().enumerate() {
            // Layer 1 is a table lookup either way; from three nodes on, sums
            // per graph cost fewer multiply-adds than messages per node.
            if l > 0 && n >= 3 && linear_messages(self.edge_distance, self.aggregation) {
                self.layer_by_sums(layer, &g.pos, ws, n);
            } else {
                self.layer_by_messages(l, layer, g, ws);
            }
        }
        self.pool(ws, n);
        self.head(ws, logits);
    }

    /// One layer from each node's messages: x·[A_1 … A_K | B | W_root] per
    /// node (layer 1: the table row of its class), mixed per edge by its
    /// attributes, aggregated, plus the root term and bias, ReLU.
    fn layer_by_messages(&self, l: usize, layer: &Layer, g: &EncodedGraph, ws: &mut Workspace) {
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
            matmul_acc(&ws.x[..n * layer.din], layer.din, &layer.w, cols, y);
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

    /// The readout of the last layer's node vectors into `ws.a`.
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
    fn head(&self, ws: &mut Workspace, logits: &mut [f32]) {
        let (mut cur, mut next) = (&mut ws.a, &mut ws.b);
        for (i, dense) in self.head.iter().enumerate() {
            let out = &mut next[..dense.dout];
            out.copy_from_slice(&dense.bias);
            matvec_acc(&cur[..dense.din], &dense.w, dense.dout, out);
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
    /// every node's input; with x_i·B folded into the root weight (W_root − s·B,
    /// precomputed per graph size) that is (2K + 1 + n)·in·out multiply-adds
    /// where messages cost (K + 2)·n·in·out: half at the seed's 5 nodes. Positions
    /// are taken relative to their mean, which keeps P_k and p_ik·X small and
    /// their difference accurate; `tests` hold the result to the tensor path.
    fn layer_by_sums(&self, layer: &Layer, pos: &[[f32; 3]], ws: &mut Workspace, n: usize) {
        let (din, dout) = (layer.din, layer.dout);
        let cols = 5 * dout; // A_1, A_2, A_3, B, W_root
        let mut centre = [0f32; 3];
        for p in pos {
            for a in 0..3 {
                centre[a] += p[a] / n as f32;
            }
        }
        let rel = |i: usize| {
            [
                pos[i][0] - centre[0],
                pos[i][1] - centre[1],
                pos[i][2] - centre[2],
            ]
        };
        // P_1, P_2, P_3, X.
        let sums = &mut ws.sums[..4 * din];
        sums.fill(0.0);
        for j in 0..n {
            let q = rel(j);
            let xj = &ws.x[j * din..(j + 1) * din];
            for (c, &v) in xj.iter().enumerate() {
                sums[c] += q[0] * v;
                sums[din + c] += q[1] * v;
                sums[2 * din + c] += q[2] * v;
                sums[3 * din + c] += v;
            }
        }
        // G = Σ_k P_k·A_k + X·B, and H_k = X·A_k.
        let projected = &mut ws.projected[..4 * dout];
        projected.fill(0.0);
        let (g, h) = projected.split_at_mut(dout);
        for c in 0..din {
            let row = &w_row(&layer.w, c, cols);
            let (p1, p2, p3, x) = (sums[c], sums[din + c], sums[2 * din + c], sums[3 * din + c]);
            for o in 0..dout {
                g[o] += p1 * row[o]
                    + p2 * row[dout + o]
                    + p3 * row[2 * dout + o]
                    + x * row[3 * dout + o];
                h[o] += x * row[o];
                h[dout + o] += x * row[dout + o];
                h[2 * dout + o] += x * row[2 * dout + o];
            }
        }
        let scale = sum_scale(self.aggregation, n);
        // Per node: x_i·(W_root − s·B) in one pass where it is precomputed,
        // else x_i·B and x_i·W_root.
        let folded = layer.folded.get(n).filter(|m| !m.is_empty());
        let width = if folded.is_some() { dout } else { 2 * dout };
        let own = &mut ws.y[..n * width];
        own.fill(0.0);
        match folded {
            Some(m) => matmul_acc(&ws.x[..n * din], din, m, dout, own),
            None => {
                for i in 0..n {
                    let out = &mut own[i * width..(i + 1) * width];
                    for (c, &v) in ws.x[i * din..(i + 1) * din].iter().enumerate() {
                        if v == 0.0 {
                            continue; // after ReLU many inputs are zero
                        }
                        let row = &w_row(&layer.w, c, cols)[3 * dout..];
                        for (acc, wv) in out.iter_mut().zip(row) {
                            *acc += v * wv;
                        }
                    }
                }
            }
        }
        for i in 0..n {
            let q = rel(i);
            let mine = &own[i * width..(i + 1) * width];
            let out = &mut ws.h[i * dout..(i + 1) * dout];
            for o in 0..dout {
                let shared = g[o] - q[0] * h[o] - q[1] * h[dout + o] - q[2] * h[2 * dout + o];
                let own_part = if folded.is_some() {
                    mine[o]
                } else {
                    mine[dout + o] - scale * mine[o]
                };
                out[o] = (shared * scale + own_part + layer.bias[o]).max(0.0);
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

/// The factor on a node's summed messages: 1/(n − 1) for mean aggregation
/// over the other n − 1 nodes, 1 for sum.
fn sum_scale(aggregation: Aggregation, n: usize) -> f32 {
    if aggregation == Aggregation::Mean {
        1.0 / (n - 1) as f32
    } else {
        1.0
    }
}

/// Row `c` of a row-major matrix of `cols` columns.
fn w_row(w: &[f32], c: usize, cols: usize) -> &[f32] {
    &w[c * cols..(c + 1) * cols]
}

/// y += x · W for the rows of x (one per node, `din` wide) at once, W row-major
/// with `cols` columns. Each row of W is read once for all nodes and stays in
/// L1 while their outputs take it in; a matvec per node would stream all of W
/// (160 KB in the seed's last layer) through the cache once per node. Every
/// output sums over the inputs in the same order as [`matvec_acc`].
fn matmul_acc(x: &[f32], din: usize, w: &[f32], cols: usize, y: &mut [f32]) {
    let n = x.len() / din;
    for c in 0..din {
        let row = &w[c * cols..(c + 1) * cols];
        for i in 0..n {
            let xc = x[i * din + c];
            if xc == 0.0 {
                continue; // after ReLU many inputs are zero
            }
            for (o, wv) in y[i * cols..(i + 1) * cols].iter_mut().zip(row) {
                *o += xc * wv;
            }
        }
    }
}

/// out += x · W for a row-major W of `cols` columns (the inner loop runs along a
/// row, so it vectorises).
fn matvec_acc(x: &[f32], w: &[f32], cols: usize, out: &mut [f32]) {
    for (c, &xc) in x.iter().enumerate() {
        if xc == 0.0 {
            continue; // after ReLU many inputs are zero
        }
        for (o, wv) in out.iter_mut().zip(&w[c * cols..(c + 1) * cols]) {
            *o += xc * wv;
        }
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
    let folded = (0..=FOLDED_MAX)
        .map(|n| {
            if n < 3 || !linear_messages(edge_distance, aggregation) {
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
    use crate::config::EccConfig;
    use crate::models::ecc::encoding::Batch;
    use crate::models::ecc::network::EccNet;
    use burn::tensor::Device;

    #[test]
    fn equals_the_tensor_path() {
        let gs = crate::synth::homecare(10, 4);
        let objects = crate::data::Vocabulary::from_names(
            gs.iter()
                .flat_map(|g| g.nodes.iter().map(|n| n.object.as_str())),
        );
        let labels = crate::data::Vocabulary::from_names(["eating", "reading", "working"]);
        let enc = crate::models::ecc::encoding::Encoder {
            objects: &objects,
            labels: &labels,
            min_nodes: 1,
            max_nodes: 64,
            unknown_object: None,
        };
        let mut encoded: Vec<EncodedGraph> = gs
            .iter()
            .map(|g| enc.encode(g, std::path::Path::new("x")).unwrap())
            .collect();
        // One graph above FOLDED_MAX nodes, far from the origin (the sums path
        // centres positions; the unfolded branch serves it).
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
                    widths: vec![8, 16, 12],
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
