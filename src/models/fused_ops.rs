//! What the models' fused CPU passes (`ecc::fused`, `gcn_gru::fused`) share:
//! a network's tensors read by name, matrix helpers over ndarray (whose
//! products are matrixmultiply's GEMMs, SIMD picked at run time), and the
//! classifier head with its cross-entropy, forward and backward.
//!
//! The head is x → … → ReLU(x·W_i + b_i) → … → x·W_last + b_last (burn's
//! `Linear` keeps W as [din, dout]), and the loss PyTorch's weighted mean
//! cross-entropy Σ_g w_y(g)·(−ln softmax(a_g)_y(g)) / Σ_g w_y(g), whose
//! gradient at the logits is w_g·(softmax(a_g) − onehot(y_g)) for each row's
//! share w_g of the loss.

use std::collections::HashMap;

use ndarray::linalg::general_mat_mul;
use ndarray::{Array2, ArrayView2, ArrayViewMut2, Axis, Slice};

use crate::checkpoint::weights::NamedTensor;
use crate::models::simd::{self, Mat};

/// A network's tensors by parameter path (`weights::collect`'s names).
pub(crate) struct Tensors<'a>(HashMap<&'a str, &'a NamedTensor>);

impl<'a> Tensors<'a> {
    pub(crate) fn new(tensors: &'a [NamedTensor]) -> Self {
        Self(tensors.iter().map(|t| (t.name.as_str(), t)).collect())
    }

    /// The tensor `name` as a [rows, cols] matrix, or why it is not one.
    pub(crate) fn matrix(
        &self,
        name: &str,
        rows: usize,
        cols: usize,
    ) -> anyhow::Result<Array2<f32>> {
        let t = self
            .0
            .get(name)
            .ok_or_else(|| anyhow::anyhow!("tensor {name:?} missing"))?;
        Array2::from_shape_vec((rows, cols), t.values.clone()).map_err(|_| {
            anyhow::anyhow!(
                "tensor {name:?} is {:?}, expected [{rows}, {cols}]",
                t.shape
            )
        })
    }

    /// The tensor `name` as a vector of `len` values.
    pub(crate) fn vector(&self, name: &str, len: usize) -> anyhow::Result<Vec<f32>> {
        Ok(self.matrix(name, 1, len)?.into_raw_vec_and_offset().0)
    }

    /// The first dimension of `name` (0 when it is missing).
    pub(crate) fn rows_of(&self, name: &str) -> usize {
        self.0
            .get(name)
            .and_then(|t| t.shape.first().copied())
            .unwrap_or(0)
    }
}

// ndarray's `s!` macro expands to code that allows `unsafe`, which hoi forbids:
// slices go through `slice_axis` instead.
pub(crate) fn rows(a: &Array2<f32>, r: impl Into<Slice>) -> ArrayView2<'_, f32> {
    a.slice_axis(Axis(0), r.into())
}

pub(crate) fn rows_mut(a: &mut Array2<f32>, r: impl Into<Slice>) -> ArrayViewMut2<'_, f32> {
    a.slice_axis_mut(Axis(0), r.into())
}

pub(crate) fn cols(a: &Array2<f32>, c: impl Into<Slice>) -> ArrayView2<'_, f32> {
    a.slice_axis(Axis(1), c.into())
}

pub(crate) fn cols_mut(a: &mut Array2<f32>, c: impl Into<Slice>) -> ArrayViewMut2<'_, f32> {
    a.slice_axis_mut(Axis(1), c.into())
}

/// Products of at most this many rows skip matrixmultiply and its packing,
/// which copies all of b for every call: with a few rows (a tracker frame's
/// windows, a small size bucket) the copy cost as much as the product, a
/// quarter of `hoi infer`'s time on GCN-GRU frames in the profile.
/// `simd::gemm` reads b in place, its rows in register tiles.
const UNPACKED_ROWS: usize = 16;

/// c ← α·a·b + β·c.
pub(crate) fn mm(
    alpha: f32,
    a: ArrayView2<f32>,
    b: ArrayView2<f32>,
    beta: f32,
    mut c: ArrayViewMut2<f32>,
) {
    if a.nrows() <= UNPACKED_ROWS && alpha == 1.0 && (beta == 0.0 || beta == 1.0) {
        // Only where all three are dense row-major (views of whole rows).
        if let (Some(ad), Some(bd), Some(cd)) = (a.as_slice(), b.as_slice(), c.as_slice_mut()) {
            if beta == 0.0 {
                cd.fill(0.0);
            }
            let mat = |data, (rows, cols)| Mat {
                data,
                rows,
                cols,
                stride: cols,
            };
            simd::gemm(mat(ad, a.dim()), mat(bd, b.dim()), cd);
            return;
        }
    }
    general_mat_mul(alpha, &a, &b, beta, &mut c);
}

pub(crate) fn add(a: &mut [f32], b: &[f32]) {
    for (x, y) in a.iter_mut().zip(b) {
        *x += y;
    }
}

/// dz = dh where h > 0 (the ReLU's gradient, from its output), in place.
///
/// A select, not a branch: about half the activations are zero, in no
/// pattern, so a branch per value was mispredicted about half the time (a
/// tenth of a training step in the profile); the select is a vector blend.
pub(crate) fn relu_back(dh: &mut Array2<f32>, h: &Array2<f32>) {
    ndarray::Zip::from(dh)
        .and(h)
        .for_each(|d, &v| *d = if v > 0.0 { *d } else { 0.0 });
}

/// [rows, bias.len()] with `bias` in every row.
pub(crate) fn broadcast(bias: &[f32], rows: usize) -> Array2<f32> {
    let mut a = Array2::zeros((rows, bias.len()));
    for mut row in a.rows_mut() {
        row.assign(&ndarray::ArrayView1::from(bias));
    }
    a
}

/// A `Linear`'s gradients: (dW, db).
pub(crate) type LinearGrads = (Array2<f32>, Vec<f32>);

/// One `Linear` of a head.
pub(crate) struct Dense {
    /// [din, dout].
    pub w: Array2<f32>,
    pub bias: Vec<f32>,
}

/// The head `prefix.0`, `prefix.1`, … from `din` through `widths`.
pub(crate) fn load_head(
    t: &Tensors,
    prefix: &str,
    mut din: usize,
    widths: impl IntoIterator<Item = usize>,
) -> anyhow::Result<Vec<Dense>> {
    let mut head = Vec::new();
    for (i, dout) in widths.into_iter().enumerate() {
        head.push(Dense {
            w: t.matrix(&format!("{prefix}.{i}.weight"), din, dout)?,
            bias: t.vector(&format!("{prefix}.{i}.bias"), dout)?,
        });
        din = dout;
    }
    Ok(head)
}

/// The head's inputs (`x`, then each hidden layer's output) and the logits.
pub(crate) fn head_forward(head: &[Dense], x: Array2<f32>) -> (Vec<Array2<f32>>, Array2<f32>) {
    let mut xs = vec![x];
    for (i, d) in head.iter().enumerate() {
        let x = xs.last().expect("head input");
        let mut a = broadcast(&d.bias, x.nrows());
        mm(1.0, x.view(), d.w.view(), 1.0, a.view_mut());
        if i + 1 < head.len() {
            a.mapv_inplace(|v| v.max(0.0));
        }
        xs.push(a);
    }
    let logits = xs.pop().expect("logits");
    (xs, logits)
}

/// The loss of `logits` against `labels` with row r's share `weights[r]`,
/// and its gradient at the logits.
pub(crate) fn cross_entropy(
    logits: &Array2<f32>,
    labels: &[usize],
    weights: &[f32],
) -> (f64, Array2<f32>) {
    let mut loss = 0f64;
    let mut da = logits.clone();
    for (r, mut row) in da.rows_mut().into_iter().enumerate() {
        let y = labels[r];
        // Shifted by the largest logit before anything is subtracted, as
        // log_softmax does: 1 − p_y of a confident example is small, and
        // lse − l_y computed from large logits would lose it.
        let max = row.fold(f32::NEG_INFINITY, |m, &v| m.max(v));
        row.mapv_inplace(|v| v - max);
        let log_sum = row.iter().map(|&v| v.exp()).sum::<f32>().ln();
        loss += f64::from(weights[r]) * f64::from(log_sum - row[y]);
        row.mapv_inplace(|v| (v - log_sum).exp() * weights[r]);
        row[y] -= weights[r];
    }
    (loss, da)
}

/// Each layer's (dW, db) and the gradient at the head's input, from the
/// gradient `da` at the logits and the inputs `xs` of [`head_forward`].
pub(crate) fn head_backward(
    head: &[Dense],
    xs: &[Array2<f32>],
    mut da: Array2<f32>,
) -> (Vec<LinearGrads>, Array2<f32>) {
    let mut grads = Vec::with_capacity(head.len());
    for (i, d) in head.iter().enumerate().rev() {
        let x = &xs[i];
        let mut dw = Array2::zeros(d.w.dim());
        mm(1.0, x.t(), da.view(), 0.0, dw.view_mut());
        let db = da.sum_axis(Axis(0)).to_vec();
        let mut dx = Array2::zeros(x.dim());
        mm(1.0, da.view(), d.w.t(), 0.0, dx.view_mut());
        if i > 0 {
            // Through the ReLU of the hidden layer that made x.
            relu_back(&mut dx, x);
        }
        grads.push((dw, db));
        da = dx;
    }
    grads.reverse();
    (grads, da)
}

/// How many threads the fused passes split a batch over: `--threads`, else
/// every core this process may use ([`crate::device::threads`]).
pub(crate) fn cores() -> usize {
    crate::device::threads()
}

/// `work` on each of `chunks` (cut by the caller's fixed rule), on up to
/// `threads` threads; the results in chunk order, so that sums over them do
/// not depend on the thread count.
pub(crate) fn on_threads<C: Sync, T: Send>(
    chunks: &[C],
    threads: usize,
    work: impl Fn(&C) -> T + Sync,
) -> Vec<T> {
    use std::sync::Mutex;
    use std::sync::atomic::{AtomicUsize, Ordering};
    let next = AtomicUsize::new(0);
    let done: Mutex<Vec<Option<T>>> = Mutex::new((0..chunks.len()).map(|_| None).collect());
    let worker = || {
        loop {
            let c = next.fetch_add(1, Ordering::Relaxed);
            let Some(chunk) = chunks.get(c) else { break };
            let out = work(chunk);
            done.lock().expect("no worker panicked")[c] = Some(out);
        }
    };
    let workers = threads.clamp(1, chunks.len().max(1));
    std::thread::scope(|scope| {
        for _ in 1..workers {
            scope.spawn(worker);
        }
        worker();
    });
    done.into_inner()
        .expect("no worker panicked")
        .into_iter()
        .map(|o| o.expect("every chunk computed"))
        .collect()
}

/// What the fused passes' tests share: burn's gradients by path, and
/// closeness at a tensor's scale.
#[cfg(test)]
pub(crate) mod testing {
    use std::collections::{BTreeMap, HashMap};

    use burn::module::{Module, ModuleVisitor, Param};
    use burn::tensor::{Gradients, Tensor};

    use proptest::prelude::{TestCaseError, prop_assert, prop_assert_eq};

    use crate::checkpoint::weights::PathStack;

    /// A fused step's loss, logits and gradients against burn's (`loss`,
    /// `logits`, `expected`): the loss to 1e-5 relative or twice `tol`,
    /// whichever is larger (cross-entropy's gradient in the logits sums to at
    /// most 2 in absolute value, so logits within `tol` move the loss by at
    /// most 2·`tol`), the rest [`close`] at `tol`, and a gradient for exactly
    /// the parameters burn has one for.
    pub(crate) fn matches_autodiff(
        step: (f64, &[f32], &BTreeMap<String, Vec<f32>>),
        loss: f32,
        logits: &[f32],
        expected: &HashMap<String, Vec<f32>>,
        tol: f32,
    ) -> Result<(), TestCaseError> {
        let (step_loss, step_logits, gradients) = step;
        prop_assert!(
            (step_loss as f32 - loss).abs() <= (1e-5 * (1.0 + loss.abs())).max(2.0 * tol),
            "loss {} vs {}",
            step_loss,
            loss
        );
        prop_assert!(
            close(step_logits, logits, tol),
            "logits {:?} vs {:?}",
            step_logits,
            logits
        );
        let mut names: Vec<&String> = expected.keys().collect();
        names.sort();
        let got: Vec<&String> = gradients.keys().collect();
        prop_assert_eq!(&got, &names);
        for name in names {
            let (a, b) = (&gradients[name], &expected[name]);
            prop_assert!(close(a, b, tol), "{}: {:?} vs {:?}", name, a, b);
        }
        Ok(())
    }

    /// Every parameter's gradient by path, from burn's autodiff.
    pub(crate) fn autodiff_gradients<M: Module>(
        net: &M,
        grads: &Gradients,
    ) -> HashMap<String, Vec<f32>> {
        struct Reader<'a> {
            path: PathStack,
            grads: &'a Gradients,
            out: HashMap<String, Vec<f32>>,
        }
        impl ModuleVisitor for Reader<'_> {
            fn enter_module(&mut self, name: &str, _: &str) {
                self.path.enter(name);
            }
            fn exit_module(&mut self, _: &str, _: &str) {
                self.path.exit();
            }
            fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
                if let Some(g) = param.val().grad(self.grads) {
                    let v = g.into_data().try_to_vec::<f32>().expect("f32 gradient");
                    self.out.insert(self.path.current(), v);
                }
            }
        }
        let mut r = Reader {
            path: PathStack::default(),
            grads,
            out: HashMap::new(),
        };
        net.visit(&mut r);
        r.out
    }

    /// Equal to f32 rounding at the scale of the tensor: each value is a sum
    /// of at most a few hundred products here, each rounded at 2^-24 of the
    /// largest magnitudes in the sum, which the tensor's largest value bounds
    /// (`tol` is relative to that scale).
    pub(crate) fn close(a: &[f32], b: &[f32], tol: f32) -> bool {
        let scale = a.iter().chain(b).fold(0f32, |m, v| m.max(v.abs()));
        a.len() == b.len()
            && a.iter()
                .zip(b)
                .all(|(x, y)| (x - y).abs() <= tol * (1.0 + scale))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    /// Both of `mm`'s paths (few rows: `simd::gemm`; more, or a column view:
    /// matrixmultiply) against f64 loops, for β = 0 and 1, within f32's
    /// rounding of k-term sums: k·ε·Σ|a||b| + ε·|c|.
    #[test]
    fn mm_equals_plain_loops_on_both_paths() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        for (m, k, n) in [
            (1, 5, 3),
            (3, 300, 32),
            (16, 48, 64),
            (17, 48, 64),
            (40, 7, 9),
            (5, 0, 4),
        ] {
            let a = Array2::from_shape_fn((m, k), |_| rng.random_range(-1.0f32..1.0));
            let b = Array2::from_shape_fn((k, n), |_| rng.random_range(-1.0f32..1.0));
            let c0 = Array2::from_shape_fn((m, n), |_| rng.random_range(-1.0f32..1.0));
            for beta in [0.0f32, 1.0] {
                let mut dense = c0.clone();
                mm(1.0, a.view(), b.view(), beta, dense.view_mut());
                // The same product into a column view of a wider array (the fallback).
                let mut wide = Array2::zeros((m, n + 2));
                cols_mut(&mut wide, 1..n + 1).assign(&c0);
                mm(1.0, a.view(), b.view(), beta, cols_mut(&mut wide, 1..n + 1));
                for i in 0..m {
                    for j in 0..n {
                        let (mut want, mut size) = (f64::from(beta * c0[(i, j)]), 0f64);
                        for p in 0..k {
                            let t = f64::from(a[(i, p)]) * f64::from(b[(p, j)]);
                            want += t;
                            size += t.abs();
                        }
                        let eps = f64::from(f32::EPSILON);
                        let bound = (k as f64 + 1.0) * eps * size + eps * want.abs() + 1e-30;
                        for (path, got) in [("dense", dense[(i, j)]), ("view", wide[(i, j + 1)])] {
                            let err = (f64::from(got) - want).abs();
                            assert!(err <= bound, "{path} {m}x{k}x{n} β={beta}: {err} > {bound}");
                        }
                    }
                }
            }
        }
    }
}
