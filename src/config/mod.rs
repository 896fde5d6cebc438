//! The run configuration: one TOML file, every key documented in
//! [`schema`] (`hoi config schema`, and the README's reference made from it),
//! each overridable with `--set section.key=value`.
//!
//! Unknown keys are rejected (serde's `deny_unknown_fields` names the key and the
//! valid ones), and [`Config::validate`] rejects out-of-range values before any
//! work starts, naming the key.

pub mod ros2;
pub mod schema;
pub mod sections;
pub mod smoothing;

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use serde::{Deserialize, Serialize};

use crate::data::Limits;
use crate::data::augment::Removal;
use crate::data::camera::{Camera, CameraConfig};

/// Which network a run trains: the name of one family of
/// [`crate::models::FAMILIES`] (`model = "ecc"`), checked against that list
/// when a config or a card is read, so that a new family needs no variant
/// here. It reads, writes and prints as the enum it replaced did (serde's
/// unit variants, `Debug` as `GcnGru`), so configs, cards and messages are
/// unchanged.
#[derive(Clone, Copy, PartialEq, Eq)]
pub struct ModelKind(&'static str);

impl ModelKind {
    /// The kind of the family that calls itself `name`, if there is one.
    pub fn named(name: &str) -> Option<Self> {
        crate::models::FAMILIES
            .iter()
            .map(|f| f.name())
            .find(|n| *n == name)
            .map(ModelKind)
    }

    /// The kind of a family, by its own name (no check: the family is the list's).
    pub(crate) const fn of_family(name: &'static str) -> Self {
        ModelKind(name)
    }

    /// As configs and cards write it: `ecc`, `gcn-gru`, …
    pub fn name(self) -> &'static str {
        self.0
    }

    /// Every family's name, in the order of [`crate::models::FAMILIES`]:
    /// serde's list of variants, which its error names.
    fn names() -> &'static [&'static str] {
        static NAMES: std::sync::LazyLock<Vec<&'static str>> =
            std::sync::LazyLock::new(|| crate::models::FAMILIES.iter().map(|f| f.name()).collect());
        &NAMES
    }
}

impl std::fmt::Debug for ModelKind {
    /// `GcnGru` for `gcn-gru`, as the enum's derived `Debug` printed it
    /// (`hoi ablate`'s refusal shows it).
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        for word in self.0.split('-') {
            let mut chars = word.chars();
            if let Some(first) = chars.next() {
                write!(f, "{}{}", first.to_ascii_uppercase(), chars.as_str())?;
            }
        }
        Ok(())
    }
}

impl Serialize for ModelKind {
    fn serialize<S: serde::Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        let index = Self::names().iter().position(|n| *n == self.0);
        serializer.serialize_unit_variant("ModelKind", index.unwrap_or(0) as u32, self.0)
    }
}

impl<'de> Deserialize<'de> for ModelKind {
    /// As serde derives it for a unit-only enum, so that every format reads
    /// the same values and words its errors the same way (`unknown variant
    /// `x`, expected one of `ecc`, `gcn-gru`, `gat``).
    fn deserialize<D: serde::Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        use serde::de::{self, EnumAccess, VariantAccess};

        struct Name(ModelKind);
        impl<'de> Deserialize<'de> for Name {
            fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
                struct V;
                impl de::Visitor<'_> for V {
                    type Value = Name;
                    fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                        f.write_str("variant identifier")
                    }
                    fn visit_str<E: de::Error>(self, v: &str) -> Result<Name, E> {
                        ModelKind::named(v)
                            .map(Name)
                            .ok_or_else(|| E::unknown_variant(v, ModelKind::names()))
                    }
                }
                d.deserialize_identifier(V)
            }
        }

        struct Kind;
        impl<'de> de::Visitor<'de> for Kind {
            type Value = ModelKind;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str("enum ModelKind")
            }
            fn visit_enum<A: EnumAccess<'de>>(self, data: A) -> Result<ModelKind, A::Error> {
                let (Name(kind), variant) = data.variant::<Name>()?;
                variant.unit_variant()?;
                Ok(kind)
            }
        }
        deserializer.deserialize_enum("ModelKind", Self::names(), Kind)
    }
}

/// How samples are divided into train / validation / test (`data.split`).
/// Frames of one recording are near copies of each other, so a split that puts
/// neighbours on both sides measures memory, not recognition.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum SplitRule {
    /// `time` for a wide folder (its rows are consecutive frames), `group` for
    /// a file with a `group` column, `sample` otherwise.
    #[default]
    Auto,
    /// Whole samples at random: right when samples are independent episodes.
    Sample,
    /// Whole groups (recordings, sessions) at random, stratified by label.
    Group,
    /// Within each group, contiguous blocks in recording order (train, then
    /// validation, then test), `data.split_gap` samples left out after each border.
    Time,
}

// Where configs and flags name it (`train.device`, `--device`); it lives
// with the backend selection it chooses.
pub use crate::device::Backend;

/// A run's whole configuration. Each model family's section(s) live in the
/// family's folder and are reached with [`Config::section`]; the rest are
/// the pipeline's own.
///
/// Written as its fields in this order, the families' sections after
/// `[graph]` (see the `Serialize` impl below); read the same way, an
/// unknown key an error.
#[derive(Debug, Clone, PartialEq)]
pub struct Config {
    /// The network to train.
    pub model: ModelKind,
    /// Seeds the split, the initial weights, shuffling and dropout.
    pub seed: u64,
    pub data: DataConfig,
    pub graph: GraphConfig,
    /// `[ecc]`, `[gcn]` … : each family's, typed by the family.
    pub(crate) sections: sections::Sections,
    pub train: TrainConfig,
    pub augment: AugmentConfig,
    pub confidence: ConfidenceConfig,
    /// Temporal smoothing of a stream's answers per track; left out of a
    /// run's card while it is the default, so runs without it are unchanged.
    pub smoothing: smoothing::SmoothingConfig,
    /// Pinhole intrinsics (and camera-to-world transform) for rows given as
    /// `u, v, depth`.
    pub camera: Option<CameraConfig>,
    /// Topics, QoS, class names and frame of the ROS 2 commands.
    pub ros2: ros2::Ros2Config,
}

impl Config {
    /// A family's section, typed: `config.section::<EccConfig>()`.
    ///
    /// Panics if no family lists a section of type `T` (a family reads the
    /// sections it lists in [`crate::models::Family::sections`]).
    pub fn section<T: 'static>(&self) -> &T {
        self.sections.get::<T>().unwrap_or_else(|| {
            panic!(
                "no family lists a section of {}",
                std::any::type_name::<T>()
            )
        })
    }

    /// The section, to change it.
    pub fn section_mut<T: 'static>(&mut self) -> &mut T {
        self.sections.get_mut::<T>().unwrap_or_else(|| {
            panic!(
                "no family lists a section of {}",
                std::any::type_name::<T>()
            )
        })
    }
}

impl Serialize for Config {
    fn serialize<S: serde::Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        use serde::ser::SerializeStruct;
        let mut s = serializer.serialize_struct("Config", 16)?;
        s.serialize_field("model", &self.model)?;
        s.serialize_field("seed", &self.seed)?;
        s.serialize_field("data", &self.data)?;
        s.serialize_field("graph", &self.graph)?;
        for (name, section) in self.sections.written() {
            s.serialize_field(name, section)?;
        }
        s.serialize_field("train", &self.train)?;
        s.serialize_field("augment", &self.augment)?;
        s.serialize_field("confidence", &self.confidence)?;
        if self.smoothing.is_default() {
            s.skip_field("smoothing")?;
        } else {
            s.serialize_field("smoothing", &self.smoothing)?;
        }
        match &self.camera {
            Some(camera) => s.serialize_field("camera", camera)?,
            None => s.skip_field("camera")?,
        }
        s.serialize_field("ros2", &self.ros2)?;
        s.end()
    }
}

impl<'de> Deserialize<'de> for Config {
    /// Key by key, each absent one at its default; a family's section
    /// through the family's type ([`sections::SectionSpec`]).
    fn deserialize<D: serde::Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        struct Fields;
        impl<'de> serde::de::Visitor<'de> for Fields {
            type Value = Config;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str("a config table")
            }
            fn visit_map<A: serde::de::MapAccess<'de>>(
                self,
                mut map: A,
            ) -> Result<Config, A::Error> {
                let mut c = Config::default();
                while let Some(key) = map.next_key::<String>()? {
                    match key.as_str() {
                        "model" => c.model = map.next_value()?,
                        "seed" => c.seed = map.next_value()?,
                        "data" => c.data = map.next_value()?,
                        "graph" => c.graph = map.next_value()?,
                        "train" => c.train = map.next_value()?,
                        "augment" => c.augment = map.next_value()?,
                        "confidence" => c.confidence = map.next_value()?,
                        "smoothing" => c.smoothing = map.next_value()?,
                        "camera" => c.camera = map.next_value()?,
                        "ros2" => c.ros2 = map.next_value()?,
                        other => match sections::Sections::spec_named(other) {
                            Some(spec) => c.sections.read(spec, &mut map)?,
                            None => {
                                return Err(serde::de::Error::unknown_field(other, known_keys()));
                            }
                        },
                    }
                }
                Ok(c)
            }
        }
        deserializer.deserialize_map(Fields)
    }
}

/// The top-level keys a config may have, for serde's unknown-key error.
fn known_keys() -> &'static [&'static str] {
    static KEYS: std::sync::LazyLock<Vec<&'static str>> = std::sync::LazyLock::new(|| {
        let mut keys = vec!["model", "seed", "data", "graph"];
        keys.extend(sections::specs().map(|s| s.name));
        keys.extend([
            "train",
            "augment",
            "confidence",
            "smoothing",
            "camera",
            "ros2",
        ]);
        keys
    });
    &KEYS
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DataConfig {
    /// Training data: a canonical CSV file or a folder in the seed's wide format.
    pub path: Option<PathBuf>,
    /// Separate test data; when set, `test_fraction` is ignored.
    pub test_path: Option<PathBuf>,
    /// Fraction of the samples held out for the final test report.
    pub test_fraction: f64,
    /// Fraction of the remaining (non-test) samples used for validation.
    pub val_fraction: f64,
    /// Graphs with fewer nodes are a data error.
    pub min_nodes: usize,
    /// Graphs with more nodes are a limit error (protects memory: padding is N²).
    pub max_nodes: usize,
    /// A node with |x|, |y| or |z| above this many metres is a data error in a
    /// file and a skipped graph in a live stream (`data::room`).
    pub max_position: f32,
    /// A longer line of input is a limit error (the CSV parser holds a whole line).
    pub max_line_bytes: usize,
    /// A loaded file with more rows is a limit error: a dataset is held in memory,
    /// up to about 500 bytes a row (measured with 2-node graphs: 4 million rows
    /// took 2.0 GB). `hoi infer` on stdin streams instead.
    pub max_rows: usize,
    /// A canonical row whose `confidence` is below this is dropped (a missed or
    /// unsure keypoint is no node, never a point at the origin). Rows without a
    /// confidence are always read.
    pub min_keypoint_confidence: f64,
    /// At eval / infer time, an object class not seen in training is an error unless
    /// this names a training class to map it to.
    pub unknown_object: Option<String>,
    /// The human's class: augmentation never removes it.
    pub anchor: String,
    /// How samples are divided ([`SplitRule`]).
    pub split: SplitRule,
    /// In a `time` split, the samples (scenes) left out after each border
    /// between blocks, so that no two neighbouring frames sit on two sides.
    pub split_gap: usize,
    /// Cross-validation (`hoi cv` sets these): with `folds` = K ≥ 2, the test
    /// side is fold `fold` of K (by the split rule's units), the other folds
    /// train, `val_fraction` of their units held out for validation; 0 = an
    /// ordinary split by the fractions.
    pub folds: usize,
    pub fold: usize,
}

impl Default for DataConfig {
    fn default() -> Self {
        Self {
            path: None,
            test_path: None,
            test_fraction: 0.2,
            val_fraction: 0.1,
            min_nodes: 2,
            // The reader's own defaults (a test holds `limits()` to them).
            max_nodes: Limits::default().max_nodes,
            max_position: Limits::default().max_position,
            max_line_bytes: Limits::default().max_line_bytes,
            max_rows: Limits::default().max_rows,
            min_keypoint_confidence: 0.3,
            unknown_object: None,
            anchor: "face".into(),
            split: SplitRule::Auto,
            split_gap: 2,
            folds: 0,
            fold: 0,
        }
    }
}

#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GraphConfig {
    /// Append the Euclidean distance to each edge's relative position vector.
    pub edge_distance: bool,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TrainConfig {
    pub epochs: usize,
    pub batch_size: usize,
    pub learning_rate: f64,
    pub weight_decay: f64,
    /// Reshuffle the training graphs every epoch.
    pub shuffle: bool,
    pub device: Backend,
    /// `adam` (weight decay added to the gradient, PyTorch's Adam) or `adamw`
    /// (decoupled: the weights shrink by lr × weight_decay each step).
    pub optimizer: Optimizer,
    /// The learning rate over epochs (see `train::controls::learning_rate`).
    pub schedule: Schedule,
    /// Epochs of linear warm-up (1/w, 2/w, … of the rate) before the schedule.
    pub warmup_epochs: usize,
    /// `step`: the rate is multiplied by `step_gamma` every `step_epochs`.
    pub step_epochs: usize,
    pub step_gamma: f64,
    /// `cosine`: the rate the schedule ends at.
    pub min_learning_rate: f64,
    /// Scale the gradient down to this global L2 norm when above it (0 = off).
    pub gradient_clip_norm: f64,
    /// What picks `best` and what early stopping watches.
    pub monitor: Monitor,
    /// Whether `monitor` is better higher or lower (`auto`: lower for the
    /// loss, higher for the others).
    pub mode: MonitorMode,
    /// Stop after this many epochs without an improvement of the monitored
    /// metric by more than `min_delta` (0 = never stop early).
    pub patience: usize,
    pub min_delta: f64,
    /// Weights of the classes in the loss: `none`, `balanced` (n / (classes ×
    /// n_class) on the training split) or a table `{ label = weight }`.
    pub class_weights: ClassWeights,
    /// Keep the checkpoints of the k best epochs by `monitor`
    /// (`checkpoints/epoch-NNNN.safetensors`) besides `best` and `last`
    /// (1 = `best` only).
    pub save_top_k: usize,
    /// Train with the model's hand-written forward and backward pass on the
    /// CPU where the architecture allows (`models::ecc::fused`,
    /// `models::gcn_gru::fused`); false: burn's autodiff, as on the GPU.
    pub fused: bool,
}

impl Default for TrainConfig {
    fn default() -> Self {
        Self {
            epochs: 100,
            batch_size: 1000,
            learning_rate: 1e-3,
            weight_decay: 0.0,
            shuffle: true,
            device: Backend::Flex,
            optimizer: Optimizer::Adam,
            schedule: Schedule::Constant,
            warmup_epochs: 0,
            step_epochs: 30,
            step_gamma: 0.1,
            min_learning_rate: 0.0,
            gradient_clip_norm: 0.0,
            monitor: Monitor::ValAcc,
            mode: MonitorMode::Auto,
            patience: 0,
            min_delta: 0.0,
            class_weights: ClassWeights::default(),
            save_top_k: 1,
            fused: true,
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Optimizer {
    Adam,
    Adamw,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Schedule {
    Constant,
    Step,
    Cosine,
}

/// A validation metric; loss is better lower, the others higher.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Monitor {
    ValLoss,
    ValAcc,
    ValMacroF1,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum MonitorMode {
    Auto,
    Min,
    Max,
}

impl Monitor {
    /// Its name in the config and in `metrics.csv`.
    pub fn name(self) -> &'static str {
        match self {
            Self::ValLoss => "val_loss",
            Self::ValAcc => "val_acc",
            Self::ValMacroF1 => "val_macro_f1",
        }
    }
}

/// How the loss weighs the classes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum ClassWeights {
    /// `none` or `balanced`.
    Rule(WeightRule),
    /// A weight per label (labels left out weigh 1).
    Table(std::collections::BTreeMap<String, f64>),
}

impl Default for ClassWeights {
    fn default() -> Self {
        Self::Rule(WeightRule::None)
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum WeightRule {
    None,
    Balanced,
}

/// Training-time removal of objects, as if the camera had missed them.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct AugmentConfig {
    /// Each removable object of a training graph is dropped with this
    /// probability, afresh every epoch (never below data.min_nodes, never the anchor).
    pub remove_probability: f64,
    /// Classes that may be removed; empty = every class but the anchor.
    pub removable: Vec<String>,
}

/// When to answer `unknown` instead of guessing.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ConfidenceConfig {
    /// `infer` answers `unknown` when the top probability is below this (0 = never).
    pub threshold: f64,
    /// Fit a temperature on the validation split after training (temperature
    /// scaling) and apply it to every probability; stored in the checkpoint.
    pub calibrate: bool,
}

/// ECC, the homecare seed's network, where a config names none.
fn default_model() -> ModelKind {
    ModelKind::of_family("ecc")
}

impl Default for Config {
    fn default() -> Self {
        Self {
            model: default_model(),
            seed: 0,
            data: DataConfig::default(),
            graph: GraphConfig::default(),
            sections: sections::Sections::defaults(),
            train: TrainConfig::default(),
            augment: AugmentConfig::default(),
            confidence: ConfidenceConfig::default(),
            smoothing: Default::default(),
            camera: None,
            ros2: ros2::Ros2Config::default(),
        }
    }
}

/// A value of the wrong type, named by its key (`train.epochs: expected a whole
/// number, found string "two" (line 2)`), where the error points at one.
fn type_error(text: &str, e: &toml::de::Error) -> anyhow::Error {
    let plain = e.message().to_string();
    let Some(span) = e.span() else {
        return anyhow::anyhow!("{e}");
    };
    let line_no = text[..span.start.min(text.len())].matches('\n').count();
    let lines: Vec<&str> = text.lines().collect();
    let Some((key, _)) = lines.get(line_no).and_then(|l| l.split_once('=')) else {
        return anyhow::anyhow!("{e}");
    };
    let table = lines[..line_no]
        .iter()
        .rev()
        .map(|l| l.trim())
        .find(|l| l.starts_with('[') && l.ends_with(']'))
        .map(|l| l.trim_matches(|c| c == '[' || c == ']').trim());
    let key = key.trim().trim_matches('"');
    let name = table.map_or(key.to_string(), |t| format!("{t}.{key}"));
    let wanted = [
        ("expected usize", "expected a whole number of 0 or more"),
        ("expected u64", "expected a whole number of 0 or more"),
        ("expected u32", "expected a whole number of 0 or more"),
        ("expected u16", "expected a whole number of 0 or more"),
        ("expected f64", "expected a number"),
        ("expected f32", "expected a number"),
        ("expected a boolean", "expected true or false"),
        (
            "untagged enum ClassWeights",
            "expected \"none\", \"balanced\" or a table {label = weight}",
        ),
    ];
    // A whole section given a value (`--set train=3`).
    if let Some(rest) = plain.strip_prefix("invalid type: ")
        && let Some((found, wanted_struct)) = rest.split_once(", expected struct ")
        && wanted_struct.ends_with("Config")
    {
        return anyhow::anyhow!(
            "{name}: is a section of keys (`[{name}]`, or --set {name}.KEY=VALUE), found {found} (line {})",
            line_no + 1
        );
    }
    // Counts whose range starts at 1 say so already for a negative value.
    const AT_LEAST_ONE: &[&str] = &[
        "data.min_nodes",
        "data.max_rows",
        "data.max_line_bytes",
        "train.epochs",
        "train.batch_size",
        "train.step_epochs",
        "train.save_top_k",
    ];
    let counts_from_one = AT_LEAST_ONE.contains(&name.as_str())
        || sections::specs().any(|spec| spec.counts.contains(&name.as_str()));
    let whole = if counts_from_one {
        "expected a whole number of at least 1"
    } else {
        "expected a whole number of 0 or more"
    };
    let wanted = wanted.map(|(serde, human)| {
        if human.starts_with("expected a whole number") {
            (serde, whole)
        } else {
            (serde, human)
        }
    });
    let message = wanted
        .iter()
        .find(|(serde, _)| plain.contains(serde))
        .map_or(plain.clone(), |(serde, human)| {
            let found = plain
                .strip_prefix("invalid type: ")
                .or_else(|| plain.strip_prefix("invalid value: "))
                .and_then(|r| r.split_once(", ").map(|(f, _)| f.to_string()));
            match found {
                Some(f) => format!("{human}, found {f}"),
                // serde's "data did not match any variant of untagged enum …"
                None if serde.starts_with("untagged") => human.to_string(),
                None => plain.replace(serde, human),
            }
        });
    anyhow::anyhow!("{name}: {message} (line {})", line_no + 1)
}

impl Config {
    /// Reads and validates a config file. Relative data paths are resolved against
    /// the current directory, as a user typing them would expect.
    pub fn load(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path)
            .with_context(|| format!("cannot read config {}", path.display()))?;
        Self::parse(&text).with_context(|| format!("invalid config {}", path.display()))
    }

    pub fn parse(text: &str) -> Result<Self> {
        let config = Self::parse_unvalidated(text)?;
        config.validate()?;
        Ok(config)
    }

    /// Keys and types, without the ranges.
    fn parse_unvalidated(text: &str) -> Result<Self> {
        let value: toml::Table = toml::from_str(text).map_err(|e| anyhow::anyhow!("{e}"))?;
        check_keys(&value)?;
        // The families' sections read first straight from the text, so that
        // a wrong value in one is named by its key and line (read through
        // the `dyn` seam of the whole config's reader, it would point at
        // its table).
        let sections = sections::Sections::from_text(text).map_err(|e| type_error(text, &e))?;
        let mut config: Config = toml::from_str(text).map_err(|e| type_error(text, &e))?;
        config.sections = sections;
        Ok(config)
    }

    /// The config of `path` (the defaults without one) with each `--set
    /// KEY=VALUE` applied, checked like a file (unknown keys with the closest
    /// one, types, ranges).
    pub fn resolve(path: Option<&Path>, sets: &[String]) -> Result<Self> {
        let config = match path {
            Some(p) => Self::load(p)?,
            None => Self::default(),
        };
        config.with_sets(sets)
    }

    /// This config with each `KEY=VALUE` of `sets` applied: VALUE is read as
    /// TOML (`3e-4`, `[32, 64]`, `true`, `"text"`), and as a string where it
    /// is not TOML (`data.path=datasets/x.csv`).
    pub fn with_sets(self, sets: &[String]) -> Result<Self> {
        if sets.is_empty() {
            return Ok(self);
        }
        let mut table = toml::Table::try_from(&self).expect("a Config always serialises");
        for set in sets {
            let Some((key, text)) = set.split_once('=') else {
                bail!(
                    "--set {set:?}: expected KEY=VALUE, for example --set train.learning_rate=3e-4"
                );
            };
            let key = key.trim();
            if key.is_empty() {
                bail!(
                    "--set {set:?}: the key is empty: expected KEY=VALUE, for example --set train.epochs=3"
                );
            }
            // A bare key that is a key of one section: `epochs` for `train.epochs`.
            if !key.contains('.') && !table.contains_key(key) {
                let within: Vec<&str> = schema::keys()
                    .map(|k| k.name)
                    .filter(|n| n.rsplit_once('.').is_some_and(|(_, last)| last == key))
                    .collect();
                if !within.is_empty() {
                    bail!(
                        "--set {set}: `{key}` is not a top-level key; did you mean {}?",
                        within
                            .iter()
                            .map(|n| format!("--set {n}={text}"))
                            .collect::<Vec<_>>()
                            .join(" or ")
                    );
                }
            }
            let parsed = toml::from_str::<toml::Table>(&format!("v = {text}"))
                .ok()
                .and_then(|mut t| t.remove("v"));
            let digits = text.trim().trim_start_matches(['-', '+']);
            if parsed.is_none() && !digits.is_empty() && digits.bytes().all(|b| b.is_ascii_digit())
            {
                bail!(
                    "--set {set}: {} is too large a number (at most {})",
                    text.trim(),
                    i64::MAX
                );
            }
            let value = parsed.unwrap_or_else(|| toml::Value::String(text.to_string()));
            let (section, name) = match key.split_once('.') {
                Some((section, name)) => (Some(section), name),
                None => (None, key),
            };
            let target = match section {
                Some(section) => table
                    .entry(section)
                    .or_insert_with(|| toml::Value::Table(toml::Table::new()))
                    .as_table_mut()
                    .with_context(|| format!("--set {set}: `{section}` is not a section"))?,
                None => &mut table,
            };
            target.insert(name.to_string(), value);
            // Keys and types one at a time, so that the error names the --set at
            // fault; the ranges once at the end, as a file's (a rule between two
            // keys must not depend on the order of the flags).
            let text = toml::to_string(&table).expect("a TOML table serialises");
            Self::parse_unvalidated(&text).map_err(|e| {
                let message = e.to_string();
                let message = message.split(" (line ").next().unwrap_or(&message);
                anyhow::anyhow!("--set {set}: {message}")
            })?;
        }
        Self::parse(&toml::to_string(&table).expect("a TOML table serialises"))
            .map_err(|e| anyhow::anyhow!("with --set {}: {e}", sets.join(" --set ")))
    }

    pub fn to_toml(&self) -> String {
        toml::to_string_pretty(self).expect("a Config always serialises")
    }

    /// A data file or wide folder, read as this config says: its camera lifts
    /// pixel rows and its `[data]` limits bound what is held. Training, eval,
    /// infer, explain and augment all read data this one way.
    pub fn load_data(
        &self,
        path: &Path,
        labels: crate::data::LabelPolicy,
    ) -> Result<crate::data::Dataset> {
        let camera = self.camera()?;
        crate::data::load(path, labels, camera.as_ref(), self.data.limits())
    }

    /// Which objects augmentation may remove (`data.anchor`,
    /// `augment.removable`, `data.min_nodes`).
    pub fn removal(&self) -> Removal {
        Removal {
            anchor: self.data.anchor.clone(),
            removable: self.augment.removable.clone(),
            min_nodes: self.data.min_nodes,
        }
    }

    /// The camera that lifts `u, v, depth` rows, if the config has one.
    pub fn camera(&self) -> Result<Option<Camera>> {
        self.camera.as_ref().map(Camera::new).transpose()
    }

    /// Rejects values no run could use, naming the key.
    pub fn validate(&self) -> Result<()> {
        self.camera()?;
        self.data.validate()?;
        if !(0.0..1.0).contains(&self.augment.remove_probability) {
            bail!(
                "augment.remove_probability = {} is out of range: expected 0 <= value < 1",
                self.augment.remove_probability
            );
        }
        if !(0.0..=1.0).contains(&self.confidence.threshold) {
            bail!(
                "confidence.threshold = {} is out of range: expected 0 <= value <= 1",
                self.confidence.threshold
            );
        }
        // Every family's section, whichever model runs: a wrong value is
        // wrong before it matters.
        for family in crate::models::FAMILIES {
            family.validate_config(self)?;
        }
        self.ros2.validate()?;
        self.smoothing.validate()?;
        self.train.validate()
    }
}

impl DataConfig {
    /// What one read may take in, as `[data]` says.
    pub fn limits(&self) -> Limits {
        Limits {
            max_line_bytes: self.max_line_bytes,
            max_rows: self.max_rows,
            max_nodes: self.max_nodes,
            max_position: self.max_position,
            min_confidence: self.min_keypoint_confidence as f32,
        }
    }

    /// The `[data]` ranges and how its split settings fit together.
    fn validate(&self) -> Result<()> {
        if !(0.0..1.0).contains(&self.test_fraction) {
            bail!(
                "data.test_fraction = {} is out of range: expected 0 <= value < 1",
                self.test_fraction
            );
        }
        if self.folds == 1 || (self.folds > 0 && self.fold >= self.folds) {
            bail!(
                "data.folds = {}, data.fold = {}: expected folds >= 2 and 0 <= fold < folds (or folds = 0)",
                self.folds,
                self.fold
            );
        }
        if self.folds > 0 && self.test_path.is_some() {
            bail!(
                "data.folds: cross-validation tests on its own folds; leave data.test_path unset"
            );
        }
        if !(0.0..1.0).contains(&self.val_fraction) {
            bail!(
                "data.val_fraction = {} is out of range: expected 0 <= value < 1",
                self.val_fraction
            );
        }
        if self.max_line_bytes < 1 || self.max_rows < 1 {
            bail!(
                "data.max_line_bytes = {} and data.max_rows = {}: expected both at least 1",
                self.max_line_bytes,
                self.max_rows
            );
        }
        if self.min_nodes < 1 {
            bail!("data.min_nodes = 0 is out of range: expected at least 1");
        }
        if self.max_nodes < self.min_nodes {
            bail!(
                "data.max_nodes = {} is below data.min_nodes = {}",
                self.max_nodes,
                self.min_nodes
            );
        }
        if !(0.0..=1.0).contains(&self.min_keypoint_confidence) {
            bail!(
                "data.min_keypoint_confidence = {} is out of range: expected 0 to 1 (0: keep every row)",
                self.min_keypoint_confidence
            );
        }
        if self.max_position.is_nan() || self.max_position <= 0.0 {
            bail!(
                "data.max_position = {} is out of range: expected metres above 0 (inf: no bound)",
                self.max_position
            );
        }
        Ok(())
    }
}

impl TrainConfig {
    /// The `[train]` counts and rates.
    fn validate(&self) -> Result<()> {
        if self.epochs == 0 {
            bail!("train.epochs = 0 is out of range: expected at least 1");
        }
        if self.batch_size == 0 {
            bail!("train.batch_size = 0 is out of range: expected at least 1");
        }
        if !(self.learning_rate.is_finite() && self.learning_rate > 0.0) {
            bail!(
                "train.learning_rate = {} is out of range: expected a positive number",
                self.learning_rate
            );
        }
        if !(self.weight_decay.is_finite() && self.weight_decay >= 0.0) {
            bail!(
                "train.weight_decay = {} is out of range: expected 0 or more",
                self.weight_decay
            );
        }
        if self.warmup_epochs >= self.epochs && self.warmup_epochs > 0 {
            bail!(
                "train.warmup_epochs = {} is out of range: expected fewer than train.epochs = {}",
                self.warmup_epochs,
                self.epochs
            );
        }
        if self.step_epochs == 0 {
            bail!("train.step_epochs = 0 is out of range: expected at least 1");
        }
        if self.save_top_k == 0 {
            bail!("train.save_top_k = 0 is out of range: expected at least 1 (1 = best only)");
        }
        if !(self.step_gamma.is_finite() && self.step_gamma > 0.0 && self.step_gamma <= 1.0) {
            bail!(
                "train.step_gamma = {} is out of range: expected 0 < value <= 1",
                self.step_gamma
            );
        }
        if !(self.min_learning_rate.is_finite()
            && (0.0..=self.learning_rate).contains(&self.min_learning_rate))
        {
            bail!(
                "train.min_learning_rate = {} is out of range: expected 0 <= value <= train.learning_rate",
                self.min_learning_rate
            );
        }
        for (key, v) in [
            ("gradient_clip_norm", self.gradient_clip_norm),
            ("min_delta", self.min_delta),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                bail!("train.{key} = {v} is out of range: expected 0 or more");
            }
        }
        if let ClassWeights::Table(t) = &self.class_weights
            && let Some((label, w)) = t.iter().find(|(_, w)| !(w.is_finite() && **w > 0.0))
        {
            bail!("train.class_weights.{label} = {w} is out of range: expected a positive number");
        }
        Ok(())
    }
}

/// Rejects an unknown key with its full name and the closest valid one (serde
/// alone would list every valid key of the table, without a suggestion).
fn check_keys(value: &toml::Table) -> Result<()> {
    // Every documented key and every section name.
    let mut known: Vec<String> = Vec::new();
    for k in schema::keys() {
        known.push(k.name.to_string());
        if let Some((section, _)) = k.name.split_once('.')
            && !known.iter().any(|s| s == section)
        {
            known.push(section.to_string());
        }
    }
    let mut given = Vec::new();
    for (k, v) in value {
        given.push(k.clone());
        if let toml::Value::Table(t) = v {
            given.extend(t.keys().map(|sub| format!("{k}.{sub}")));
        }
    }
    for key in given {
        if known.contains(&key) {
            continue;
        }
        let closest = known
            .iter()
            .min_by_key(|k| edit_distance(k, &key))
            .expect("keys");
        bail!(
            "unknown key `{key}`: did you mean `{closest}`? (`hoi config schema` lists every key)"
        );
    }
    Ok(())
}

fn edit_distance(a: &str, b: &str) -> usize {
    let b: Vec<char> = b.chars().collect();
    let mut row: Vec<usize> = (0..=b.len()).collect();
    for (i, ca) in a.chars().enumerate() {
        let mut prev = row[0];
        row[0] = i + 1;
        for (j, &cb) in b.iter().enumerate() {
            let cur = row[j + 1];
            row[j + 1] = (prev + usize::from(ca != cb)).min(row[j] + 1).min(cur + 1);
            prev = cur;
        }
    }
    row[b.len()]
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::models::ecc::config::EccConfig;
    use crate::models::ecc::config::{Aggregation, Readout};

    /// The reader's defaults are the config's: `[data]` names them, the
    /// reader (which knows no config) has them too.
    #[test]
    fn the_default_data_section_reads_with_the_readers_default_limits() {
        assert_eq!(DataConfig::default().limits(), Limits::default());
    }

    #[test]
    fn a_model_kind_reads_writes_and_prints_as_the_enum_it_replaced() {
        for (name, debug) in [("ecc", "Ecc"), ("gcn-gru", "GcnGru"), ("gat", "Gat")] {
            let c = Config::parse(&format!("model = \"{name}\"\n")).unwrap();
            assert_eq!(c.model.name(), name);
            assert_eq!(format!("{:?}", c.model), debug);
            assert!(c.to_toml().starts_with(&format!("model = \"{name}\"\n")));
            let json = serde_json::to_string(&c.model).unwrap();
            assert_eq!(json, format!("\"{name}\""));
            assert_eq!(serde_json::from_str::<ModelKind>(&json).unwrap(), c.model);
        }
        let e = Config::parse("model = \"gnn\"\n").unwrap_err();
        assert!(
            format!("{e:#}")
                .contains("unknown variant `gnn`, expected one of `ecc`, `gcn-gru`, `gat`"),
            "{e:#}"
        );
    }

    #[test]
    fn set_overrides_are_read_as_toml_and_checked_like_the_file() {
        let sets = [
            "train.learning_rate=3e-4",
            "ecc.widths=[32, 64]",
            "data.path=datasets/x.csv",
            "model=gcn-gru",
            "confidence.calibrate=true",
        ]
        .map(String::from);
        let c = Config::default().with_sets(&sets).unwrap();
        assert_eq!(c.train.learning_rate, 3e-4);
        assert_eq!(c.section::<EccConfig>().widths, vec![32, 64]);
        assert_eq!(c.data.path, Some(PathBuf::from("datasets/x.csv")));
        assert_eq!(c.model, ModelKind::named("gcn-gru").unwrap());
        assert!(c.confidence.calibrate);
        let error = |set: &str| {
            Config::default()
                .with_sets(&[set.to_string()])
                .unwrap_err()
                .to_string()
        };
        assert_eq!(
            error("train.epochs=two"),
            "--set train.epochs=two: train.epochs: expected a whole number of at least 1, found string \"two\""
        );
        // Issue 34's messages: each names what to type.
        assert_eq!(
            error("epochs=3"),
            "--set epochs=3: `epochs` is not a top-level key; did you mean --set train.epochs=3?"
        );
        assert!(error("=3").contains("the key is empty"), "{}", error("=3"));
        assert_eq!(
            error("train.epochs=-3"),
            "--set train.epochs=-3: train.epochs: expected a whole number of at least 1, found integer `-3`"
        );
        assert_eq!(
            error("train.epochs=99999999999999999999"),
            "--set train.epochs=99999999999999999999: 99999999999999999999 is too large a number (at most 9223372036854775807)"
        );
        assert!(
            error("train.class_weights=balancd")
                .contains("expected \"none\", \"balanced\" or a table {label = weight}"),
            "{}",
            error("train.class_weights=balancd")
        );
        assert!(
            error("train=3").contains("train: is a section of keys (`[train]`, or --set train.KEY=VALUE), found integer `3`"),
            "{}",
            error("train=3")
        );
        // Both spellings of a reliability, as the flag takes both.
        let c = Config::default()
            .with_sets(&["ros2.reliability=best-effort".to_string()])
            .unwrap();
        assert_eq!(c.ros2.reliability, crate::ros2::Reliability::BestEffort);
        assert_eq!(
            error("gcn.sigma=-1"),
            "with --set gcn.sigma=-1: gcn.sigma = -1 is out of range: expected a positive number of metres"
        );
        assert!(error("train.epoch=3").contains("did you mean `train.epochs`?"));
        // Rules between keys are checked once all the flags are applied.
        let both = ["data.min_nodes=100", "data.max_nodes=200"].map(String::from);
        let c = Config::default().with_sets(&both).unwrap();
        assert_eq!((c.data.min_nodes, c.data.max_nodes), (100, 200));
        assert!(error("epochs").contains("expected KEY=VALUE"));
    }

    #[test]
    fn a_value_of_the_wrong_type_names_its_key() {
        let e = Config::parse("seed = 1\n[train]\nepochs = \"two\"\n").unwrap_err();
        assert_eq!(
            e.to_string(),
            "train.epochs: expected a whole number of at least 1, found string \"two\" (line 3)"
        );
        let e = Config::parse("[data]\ntest_fraction = true\n").unwrap_err();
        assert_eq!(
            e.to_string(),
            "data.test_fraction: expected a number, found boolean `true` (line 2)"
        );
    }

    #[test]
    fn defaults_are_the_seed_architecture() {
        let c = Config::parse("").unwrap();
        assert_eq!(c.section::<EccConfig>().widths, vec![32, 48, 64, 128]);
        assert_eq!(c.section::<EccConfig>().embedding_dim, 300);
        assert_eq!(c.section::<EccConfig>().aggregation, Aggregation::Mean);
        assert_eq!(c.section::<EccConfig>().readout, Readout::Max);
    }

    #[test]
    fn unknown_key_is_named() {
        let err = Config::parse("[train]\nepoch = 3\n")
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("`train.epoch`: did you mean `train.epochs`?"),
            "{err}"
        );
        let err = Config::parse("sed = 3\n").unwrap_err().to_string();
        assert!(err.contains("did you mean `seed`?"), "{err}");
        let err = Config::parse("[ecc]\nword_vector = \"v.vec\"\n")
            .unwrap_err()
            .to_string();
        assert!(err.contains("did you mean `ecc.word_vectors`?"), "{err}");
    }

    #[test]
    fn out_of_range_values_name_the_key() {
        for (text, key) in [
            ("[train]\nlearning_rate = -1.0\n", "train.learning_rate"),
            ("[train]\nbatch_size = 0\n", "train.batch_size"),
            ("[ecc]\nwidths = []\n", "ecc.widths"),
            ("[data]\ntest_fraction = 1.5\n", "data.test_fraction"),
        ] {
            let err = format!("{:#}", Config::parse(text).unwrap_err());
            assert!(err.contains(key), "{text}: {err}");
        }
    }

    #[test]
    fn round_trips_through_toml() {
        let mut c = Config {
            seed: 7,
            ..Config::default()
        };
        c.section_mut::<EccConfig>().edge_hidden = vec![16];
        let back = Config::parse(&c.to_toml()).unwrap();
        assert_eq!(back, c);
    }
}
