//! The card: the JSON a checkpoint carries as metadata (config,
//! architecture, vocabularies, history, temperature), signed so that a card
//! edited by hand is refused, and the edits hoi itself makes to it (the
//! fitted temperature, the feature bound), re-signed.

use std::collections::BTreeMap;
use std::path::Path;

use anyhow::{Context, Result};
use serde::{Deserialize, Serialize};

use super::{CARD_KEY, weights};
use crate::config::Config;
use crate::data::Vocabulary;

/// The shape of a checkpoint's network, whichever model it is: the JSON its
/// model family ([`crate::models::Family`], chosen by the card's
/// `config.model`) writes and reads. Kept as JSON here so that this module
/// names no model; an ECC architecture is stored exactly as in format version 1.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(transparent)]
pub struct Architecture(serde_json::Value);

impl Architecture {
    /// A family's architecture, as the card stores it.
    pub fn of<T: Serialize>(architecture: &T) -> Self {
        Self(serde_json::to_value(architecture).expect("an architecture is plain data"))
    }

    /// The family's own architecture type (`kind` names it in the error).
    pub fn parse<T: serde::de::DeserializeOwned>(&self, kind: &str) -> Result<T> {
        T::deserialize(&self.0)
            .map_err(|e| anyhow::anyhow!("the card's architecture is not a {kind} one: {e}"))
    }
}

/// One row of `metrics.csv`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EpochMetrics {
    pub epoch: usize,
    pub train_loss: f64,
    pub train_acc: f64,
    /// `None` when the run has no validation split.
    pub val_loss: Option<f64>,
    pub val_acc: Option<f64>,
    /// Mean of the classes' F1 on the validation split (cards before it: `None`).
    #[serde(default)]
    pub val_macro_f1: Option<f64>,
    /// The epoch's learning rate (the schedule's; cards before it: `None`).
    #[serde(default)]
    pub learning_rate: Option<f64>,
    /// Wall time of the epoch. Not saved in checkpoints, so that the same seed gives
    /// the same checkpoint bytes; `metrics.csv` keeps it (`None` = not known).
    #[serde(skip)]
    pub seconds: Option<f64>,
    /// Wall time the training loop spent on the epoch's checkpoints (`best`,
    /// `last`, top-k): serialising them and handing them to the background
    /// writer, which writes, fsyncs and renames them while the next epoch
    /// trains (the loop waits for it only when it is behind). Kept like `seconds`.
    #[serde(skip)]
    pub checkpoint_seconds: Option<f64>,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Card {
    pub format: String,
    pub format_version: u32,
    pub hoi_version: String,
    pub config: Config,
    pub architecture: Architecture,
    pub objects: Vocabulary,
    pub labels: Vocabulary,
    /// Epochs completed.
    pub epoch: usize,
    pub adam_step: u64,
    pub history: Vec<EpochMetrics>,
    /// Epoch whose weights `best` holds.
    pub best_epoch: Option<usize>,
    /// SHA-256 of all tensors (see `weights::digest`).
    pub tensors_sha256: String,
    /// Softmax temperature fitted on the validation split (1 = none).
    #[serde(default = "one")]
    pub temperature: f64,
    /// A bound on the magnitude of the features this model shares (a
    /// gcn-gru robot's GCN embeddings): [`FEATURE_MARGIN`] × the largest
    /// seen on the training split. Unset in checkpoints written before it
    /// and for models that share none.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub feature_bound: Option<f64>,
    /// SHA-256 of the card's JSON text as written before this field, which
    /// closes it (format 3; see [`signed_card`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub card_sha256: Option<String>,
}

/// A card's JSON, signed: the text without `card_sha256`, closed by that field
/// holding the SHA-256 of the text before it. A card edited by hand is then
/// refused at load instead of giving wrong answers. (The digest is over the
/// text as written, since a float read back and written again need not give
/// the same digits; and it lives inside the one metadata value, since
/// safetensors writes metadata keys in no fixed order.)
pub fn signed_card(card: &Card) -> Result<String> {
    let mut unsigned = card.clone();
    unsigned.card_sha256 = None;
    let text = serde_json::to_string(&unsigned)?;
    let body = text.strip_suffix('}').context("a card is a JSON object")?;
    Ok(format!(
        "{body},\"card_sha256\":\"{}\"}}",
        crate::files::sha256_hex(text.as_bytes())
    ))
}

/// Whether `text` is a card as [`signed_card`] writes it, with a digest that
/// matches what precedes it; `Err` says why not.
pub(super) fn check_signature(text: &str, said: &str) -> Result<(), String> {
    let tail = format!(",\"card_sha256\":\"{said}\"}}");
    let Some(body) = text.strip_suffix(&tail) else {
        return Err("the card was rewritten (its checksum no longer closes it)".into());
    };
    let expected = crate::files::sha256_hex(format!("{body}}}").as_bytes());
    if expected != said {
        return Err(format!("the card hashes to {expected}, it says {said}"));
    }
    Ok(())
}

/// The metadata of a checkpoint holding `card`.
pub(super) fn card_meta(card: &Card) -> Result<BTreeMap<String, String>> {
    Ok(BTreeMap::from([(CARD_KEY.to_string(), signed_card(card)?)]))
}

/// A checkpoint's bytes with another card, signed (the card's own checks
/// aside, it is taken as given): for the fuzzer and the tests that must reach
/// the field checks behind the checksum.
pub fn with_card(bytes: &[u8], file: &Path, card_json: &str) -> Result<Vec<u8>> {
    let (tensors, mut meta) = weights::from_safetensors(bytes, file)?;
    let card: Card = serde_json::from_str(card_json).context("not a card")?;
    meta.insert(CARD_KEY.to_string(), signed_card(&card)?);
    weights::to_safetensors(&tensors, meta)
}

impl Card {
    /// Class probabilities from a model's logits at the run's fitted
    /// temperature (the one place every model's answers are calibrated).
    pub fn probabilities(&self, logits: &[Vec<f32>]) -> Vec<Vec<f32>> {
        logits
            .iter()
            .map(|l| crate::report::softmax(l, self.temperature))
            .collect()
    }
}

fn one() -> f64 {
    1.0
}

/// How far beyond the training split's largest shared feature a value may
/// go before a robot refuses it: new data goes somewhat beyond what training
/// saw; a vote built to outweigh the fleet goes orders of magnitude beyond.
pub const FEATURE_MARGIN: f64 = 8.0;

/// Records a fitted temperature in the card of `file` (rewritten atomically).
pub fn set_temperature(file: &Path, temperature: f64) -> Result<()> {
    update_card(file, |card| card.temperature = temperature)
}

/// Changes the card of `file` by `edit`, re-signed (rewritten atomically).
pub fn update_card(file: &Path, edit: impl FnOnce(&mut Card)) -> Result<()> {
    let bytes = std::fs::read(file)
        .with_context(|| format!("cannot read checkpoint {}", file.display()))?;
    let (tensors, mut meta) = weights::from_safetensors(&bytes, file)?;
    let mut card: Card = serde_json::from_str(meta.get(CARD_KEY).map_or("", String::as_str))
        .with_context(|| format!("{}: the checkpoint card is unreadable", file.display()))?;
    edit(&mut card);
    meta.extend(card_meta(&card)?);
    crate::files::write_atomic(file, &weights::to_safetensors(&tensors, meta)?)
}
