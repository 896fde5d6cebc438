//! The industrial model: several robots watch a worker; each robot's view is a
//! star graph around the worker, embedded by a 2-layer GCN, fused with the
//! other robots' embeddings (and the robot's pose) and run through a GRU over
//! the last frames to predict the station the worker is heading to.
//!
//! * [`config`]: the `[sequence]`, `[gcn]` and `[temporal]` sections.
//! * [`encoding`]: star graphs, sequences of frames, windows and their batches.
//! * [`network`]: the burn network (GCN + fusion + GRU).
//! * [`fused`]: the same network's training step and forward pass on the
//!   CPU, with a hand-written backward pass held to burn's autodiff.
//! * [`predict`]: a loaded model, offline evaluation, and a tracker of frame
//!   streams that answers as windows complete.
//! * [`learner`]: this model's side of the training loop.
//! * [`export`]: the weights under PyTorch's names (`hoi export`).
//! * `bench.rs`: `hoi bench --case gcn-gru`.
//! * [`ablate`]: Table II of the seed (robots × history × pose).

pub mod ablate;
mod bench;
pub mod config;
pub mod encoding;
pub mod export;
pub mod fused;
pub mod learner;
pub mod network;
pub mod predict;

use anyhow::Result;

use crate::checkpoint::{Card, Checkpoint};
use crate::config::{Backend, Config, FamilyInfo};
use crate::models::family::{Family, Trained};

/// The GCN-GRU family (`model = "gcn-gru"`).
pub struct GcnGru;

impl Family for GcnGru {
    fn info(&self) -> &'static FamilyInfo {
        &config::FAMILY
    }

    fn train(&self, config: Config, run: &crate::train::RunStart) -> Result<()> {
        crate::train::start(&learner::GcnGruLearner::new(config)?, run)
    }

    fn check_architecture(&self, card: &Card) -> Result<(usize, usize)> {
        let a = network::GcnGruArchitecture::of_card(card)?;
        Ok((a.classes, a.vocabulary_size))
    }

    fn load(&self, checkpoint: Checkpoint, backend: Backend) -> Result<Trained> {
        let model = predict::GcnGruModel::from_checkpoint(checkpoint, backend)?;
        Ok(Trained::Windows(Box::new(model)))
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
