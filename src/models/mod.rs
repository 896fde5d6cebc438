//! The models, one folder each, listed in [`FAMILIES`], and what they share.
//!
//! * [`ecc`]: the homecare seed's edge-conditioned convolution network on
//!   fully connected scene graphs (one graph → one activity).
//! * [`gat`]: GATv2 graph attention on the same scene graphs, edge features
//!   the relative positions.
//! * [`gcn_gru`]: the industrial seed's GCN on star graphs, fused over robots
//!   and run through a GRU over time (a window of frames → a goal).
//! * [`scene`]: what the models of single scene graphs share: encoding,
//!   the training data split and batched, the trained model that answers.
//!
//! A model folder holds its config section, its network (burn modules), its
//! side of the training loop (a [`crate::train::Learner`]), loading and
//! prediction, and its export mapping, behind one [`Family`]. It may use
//! [`crate::data`], [`crate::config`], [`crate::checkpoint`] and the training
//! seam in [`crate::train`]; the pipeline reaches a model only through
//! [`family`] and [`Trained`].

use std::path::Path;

use anyhow::Result;

use crate::checkpoint;
use crate::checkpoint::weights::NamedTensor;
use crate::config::{Backend, Config, ModelKind};

pub mod ecc;
pub(crate) mod fused_ops;
pub mod gat;
pub mod gcn_gru;
pub mod init;
pub mod scene;
pub(crate) mod simd;

/// Examples (graphs or windows) per forward pass at evaluation time (no gradients, so memory is small).
pub const EVAL_BATCH: usize = 2048;

/// What both learners read first: the training file (`data.path`), loaded
/// with the run's camera and limits, and its object and label vocabularies
/// (the sorted names of the training data only).
pub(crate) struct TrainingData {
    pub file: std::path::PathBuf,
    pub data: crate::data::Dataset,
    pub objects: crate::data::Vocabulary,
    pub labels: crate::data::Vocabulary,
}

impl TrainingData {
    pub(crate) fn load(config: &crate::config::Config) -> Result<Self> {
        let Some(file) = config.data.path.clone() else {
            anyhow::bail!("no training data: pass --data PATH or set data.path in the config");
        };
        let data = config.load_data(&file, crate::data::LabelPolicy::Required)?;
        let objects = crate::data::Vocabulary::from_names(
            data.graphs
                .iter()
                .flat_map(|g| g.nodes.iter().map(|n| n.object.as_str())),
        );
        let labels = crate::data::Vocabulary::from_names(
            data.graphs.iter().filter_map(|g| g.label.as_deref()),
        );
        Ok(Self {
            file,
            data,
            objects,
            labels,
        })
    }
}

/// A classifier needs two labels; `labels` are the training data's (`file`).
pub(crate) fn check_labels(labels: &crate::data::Vocabulary, file: &Path) -> Result<()> {
    if labels.len() < 2 {
        anyhow::bail!(
            "{}: {} label(s) in the training data; a classifier needs at least 2",
            file.display(),
            labels.len()
        );
    }
    Ok(())
}

/// The class `data.unknown_object` names, which must be one of `objects`.
pub(crate) fn unknown_object_class(
    config: &crate::config::Config,
    objects: &crate::data::Vocabulary,
) -> Result<Option<usize>> {
    match &config.data.unknown_object {
        Some(name) => match objects.get(name) {
            Some(i) => Ok(Some(i)),
            None => anyhow::bail!(
                "data.unknown_object = {name:?} is not an object class of the training data"
            ),
        },
        None => Ok(None),
    }
}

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

/// A model family: one folder under `models/` and one line in [`FAMILIES`].
/// The pipeline (training, checkpoints, export, evaluation, serving, the
/// report) reaches a model only through this trait and the [`Trained`] it
/// loads.
pub trait Family: Sync {
    /// The kind as configs and cards write it (`model = "…"`), unique in
    /// [`FAMILIES`].
    fn name(&self) -> &'static str;

    /// `model = "…"` in a config.
    fn kind(&self) -> ModelKind {
        ModelKind::of_family(self.name())
    }

    /// The keys of the family's config section(s), documented.
    fn config_keys(&self) -> &'static [crate::config::schema::Key];

    /// Rejects values of the family's section(s) no run could use, naming
    /// the key.
    fn validate_config(&self, config: &Config) -> Result<()>;

    /// Trains a run of this family on `config` (validated): builds the
    /// family's [`crate::train::Learner`] and hands it to the one loop.
    fn train(&self, config: Config, run: &crate::train::RunStart) -> Result<()>;

    /// A card's architecture checked against itself, before any tensor is
    /// trusted: its class count and vocabulary size.
    fn check_architecture(&self, card: &checkpoint::Card) -> Result<(usize, usize)>;

    /// The trained model of a loaded checkpoint, on `backend`.
    fn load(&self, checkpoint: checkpoint::Checkpoint, backend: Backend) -> Result<Trained>;

    /// The weights under PyTorch's names and shapes, and the model card's
    /// description of the network and its input (`hoi export`).
    fn export(
        &self,
        card: &checkpoint::Card,
        tensors: &[NamedTensor],
    ) -> Result<checkpoint::export::Export>;
}

/// Every model family hoi trains: adding a model is adding its folder and
/// a line here.
pub static FAMILIES: &[&dyn Family] = &[&ecc::Ecc, &gcn_gru::GcnGru, &gat::Gat];

/// The family of a config's `model`.
pub fn family(kind: ModelKind) -> &'static dyn Family {
    *FAMILIES
        .iter()
        .find(|f| f.kind() == kind)
        .expect("every model kind has its family in FAMILIES")
}

/// A trained model, by what it answers: single scene graphs (ECC, GAT) or
/// windows of frames from several robots (GCN-GRU).
pub enum Trained {
    // Boxed: each model holds a network of kilobytes; the enum stays small.
    Graphs(Box<scene::model::GraphModel>),
    Windows(Box<gcn_gru::predict::GcnGruModel>),
}

/// Loads the model in a run's `which` checkpoint (`best` or `last`), reading
/// the checkpoint once: its card says which model it is.
pub fn load(run: &Path, which: &str, backend: Backend) -> Result<Trained> {
    let ck = checkpoint::load(&checkpoint::resolve(run, which)?)?;
    family(ck.card.config.model).load(ck, backend)
}

impl Trained {
    /// The model of single scene graphs, or an error saying that `command`
    /// needs one.
    pub fn into_graphs(self, command: &str) -> Result<scene::model::GraphModel> {
        match self {
            Trained::Graphs(m) => Ok(*m),
            Trained::Windows(_) => anyhow::bail!(
                "{command} is for ecc runs; this run is a gcn-gru model (try hoi infer or hoi eval; ecc and gat runs answer single scene graphs)"
            ),
        }
    }

    /// The GCN-GRU model, or an error saying that `command` needs one.
    pub fn into_windows(self, command: &str) -> Result<gcn_gru::predict::GcnGruModel> {
        match self {
            Trained::Windows(m) => Ok(*m),
            Trained::Graphs(m) => anyhow::bail!(
                "{command} is for gcn-gru runs; this run is an {} model (try hoi infer or hoi eval)",
                m.checkpoint.card.config.model.name()
            ),
        }
    }
}
