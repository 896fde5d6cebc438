//! GATv2 graph attention on the homecare scene graphs: the attention
//! network the homecare seed's related work used for human–object
//! interaction, on the same fully connected graphs as [`crate::models::ecc`],
//! with the relative positions as edge features.
//!
//! * [`config`]: the `[gat]` section.
//! * [`network`]: the burn network (dense GATv2 layers, max pool, FC head).
//! * [`learner`]: this model's side of the training loop.
//! * [`predict`]: the trained network that answers graphs.
//! * [`export`]: the weights under PyTorch Geometric's names (`hoi export`).

pub mod config;
pub mod export;
pub mod learner;
pub mod network;
pub mod predict;

use anyhow::Result;

use crate::checkpoint::{Card, Checkpoint};
use crate::config::{Backend, Config, FamilyInfo};
use crate::models::family::{Family, Trained};

/// The GAT family (`model = "gat"`).
pub struct Gat;

impl Family for Gat {
    fn info(&self) -> &'static FamilyInfo {
        &config::FAMILY
    }

    fn train(&self, config: Config, run: &crate::train::RunStart) -> Result<()> {
        let learner = learner::GatLearner::new(config, run.taught_from.as_ref())?;
        crate::train::start(&learner, run)
    }

    fn check_architecture(&self, card: &Card) -> Result<(usize, usize)> {
        let a = network::GatArchitecture::of_card(card)?;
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
}
