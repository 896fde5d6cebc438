//! The homecare model: an edge-conditioned convolution network (Simonovsky &
//! Komodakis, 2017) on fully connected scene graphs of a face and the objects
//! around it.
//!
//! * [`config`]: the `[ecc]` section.
//! * [`network`]: the burn network (fast factorised and exact per-edge paths).
//! * [`fused`]: the training step with a hand-written backward on the CPU.
//! * [`host`]: allocation-free single-graph inference on the CPU.
//! * [`predict`]: the trained network that answers graphs, and logits for many.
//! * [`learner`]: this model's side of the training loop.
//! * [`export`]: the weights under PyTorch Geometric's names (`hoi export`).
//! * `bench.rs`: `hoi bench --case ecc`, beside the PyTorch references.

mod bench;
pub mod config;
pub mod export;
pub mod fused;
pub mod host;
pub mod learner;
pub mod network;
pub mod predict;

use anyhow::Result;

use crate::checkpoint::{Card, Checkpoint};
use crate::config::{Backend, Config, FamilyInfo};
use crate::models::family::{Family, Trained};

/// The ECC family (`model = "ecc"`).
pub struct Ecc;

impl Family for Ecc {
    fn info(&self) -> &'static FamilyInfo {
        &config::FAMILY
    }

    fn train(&self, config: Config, run: &crate::train::RunStart) -> Result<()> {
        let learner = learner::EccLearner::new(config, run.taught_from.as_ref())?;
        crate::train::start(&learner, run)
    }

    fn check_architecture(&self, card: &Card) -> Result<(usize, usize)> {
        let a = network::EccArchitecture::of_card(card)?;
        Ok((a.classes, a.vocabulary_size))
    }

    fn load(&self, checkpoint: Checkpoint, backend: Backend) -> Result<Trained> {
        Ok(Trained::Graphs(Box::new(predict::load(
            checkpoint, backend,
        )?)))
    }

    fn export(
        &self,
        card: &Card,
        tensors: &[crate::checkpoint::weights::NamedTensor],
    ) -> Result<crate::checkpoint::export::Export> {
        export::export(card, tensors)
    }

    fn bench(&self) -> Option<crate::train::bench::BenchCase> {
        Some(bench::run)
    }
}
