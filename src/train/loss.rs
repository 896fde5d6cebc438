//! The loss the loop minimises and the figures it reports: class indices as
//! targets, (class-weighted) cross-entropy on burn tensors, the class weights
//! on host and device, a step computed without autodiff ([`FusedStep`]),
//! and the exact loss and accuracy of logits on the host.

use burn::tensor::activation::log_softmax;
use burn::tensor::{Device, Int, Tensor, TensorData};

use crate::report;

/// Class indices as a target tensor for [`cross_entropy`].
pub fn targets(truth: &[usize], device: &Device) -> Tensor<1, Int> {
    let t: Vec<i64> = truth.iter().map(|&t| t as i64).collect();
    Tensor::from_data(TensorData::new(t, [truth.len()]), device)
}

/// Mean cross-entropy of logits [B, C] against targets [B].
pub fn cross_entropy(logits: Tensor<2>, targets: Tensor<1, Int>) -> Tensor<1> {
    let b = targets.dims()[0];
    let picked = log_softmax(logits, 1).gather(1, targets.reshape([b, 1]));
    picked.mean().neg()
}

/// The class weights of [`super::controls::class_weights`], on the host (for a
/// fused step) and on the device (for autodiff).
pub(crate) struct LossWeights {
    pub(super) host: Vec<f32>,
    pub(super) tensor: Tensor<1>,
}

impl LossWeights {
    pub(super) fn new(w: Vec<f32>, device: &Device) -> Self {
        let n = w.len();
        Self {
            tensor: Tensor::from_data(TensorData::new(w.clone(), [n]), device),
            host: w,
        }
    }
}

/// A training step computed without autodiff (see [`super::Learner::fused_step`]).
pub(crate) struct FusedStep {
    /// The batch's (class-weighted) mean cross-entropy.
    pub loss: f64,
    /// Logits, one row per example, in the order of `truth`.
    pub logits: Vec<f32>,
    pub truth: Vec<usize>,
    /// Every trained parameter's gradient, by parameter path, flattened.
    pub gradients: std::collections::BTreeMap<String, Vec<f32>>,
}

/// Cross-entropy with a weight per class, PyTorch's weighted mean:
/// Σ w_y · (−ln p_y) / Σ w_y over the batch.
pub fn weighted_cross_entropy(
    logits: Tensor<2>,
    targets: Tensor<1, Int>,
    weights: Tensor<1>,
) -> Tensor<1> {
    let [b, _] = logits.dims();
    let picked = log_softmax(logits, 1)
        .gather(1, targets.clone().reshape([b, 1]))
        .reshape([b]);
    let w = weights.select(0, targets);
    (picked * w.clone()).sum().neg() / w.sum()
}

/// Mean cross-entropy (exact, from logits) and accuracy of `truth`.
pub fn loss_and_accuracy(logits: &[Vec<f32>], truth: &[usize]) -> (f64, f64) {
    let hits = logits
        .iter()
        .zip(truth)
        .filter(|(l, t)| report::argmax(l) == **t)
        .count();
    let n = truth.len().max(1) as f64;
    (
        report::calibration::nll(logits, truth, 1.0),
        hits as f64 / n,
    )
}
