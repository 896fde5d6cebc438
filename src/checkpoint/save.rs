//! Writing a checkpoint: the card's fields that describe the model
//! ([`CardBase`]), the optimiser's state ([`OptimizerState`]), and the
//! [`Snapshot`] that `hoi train` takes on the training thread and leaves to
//! its background writer to encode.

use std::path::Path;

use anyhow::Result;
use burn::module::Module;

use super::weights::{self, NamedTensor};
use super::{Architecture, Card, EpochMetrics, FORMAT, FORMAT_VERSION, card_meta};
use crate::config::Config;
use crate::data::Vocabulary;

/// What a checkpoint keeps of the optimiser: the steps it has taken (the
/// card's `adam_step`) and its state as named tensors (`adam.*` in the
/// file). The training loop's Adam ([`crate::train::optim::Adam`]) is one;
/// a trait, so that checkpoints sit below the loop that writes them.
pub trait OptimizerState {
    fn steps(&self) -> u64;
    fn tensors(&self) -> Vec<NamedTensor>;
}

/// The card's fields that describe the model, filled in by the trainer.
pub struct CardBase<'a> {
    pub config: &'a Config,
    pub architecture: &'a Architecture,
    pub objects: &'a Vocabulary,
    pub labels: &'a Vocabulary,
}

/// Writes the checkpoint of `model` and `adam` after `history` to `file`
/// (through a temporary, fsync'd and renamed: see [`crate::files::write_atomic`]).
pub fn save<M: Module>(
    file: &Path,
    base: &CardBase,
    model: &M,
    adam: &dyn OptimizerState,
    history: &[EpochMetrics],
    best_epoch: Option<usize>,
) -> Result<()> {
    crate::files::write_atomic(file, &encode(base, model, adam, history, best_epoch)?)
}

/// The bytes [`save`] writes: the same for the same state.
pub fn encode<M: Module>(
    base: &CardBase,
    model: &M,
    adam: &dyn OptimizerState,
    history: &[EpochMetrics],
    best_epoch: Option<usize>,
) -> Result<Vec<u8>> {
    snapshot(base, model, adam, history, best_epoch).encode()
}

/// A checkpoint's content copied to the host, not yet encoded: cheap to
/// take (a copy of the tensors and the card's fields), so that `hoi train`
/// takes it on the training thread and leaves the checksums and the
/// encoding ([`Snapshot::encode`]) to its background writer.
pub struct Snapshot {
    tensors: Vec<NamedTensor>,
    /// The card, but for `tensors_sha256` (filled in by `encode`).
    card: Card,
}

/// The state of `model` and `adam` after `history`, as [`save`] would write it.
pub fn snapshot<M: Module>(
    base: &CardBase,
    model: &M,
    adam: &dyn OptimizerState,
    history: &[EpochMetrics],
    best_epoch: Option<usize>,
) -> Snapshot {
    let mut tensors: Vec<NamedTensor> = weights::collect(model)
        .into_iter()
        .map(|t| NamedTensor {
            name: format!("model.{}", t.name),
            ..t
        })
        .collect();
    tensors.extend(adam.tensors().into_iter().map(|t| NamedTensor {
        name: format!("adam.{}", t.name),
        ..t
    }));
    let card = Card {
        format: FORMAT.into(),
        format_version: FORMAT_VERSION,
        hoi_version: env!("CARGO_PKG_VERSION").into(),
        config: base.config.clone(),
        architecture: base.architecture.clone(),
        objects: base.objects.clone(),
        labels: base.labels.clone(),
        epoch: history.len(),
        adam_step: adam.steps(),
        history: history.to_vec(),
        best_epoch,
        tensors_sha256: String::new(),
        temperature: 1.0,
        feature_bound: None,
        card_sha256: None,
    };
    Snapshot { tensors, card }
}

impl Snapshot {
    /// The checkpoint file's bytes: the tensors' checksum, the signed card,
    /// the safetensors encoding.
    pub fn encode(mut self) -> Result<Vec<u8>> {
        self.card.tensors_sha256 = weights::digest(&self.tensors);
        let meta = card_meta(&self.card)?;
        weights::to_safetensors(&self.tensors, meta)
    }
}
