//! Reading a checkpoint: the file's format, version, card signature and
//! tensor checksum, then the card checked field by field against itself and
//! its tensors (its architecture by the model family, which the caller
//! passes as a [`CheckArchitecture`]), and the network built from its weights.

use std::path::Path;

use anyhow::{Context, Result, bail};
use burn::module::Module;

use super::weights::{self, NamedTensor};
use super::{CARD_KEY, Card, FORMAT, FORMAT_VERSION, check_signature};

/// A card's architecture checked against itself, before any tensor is
/// trusted: its class count and vocabulary size. The model family of the
/// card's `config.model` reads it ([`crate::models::check_architecture`]);
/// the loader takes it as an argument, so that this module names no model.
pub type CheckArchitecture = fn(&Card) -> Result<(usize, usize)>;

/// A loaded checkpoint.
pub struct Checkpoint {
    pub card: Card,
    pub model: Vec<NamedTensor>,
    pub adam: Vec<NamedTensor>,
}

/// Reads and verifies a checkpoint: format, version and checksum.
///
/// # Panics
///
/// If the model families were not installed (`hoi::models::install`):
/// the card holds a config.
pub fn load(file: &Path, check: CheckArchitecture) -> Result<Checkpoint> {
    let bytes = std::fs::read(file)
        .with_context(|| format!("cannot read checkpoint {}", file.display()))?;
    from_bytes(&bytes, file, check)
}

/// [`load`] on bytes already read; `file` names them in errors.
pub fn from_bytes(bytes: &[u8], file: &Path, check: CheckArchitecture) -> Result<Checkpoint> {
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
    check_card(&card, &model, &adam, check).with_context(|| {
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
fn check_card(
    card: &Card,
    model: &[NamedTensor],
    adam: &[NamedTensor],
    check: CheckArchitecture,
) -> Result<()> {
    let (classes, vocabulary) = check(card)?;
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
    use std::collections::BTreeMap;
    use std::path::PathBuf;

    use super::*;
    use crate::checkpoint::{Architecture, CardBase, save, with_card};
    use crate::config::Config;
    use crate::data::Vocabulary;
    use crate::models::ecc::config::EccConfig;
    use crate::models::ecc::network::{EccArchitecture, EccNet};
    use crate::train::optim::Adam;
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

    /// The loader as hoi calls it, with the families' architecture check.
    fn load(file: &Path) -> Result<Checkpoint> {
        super::load(file, crate::models::check_architecture)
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
