//! hoi: recognise what a person is doing from where things are.
//!
//! Positional observations (a face and the objects around it, as 3-D points)
//! become scene graphs, and graph neural networks classify them.
//!
//! | module | concept |
//! |---|---|
//! | [`data`] | the positional CSV contract and the seed's wide format |
//! | [`camera`] | lifting pixel + depth detections to 3-D points |
//! | [`graph`] | vocabularies, encoding, padded batches |
//! | [`model`] | the edge-conditioned convolution network |
//! | [`optim`] | Adam with path-keyed state |
//! | [`train`] | splits, the training loop, run directories |
//! | [`eval`] | prediction and the classification report |
//! | [`infer`] | answering graphs from files or a stream |
//! | [`hostinfer`] | allocation-free single-graph inference on the host |
//! | [`explain`] | per-object effects on a prediction |
//! | [`export`] | PyTorch-named weights and a model card |
//! | [`checkpoint`], [`weights`] | safetensors checkpoints with a card and checksum |
//! | [`synth`] | generated datasets |
//! | [`augment`] | removing objects, at random or every combination |
//! | [`bench`] | speed measurements |
//! | [`device`] | backend selection |
//! | [`wordvec`] | fixed word vectors as node inputs |
#![forbid(unsafe_code)]

pub mod ablate;
pub mod augment;
pub mod bench;
pub mod camera;
pub mod checkpoint;
pub mod cli;
pub mod config;
pub mod data;
pub mod device;
pub mod eval;
pub mod explain;
pub mod export;
pub mod fsutil;
pub mod gcn;
pub mod graph;
pub mod hostinfer;
pub mod infer;
pub mod model;
pub mod optim;
pub mod plot;
pub mod robot;
pub mod sequence;
pub mod synth;
pub mod track;
pub mod train;
pub mod weights;
pub mod wordvec;

#[cfg(test)]
mod testutil;
