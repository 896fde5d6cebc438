//! The seam between the pipeline and the models: the [`Family`] trait each
//! model folder implements, and the [`Trained`] model it loads. (The list of
//! families is [`super::FAMILIES`].)

use anyhow::Result;

use crate::checkpoint;
use crate::checkpoint::weights::NamedTensor;
use crate::config::families::{Answers, names_where};
use crate::config::{Backend, Config, FamilyInfo, ModelKind};
use crate::models::scene::model::GraphModel;
use crate::models::windows::WindowModel;

/// A model family: one folder under `models/` and one line in [`super::FAMILIES`].
/// The pipeline (training, checkpoints, export, evaluation, serving, the
/// report) reaches a model only through this trait and the [`Trained`] it
/// loads.
pub trait Family: Sync {
    /// What a config knows of the family: its name (`model = "…"`, unique
    /// in [`super::FAMILIES`]), its sections with their keys, and their
    /// validation. Kept in the family's `config.rs`.
    fn info(&self) -> &'static FamilyInfo;

    /// The kind as configs and cards write it: `ecc`, `gcn-gru`, …
    fn name(&self) -> &'static str {
        self.info().name
    }

    /// `model = "…"` in a config.
    fn kind(&self) -> ModelKind {
        ModelKind::of_family(self.name())
    }

    /// Trains a run of this family on `config` (validated): builds the
    /// family's [`crate::train::Learner`] and hands it to the one loop. A
    /// run taught more classes (`--from`) reaches only a family that
    /// [`FamilyInfo::grows`].
    fn train(&self, config: Config, run: &crate::train::RunStart) -> Result<()>;

    /// A card's architecture checked against itself, before any tensor is
    /// trusted: its class count and vocabulary size.
    fn check_architecture(&self, card: &checkpoint::Card) -> Result<(usize, usize)>;

    /// The trained model of a loaded checkpoint, on `backend`.
    fn load(&self, checkpoint: checkpoint::Checkpoint, backend: Backend) -> Result<Trained>;

    /// Its `hoi bench --case NAME` (`models/*/bench.rs`), if it has one.
    fn bench(&self) -> Option<crate::train::bench::BenchCase> {
        None
    }

    /// The weights under PyTorch's names and shapes, and the model card's
    /// description of the network and its input (`hoi export`).
    fn export(
        &self,
        card: &checkpoint::Card,
        tensors: &[NamedTensor],
    ) -> Result<checkpoint::export::Export>;
}

/// A trained model, by what it answers ([`Answers`]): single scene graphs
/// (ECC, GAT) or windows of frames from several robots (GCN-GRU).
pub enum Trained {
    // Boxed: each model holds a network of kilobytes; the enum stays small.
    Graphs(Box<GraphModel>),
    Windows(Box<dyn WindowModel>),
}

impl Trained {
    /// The model of single scene graphs, or an error saying that `command`
    /// needs one.
    pub fn into_graphs(self, command: &str) -> Result<GraphModel> {
        match self {
            Trained::Graphs(m) => Ok(*m),
            Trained::Windows(m) => anyhow::bail!(
                "{command} is for {} runs, which answer single scene graphs; this run is a {} model (try hoi infer or hoi eval)",
                names_where(|f| f.answers == Answers::Graphs),
                m.checkpoint().card.config.model.name()
            ),
        }
    }

    /// The model of windows of frames, or an error saying that `command`
    /// needs one.
    pub fn into_windows(self, command: &str) -> Result<Box<dyn WindowModel>> {
        match self {
            Trained::Windows(m) => Ok(m),
            Trained::Graphs(m) => anyhow::bail!(
                "{command} is for {} runs; this run is {} model (try hoi infer or hoi eval)",
                names_where(|f| f.answers == Answers::Windows),
                crate::report::with_article(m.checkpoint.card.config.model.name())
            ),
        }
    }
}
