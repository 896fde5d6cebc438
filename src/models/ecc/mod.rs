//! The homecare model: an edge-conditioned convolution network (Simonovsky &
//! Komodakis, 2017) on fully connected scene graphs of a face and the objects
//! around it.
//!
//! * [`encoding`]: graphs with names resolved to indices, and padded batches.
//! * [`network`]: the burn network (fast factorised and exact per-edge paths).
//! * [`fused`]: the training step with a hand-written backward on the CPU.
//! * [`host`]: allocation-free single-graph inference on the CPU.
//! * [`predict`]: class probabilities for many graphs.
//! * [`learner`]: this model's side of the training loop.
//! * [`explain`]: per-object effects on a prediction.

pub mod encoding;
pub mod explain;
pub mod fused;
pub mod host;
pub mod learner;
pub mod network;
pub mod predict;
