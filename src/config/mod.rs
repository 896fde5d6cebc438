//! The run configuration: one TOML file, every key documented in
//! [`schema`] (`hoi config schema`, and the README's reference made from it),
//! each overridable with `--set section.key=value`.
//!
//! Unknown keys are rejected (serde's `deny_unknown_fields` names the key and the
//! valid ones), and [`Config::validate`] rejects out-of-range values before any
//! work starts, naming the key.

mod data;
pub mod families;
mod fields;
mod keys;
mod model_kind;
pub mod ros2;
pub mod schema;
pub mod sections;
pub mod smoothing;
mod train;

use keys::{check_keys, type_error};
use model_kind::default_model;

pub use data::{DataConfig, GraphConfig, SplitRule};
pub use families::FamilyInfo;
pub use model_kind::ModelKind;
pub use train::{ClassWeights, Monitor, MonitorMode, Optimizer, Schedule, TrainConfig, WeightRule};

use std::path::Path;

use anyhow::{Context, Result, bail};
use serde::{Deserialize, Serialize};

use crate::data::augment::Removal;
use crate::data::camera::{Camera, CameraConfig};

// Where configs and flags name it (`train.device`, `--device`); it lives
// with the backend selection it chooses.
pub use crate::device::Backend;

/// A run's whole configuration. Each model family's section(s) live in the
/// family's folder and are reached with [`Config::section`]; the rest are
/// the pipeline's own.
///
/// Written as its fields in this order, the families' sections after
/// `[graph]` (`fields.rs`); read the same way, an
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
    /// sections it lists in [`FamilyInfo::sections`]).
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

impl Config {
    /// Reads and validates a config file. Relative data paths are resolved against
    /// the current directory, as a user typing them would expect.
    ///
    /// # Panics
    ///
    /// If the model families were not installed (`hoi::models::install`),
    /// as every reader of a config and `Config::default` do.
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
        for family in families::installed() {
            (family.validate)(self)?;
        }
        self.ros2.validate()?;
        self.smoothing.validate()?;
        self.train.validate()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::models::ecc::config::EccConfig;
    use crate::models::ecc::config::{Aggregation, Readout};

    /// A card holds its config as JSON: every family's section comes back
    /// as it was written, through the `dyn` seam (config/sections.rs), and
    /// the TOML text is the same both ways.
    #[test]
    fn a_config_with_every_family_changed_reads_back_from_json_and_toml() {
        let c = Config::default()
            .with_sets(&[
                "ecc.widths=[8, 16]".into(),
                "gcn.embedding_dim=5".into(),
                "sequence.history=3".into(),
                "temporal.hidden=7".into(),
                "gat.heads=3".into(),
                "smoothing.method=\"ema\"".into(),
            ])
            .unwrap();
        assert_eq!(c.section::<EccConfig>().widths, vec![8, 16]);
        assert_ne!(c, Config::default());
        let json = serde_json::to_string(&c).unwrap();
        let back: Config = serde_json::from_str(&json).unwrap();
        assert_eq!(back, c);
        assert_eq!(Config::parse(&c.to_toml()).unwrap(), c);
        // A family's section a card does not have is at its default.
        let mut value: serde_json::Value = serde_json::from_str(&json).unwrap();
        value.as_object_mut().unwrap().remove("ecc");
        let without: Config = serde_json::from_value(value).unwrap();
        assert_eq!(*without.section::<EccConfig>(), EccConfig::default());
        assert_eq!(without.train, c.train);
        // An unknown top-level key is refused, naming it.
        let e = serde_json::from_str::<Config>(r#"{"ecc2": {}}"#).unwrap_err();
        assert!(e.to_string().contains("unknown field `ecc2`"), "{e}");
    }

    /// The reader's defaults are the config's: `[data]` names them, the
    /// reader (which knows no config) has them too.
    #[test]
    fn the_default_data_section_reads_with_the_readers_default_limits() {
        assert_eq!(
            DataConfig::default().limits(),
            crate::data::Limits::default()
        );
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
        assert_eq!(
            c.data.path,
            Some(std::path::PathBuf::from("datasets/x.csv"))
        );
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
