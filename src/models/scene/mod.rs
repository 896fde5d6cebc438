//! What the models of single scene graphs share ([`crate::models::ecc`],
//! [`crate::models::gat`]): one fully connected graph per observation, one
//! activity per graph.
//!
//! * [`encoding`]: graphs with names resolved to indices, and padded batches.
//! * [`data`]: the training side: data loaded, encoded and split, batches.
//! * [`model`]: a trained model that answers graphs, whichever network it runs.
//! * [`explain`]: per-object effects on a prediction (`hoi explain`).
//! * [`ablate`]: what the body adds (`hoi ablate --case skeleton`).

pub mod ablate;
pub mod data;
pub mod encoding;
pub mod explain;
pub mod model;
