//! Logits as the host reads them, and how many examples a pass of
//! evaluation takes: what every family's prediction shares.

/// Examples (graphs or windows) per forward pass at evaluation time (no gradients, so memory is small).
pub const EVAL_BATCH: usize = 2048;

/// Logits [B, C] on the host, one row per example (probabilities come from
/// them through [`crate::checkpoint::Card::probabilities`], at the run's
/// temperature).
// Inlined across modules: measured ~10 % on the one-graph tensor path when it
// was not (after the move out of eval.rs; `hoi bench`, infer_us_p50).
#[inline]
pub fn logit_rows(logits: burn::tensor::Tensor<2>) -> Vec<Vec<f32>> {
    let c = logits.dims()[1];
    let flat = logits.into_data().try_to_vec::<f32>().expect("f32 logits");
    flat.chunks(c).map(<[f32]>::to_vec).collect()
}
