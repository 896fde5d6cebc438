//! Answering live: `hoi infer` (graphs from a file or a stream, one answer per
//! graph or window) and `hoi robot` (robots sharing embeddings over Zenoh).
//! Uses the models' loaders and the report's `unknown` rule; owns no model.

pub mod infer;
pub mod output;
pub mod robot;
