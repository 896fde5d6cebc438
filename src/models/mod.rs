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
//! * [`report`]: the model's section of a run's page (`hoi report`).
//!
//! What every family shares: `family.rs` (the [`Family`] trait and the
//! [`Trained`] model), [`windows`] (what a trained model of windows of
//! frames answers: [`windows::WindowModel`]), `training_data.rs` (the training file and its
//! vocabularies), `logits.rs` ([`logit_rows`], [`EVAL_BATCH`]), and the CPU
//! kernels (`fused_ops.rs`, `simd.rs`, [`init`]).
//!
//! A model folder holds its config section, its network (burn modules), its
//! side of the training loop (a [`crate::train::Learner`]), loading and
//! prediction, and its export mapping, behind one [`Family`]. It may use
//! [`crate::data`], [`crate::config`], [`crate::checkpoint`] and the training
//! seam in [`crate::train`]. The layers below name no model: training gets
//! the families as [`DISPATCH`], a checkpoint's loader gets
//! [`check_architecture`], the report page gets [`report`]'s section; the
//! layers above reach a model through [`family()`], [`load`], [`export`] and
//! [`Trained`]. The config layer is given each family's
//! [`crate::config::FamilyInfo`] by [`install`].

use std::path::Path;

use anyhow::Result;

use crate::checkpoint;
use crate::config::{Backend, Config, ModelKind};
use crate::train::{Dispatch, RunStart};

pub mod ecc;
mod family;
pub(crate) mod fused_ops;
pub mod gat;
pub mod gcn_gru;
pub mod init;
mod logits;
pub mod report;
pub mod scene;
pub(crate) mod simd;
mod training_data;
pub mod windows;

// The pipeline names these through `models::`; the model folders name the
// file that holds them (`models::family::Family`), so that no folder's
// imports reach back into this file, which lists the folders.
pub use family::{Family, Trained};
pub use logits::{EVAL_BATCH, logit_rows};

/// Every model family hoi trains: adding a model is adding its folder and
/// a line here. The order is the one configs and cards write the families'
/// sections in and messages name them in; the first is the `model` of a
/// config that names none.
pub static FAMILIES: &[&dyn Family] = &[&ecc::Ecc, &gcn_gru::GcnGru, &gat::Gat];

/// Tells the config layer which families exist, so that configs and cards
/// read their sections (see [`crate::config::families`]). `hoi`'s entry
/// point calls it first, and so must any other program before it reads a
/// config or a checkpoint ([`load`], [`export`] and [`train`] call it
/// themselves). Calling it again does nothing.
pub fn install() {
    crate::config::families::install(FAMILIES.iter().map(|f| f.info()));
}

/// The family of a config's `model`.
pub fn family(kind: ModelKind) -> &'static dyn Family {
    *FAMILIES
        .iter()
        .find(|f| f.kind() == kind)
        .expect("every model kind has its family in FAMILIES")
}

/// Loads the model in a run's `which` checkpoint (`best` or `last`), reading
/// the checkpoint once: its card says which model it is.
pub fn load(run: &Path, which: &str, backend: Backend) -> Result<Trained> {
    install();
    let ck = checkpoint::load(&checkpoint::resolve(run, which)?, check_architecture)?;
    family(ck.card.config.model).load(ck, backend)
}

/// The architecture of a checkpoint's card, checked by the family its
/// `config.model` names: what [`checkpoint::load`] is given.
pub fn check_architecture(card: &checkpoint::Card) -> Result<(usize, usize)> {
    family(card.config.model).check_architecture(card)
}

/// Trains `config` (validated) as `run` says: the family of `config.model`
/// builds its learner for the one loop.
pub fn train(config: Config, run: &RunStart) -> Result<()> {
    install();
    if !config.model.info().grows {
        run.refuse_taught_from(config.model.name())?;
    }
    family(config.model).train(config, run)
}

/// The families as the pipeline below them reaches them (`hoi train`,
/// `hoi cv`, and the commands that train many runs), so that
/// [`crate::train`] names no model.
pub const DISPATCH: Dispatch = Dispatch {
    train,
    check_architecture,
};

/// `hoi export`: the weights of a run's `which` checkpoint under PyTorch's
/// names (the family's mapping), written with a model card into `out`.
pub fn export(run: &Path, which: &str, out: &Path) -> Result<()> {
    install();
    let ck = checkpoint::load(&checkpoint::resolve(run, which)?, check_architecture)?;
    let export = family(ck.card.config.model).export(&ck.card, &ck.model)?;
    checkpoint::export::write(&ck.card, export, out)
}
