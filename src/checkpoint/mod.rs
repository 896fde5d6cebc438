//! Checkpoints: one safetensors file holding the weights (`model.*`), the Adam
//! state (`adam.*`) and, as metadata, a JSON card with everything needed to use
//! the model without its training data: config, architecture, vocabulary, labels,
//! training history, a format version and a checksum of the tensors.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use serde::{Deserialize, Serialize};

use burn::module::Module;

use crate::config::Config;
use crate::data::Vocabulary;
use crate::train::optim::Adam;
use weights::NamedTensor;

pub mod export;
pub mod weights;

/// Bumped when a change would make older readers misread a file. Version 2 added
/// GCN-GRU architectures; version 3 a checksum of the card itself
/// (`card_sha256`, required from 3 on). Older files read as before.
pub const FORMAT_VERSION: u32 = 3;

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

const FORMAT: &str = "hoi-checkpoint";
const CARD_KEY: &str = "hoi";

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
fn check_signature(text: &str, said: &str) -> Result<(), String> {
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
fn card_meta(card: &Card) -> Result<BTreeMap<String, String>> {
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

/// A loaded checkpoint.
pub struct Checkpoint {
    pub card: Card,
    pub model: Vec<NamedTensor>,
    pub adam: Vec<NamedTensor>,
}

/// Where a run keeps its `best` or `last` checkpoint.
pub fn path(run: &Path, which: &str) -> PathBuf {
    run.join("checkpoints").join(format!("{which}.safetensors"))
}

/// The checkpoint a user names with `--run RUN --checkpoint WHICH`: `best` or
/// `last` of the run, or a checkpoint file. Says what is wrong when the run or
/// the checkpoint is not there, before anything is read.
pub fn resolve(run: &Path, which: &str) -> Result<PathBuf> {
    if !matches!(which, "best" | "last") {
        let file = Path::new(which);
        if file.is_file() {
            return Ok(file.to_path_buf());
        }
        bail!("--checkpoint {which}: expected best, last, or a checkpoint file that exists");
    }
    let file = path(run, which);
    if file.is_file() {
        return Ok(file);
    }
    if !run.exists() {
        bail!(
            "--run {}: no such folder (`hoi train --out DIR` writes a run)",
            run.display()
        );
    }
    if !run.join("config.toml").is_file() {
        bail!(
            "--run {}: not a run directory (no config.toml; `hoi train --out DIR` writes one)",
            run.display()
        );
    }
    let other = if which == "best" { "last" } else { "best" };
    if path(run, other).is_file() {
        bail!(
            "{}: the run has no `{which}` checkpoint (it stopped before writing one): try --checkpoint {other}",
            run.display()
        );
    }
    bail!(
        "{}: the run has no checkpoint yet (it stopped before its first epoch ended): continue it with `hoi train --resume {}`",
        run.display(),
        run.display()
    )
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
    adam: &Adam,
    history: &[EpochMetrics],
    best_epoch: Option<usize>,
) -> Result<()> {
    crate::files::write_atomic(file, &encode(base, model, adam, history, best_epoch)?)
}

/// The bytes [`save`] writes: the same for the same state.
pub fn encode<M: Module>(
    base: &CardBase,
    model: &M,
    adam: &Adam,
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
    adam: &Adam,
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
    tensors.extend(adam.state().into_iter().map(|t| NamedTensor {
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
        adam_step: adam.step,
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

/// Reads and verifies a checkpoint: format, version and checksum.
pub fn load(file: &Path) -> Result<Checkpoint> {
    let bytes = std::fs::read(file)
        .with_context(|| format!("cannot read checkpoint {}", file.display()))?;
    from_bytes(&bytes, file)
}

/// [`load`] on bytes already read; `file` names them in errors.
pub fn from_bytes(bytes: &[u8], file: &Path) -> Result<Checkpoint> {
    let (tensors, meta) = weights::from_safetensors(bytes, file)?;
    let Some(text) = meta.get(CARD_KEY) else {
        bail!(
            "{}: a safetensors file, but not a hoi checkpoint (no `{CARD_KEY}` card)",
            file.display()
        );
    };
    let card: Card = serde_json::from_str(text)
        .with_context(|| format!("{}: the checkpoint card is unreadable", file.display()))?;
    if card.format != FORMAT {
        bail!(
            "{}: format {:?}, expected {FORMAT:?}",
            file.display(),
            card.format
        );
    }
    if card.format_version > FORMAT_VERSION {
        bail!(
            "{}: checkpoint format version {} was written by a newer hoi ({}); this hoi reads up to version {FORMAT_VERSION}",
            file.display(),
            card.format_version,
            card.hoi_version
        );
    }
    if card.format_version >= 3 {
        let Some(said) = &card.card_sha256 else {
            bail!(
                "{}: the checkpoint card has no checksum (card_sha256), which format version {} requires: the card was edited or damaged",
                file.display(),
                card.format_version
            );
        };
        if let Err(why) = check_signature(text, said) {
            bail!(
                "{}: card checksum mismatch ({why}): the card was edited or damaged; retrain, or restore the file",
                file.display()
            );
        }
    }
    let digest = weights::digest(&tensors);
    if digest != card.tensors_sha256 {
        bail!(
            "{}: checksum mismatch (tensors hash to {digest}, the card says {}): the file was altered or damaged",
            file.display(),
            card.tensors_sha256
        );
    }
    let (mut model, mut adam) = (Vec::new(), Vec::new());
    for t in tensors {
        if let Some(n) = t.name.strip_prefix("model.") {
            model.push(NamedTensor {
                name: n.to_string(),
                ..t
            });
        } else if let Some(n) = t.name.strip_prefix("adam.") {
            adam.push(NamedTensor {
                name: n.to_string(),
                ..t
            });
        } else {
            bail!("{}: unexpected tensor {:?}", file.display(), t.name);
        }
    }
    check_card(&card, &model, &adam).with_context(|| {
        format!(
            "{}: the checkpoint card does not fit its tensors",
            file.display()
        )
    })?;
    Ok(Checkpoint { card, model, adam })
}

/// The card against itself and its tensors, field by field, before anything
/// trusts it: the checksum covers the tensors, and a card edited by hand (two
/// labels for a three-class head, `steps: 0`, a best epoch past the history)
/// would otherwise give wrong answers silently or panic far from here. The
/// parameter count is checked where a network is built ([`Checkpoint::network`]).
fn check_card(card: &Card, model: &[NamedTensor], adam: &[NamedTensor]) -> Result<()> {
    let (classes, vocabulary) =
        crate::models::family(card.config.model).check_architecture(card)?;
    for (field, names, expected, what) in [
        ("labels", &card.labels, classes, "the classifier's classes"),
        ("objects", &card.objects, vocabulary, "the embedding's rows"),
    ] {
        if names.len() != expected {
            bail!(
                "{field} lists {} names for {expected} {what} (architecture): the card was edited or belongs to other weights",
                names.len()
            );
        }
        let unique: std::collections::HashSet<&String> = names.names().iter().collect();
        if unique.len() != names.len() {
            bail!("{field} names a class twice: {:?}", names.names());
        }
    }
    if card.epoch != card.history.len() {
        bail!(
            "epoch = {} but the history holds {} epochs",
            card.epoch,
            card.history.len()
        );
    }
    if let Some(best) = card.best_epoch
        && (best == 0 || best > card.history.len())
    {
        bail!(
            "best_epoch = {best} is not an epoch of the history (1..={})",
            card.history.len()
        );
    }
    if !(card.temperature.is_finite() && card.temperature > 0.0) {
        bail!(
            "temperature = {}: expected a positive number",
            card.temperature
        );
    }
    // A bound that is not a positive number would let every value through
    // (NaN) or drop every honest one.
    if let Some(b) = card.feature_bound
        && !(b.is_finite() && b > 0.0)
    {
        bail!("feature_bound = {b}: expected a positive number");
    }
    card.config
        .validate()
        .context("the card's config is invalid")?;
    check_optimizer_state(model, adam)
}

/// Adam's moments: each the size of the parameter it belongs to.
fn check_optimizer_state(model: &[NamedTensor], adam: &[NamedTensor]) -> Result<()> {
    let sizes: std::collections::HashMap<&str, usize> = model
        .iter()
        .map(|t| (t.name.as_str(), t.values.len()))
        .collect();
    for t in adam {
        let param = t
            .name
            .strip_prefix("m.")
            .or_else(|| t.name.strip_prefix("v."))
            .unwrap_or(&t.name);
        match sizes.get(param) {
            Some(&n) if n == t.values.len() => {}
            Some(&n) => bail!(
                "optimizer state {:?} holds {} values for a parameter of {n}",
                t.name,
                t.values.len()
            ),
            None => bail!(
                "optimizer state {:?} belongs to no parameter of the model",
                t.name
            ),
        }
    }
    Ok(())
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

impl Checkpoint {
    /// The network `init` builds, with this checkpoint's weights. `needed`
    /// is the parameter count of the card's architecture, held against the
    /// file before `init` allocates anything.
    pub fn network<M: Module>(&self, needed: Result<u128>, init: impl FnOnce() -> M) -> Result<M> {
        self.holds(needed)?;
        weights::assign(init(), &self.model)
    }

    /// The card's architecture must need exactly the parameters the file holds
    /// (checked before a network of that architecture is allocated: the
    /// checksum covers the tensors, not the card).
    fn holds(&self, needed: Result<u128>) -> Result<()> {
        let needed = needed.context("the checkpoint card's architecture is invalid")?;
        let held: u128 = self.model.iter().map(|t| t.values.len() as u128).sum();
        if needed != held {
            bail!(
                "the checkpoint card's architecture needs {needed} parameters, the file holds {held}: the card was altered or belongs to other weights"
            );
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::models::ecc::config::EccConfig;
    use crate::models::ecc::network::{EccArchitecture, EccNet};
    use burn::tensor::Device;

    fn saved(dir: &Path) -> (PathBuf, EccArchitecture) {
        let config = Config::default();
        let arch = EccArchitecture {
            vocabulary_size: 3,
            classes: 2,
            edge_dim: 3,
            ecc: EccConfig {
                embedding_dim: 4,
                widths: vec![3],
                fc: vec![2],
                ..EccConfig::default()
            },
        };
        let objects = Vocabulary::from_names(["book", "face", "cup"]);
        let labels = Vocabulary::from_names(["eat", "read"]);
        let wrapped = Architecture::of(&arch);
        let base = CardBase {
            config: &config,
            architecture: &wrapped,
            objects: &objects,
            labels: &labels,
        };
        let net = EccNet::init(&arch, 1, &Device::flex());
        let file = dir.join("c.safetensors");
        save(&file, &base, &net, &Adam::new(1e-3, 0.0), &[], None).unwrap();
        (file, arch)
    }

    /// `file` with the card's value at `path` replaced and the card re-signed,
    /// as a tool that rewrites cards would (written beside it).
    fn resigned(file: &Path, path: &str, value: serde_json::Value) -> PathBuf {
        let bytes = std::fs::read(file).unwrap();
        let (_, meta) = weights::from_safetensors(&bytes, file).unwrap();
        let mut card: serde_json::Value = serde_json::from_str(&meta[CARD_KEY]).unwrap();
        match card.pointer_mut(path) {
            Some(v) => *v = value,
            // A top-level field the card leaves out (`feature_bound`).
            None => {
                card[&path[1..]] = value;
            }
        }
        let edited = file.with_file_name("edited.safetensors");
        std::fs::write(&edited, with_card(&bytes, file, &card.to_string()).unwrap()).unwrap();
        edited
    }

    fn error_of(file: &Path) -> String {
        format!("{:#}", load(file).err().expect("the load must fail"))
    }

    #[test]
    fn round_trip_gives_the_same_network() {
        let dir = crate::testutil::tempdir();
        let (file, arch) = saved(dir.path());
        let ck = load(&file).unwrap();
        let net = EccNet::from_checkpoint(&ck, &Device::flex()).unwrap();
        let original = EccNet::init(&arch, 1, &Device::flex());
        assert_eq!(weights::collect(&net), weights::collect(&original));
    }

    #[test]
    fn truncated_altered_and_foreign_files_are_refused() {
        let dir = crate::testutil::tempdir();
        let (file, _) = saved(dir.path());
        let bytes = std::fs::read(&file).unwrap();
        std::fs::write(&file, &bytes[..bytes.len() - 7]).unwrap();
        assert!(
            error_of(&file).contains("truncated or corrupt"),
            "{}",
            error_of(&file)
        );
        let mut altered = bytes.clone();
        let last = altered.len() - 2;
        altered[last] ^= 0x40;
        std::fs::write(&file, &altered).unwrap();
        assert!(
            error_of(&file).contains("checksum mismatch"),
            "{}",
            error_of(&file)
        );
        std::fs::write(&file, b"not a checkpoint at all").unwrap();
        assert!(error_of(&file).contains("not a readable safetensors file"));
        let one = NamedTensor {
            name: "w".into(),
            shape: vec![1],
            values: vec![1.0],
        };
        let plain =
            weights::to_safetensors(&[one], BTreeMap::from([("format".into(), "pt".into())]))
                .unwrap();
        std::fs::write(&file, plain).unwrap();
        assert!(
            error_of(&file).contains("not a hoi checkpoint"),
            "{}",
            error_of(&file)
        );
    }

    #[test]
    fn newer_format_version_is_refused() {
        let dir = crate::testutil::tempdir();
        let (file, _) = saved(dir.path());
        let (tensors, mut meta) =
            weights::from_safetensors(&std::fs::read(&file).unwrap(), &file).unwrap();
        let mut card: serde_json::Value = serde_json::from_str(&meta[CARD_KEY]).unwrap();
        card["format_version"] = (FORMAT_VERSION + 1).into();
        meta.insert(CARD_KEY.into(), card.to_string());
        std::fs::write(&file, weights::to_safetensors(&tensors, meta).unwrap()).unwrap();
        assert!(
            error_of(&file).contains("written by a newer hoi"),
            "{}",
            error_of(&file)
        );
    }

    /// Found by the `checkpoint` fuzzer: the checksum covers the tensors, not
    /// the card, so a card can claim any architecture. A dropout of 5 made
    /// burn panic; widths of 2^40 would allocate terabytes.
    #[test]
    fn a_card_that_lies_about_its_architecture_is_refused() {
        let dir = crate::testutil::tempdir();
        let (file, _) = saved(dir.path());
        let edit = |path: &str, value: serde_json::Value| {
            let ck = load(&resigned(&file, path, value)).unwrap();
            format!(
                "{:#}",
                EccNet::from_checkpoint(&ck, &Device::flex()).unwrap_err()
            )
        };
        let e = edit("/architecture/ecc/dropout", 5.0.into());
        assert!(
            e.contains("ecc.dropout = 5: expected 0 <= value < 1"),
            "{e}"
        );
        let e = edit("/architecture/ecc/widths", serde_json::json!([1u64 << 40]));
        assert!(e.contains("ecc.widths = 1099511627776"), "{e}");
        let e = edit("/architecture/ecc/widths", serde_json::json!([5]));
        assert!(e.contains("parameters, the file holds"), "{e}");
    }

    /// Card fields a hand edit can break, each refused at load with its name
    /// (before: two labels for a three-class head printed two probability
    /// columns above rows of three; `steps: 0` underflowed in the tracker).
    #[test]
    fn an_edited_card_is_refused_field_by_field() {
        let dir = crate::testutil::tempdir();
        let (file, _) = saved(dir.path());
        // Each edit re-signed, as a tool that rewrites cards would: the field
        // checks behind the checksum are what refuses it.
        let edit = |path: &str, value: serde_json::Value| error_of(&resigned(&file, path, value));
        // Not re-signed: the checksum refuses it first.
        let (tensors, mut meta) =
            weights::from_safetensors(&std::fs::read(&file).unwrap(), &file).unwrap();
        let mut card: serde_json::Value = serde_json::from_str(&meta[CARD_KEY]).unwrap();
        card["labels"] = serde_json::json!(["drink", "read"]);
        meta.insert(CARD_KEY.into(), card.to_string());
        let unsigned = dir.path().join("unsigned.safetensors");
        std::fs::write(&unsigned, weights::to_safetensors(&tensors, meta).unwrap()).unwrap();
        assert!(
            error_of(&unsigned).contains("card checksum mismatch"),
            "{}",
            error_of(&unsigned)
        );
        for (path, value, expected) in [
            (
                "/labels",
                serde_json::json!(["eat"]),
                "labels lists 1 names for 2 the classifier's classes",
            ),
            (
                "/objects",
                serde_json::json!(["a", "b", "c", "d"]),
                "objects lists 4 names for 3 the embedding's rows",
            ),
            (
                "/labels",
                serde_json::json!(["eat", "eat"]),
                "labels names a class twice",
            ),
            (
                "/best_epoch",
                serde_json::json!(3),
                "best_epoch = 3 is not an epoch of the history (1..=0)",
            ),
            (
                "/epoch",
                serde_json::json!(2),
                "epoch = 2 but the history holds 0 epochs",
            ),
            (
                "/temperature",
                serde_json::json!(0.0),
                "temperature = 0: expected a positive number",
            ),
            (
                "/feature_bound",
                serde_json::json!(-1.0),
                "feature_bound = -1: expected a positive number",
            ),
            (
                "/config/data/test_fraction",
                serde_json::json!(1.5),
                "data.test_fraction = 1.5 is out of range",
            ),
        ] {
            let e = edit(path, value);
            assert!(
                e.contains("the checkpoint card does not fit its tensors") && e.contains(expected),
                "{path}: {e}"
            );
        }
    }

    #[test]
    fn weights_of_another_architecture_do_not_load() {
        let dir = crate::testutil::tempdir();
        let (file, mut arch) = saved(dir.path());
        let ck = load(&file).unwrap();
        arch.vocabulary_size = 5;
        let other = EccNet::init(&arch, 0, &Device::flex());
        let e = format!("{:#}", weights::assign(other, &ck.model).unwrap_err());
        assert!(
            e.contains("\"embedding\" has shape [3, 4], the model expects [5, 4]"),
            "{e}"
        );
    }
}
