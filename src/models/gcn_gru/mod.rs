//! The industrial model: several robots watch a worker; each robot's view is a
//! star graph around the worker, embedded by a 2-layer GCN, fused with the
//! other robots' embeddings (and the robot's pose) and run through a GRU over
//! the last frames to predict the station the worker is heading to.
//!
//! * [`sequences`]: star graphs, sequences of frames, windows and their batches.
//! * [`network`]: the burn network (GCN + fusion + GRU).
//! * [`fused`]: the same network's training step and forward pass on the
//!   CPU, with a hand-written backward pass held to burn's autodiff.
//! * [`tracker`]: a loaded model, offline evaluation, and a tracker of frame
//!   streams that answers as windows complete.
//! * [`learner`]: this model's side of the training loop.
//! * [`ablate`]: Table II of the seed (robots × history × pose).

pub mod ablate;
pub mod fused;
pub mod learner;
pub mod network;
pub mod sequences;
pub mod tracker;
