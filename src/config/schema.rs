//! Every config key with its type and one line of documentation: what
//! `hoi config schema` prints, what unknown keys are checked against, and
//! what the README's config reference is generated from (a test compares
//! them), so that the code, the help and the README cannot drift apart.

use super::Config;

/// One config key.
pub struct Key {
    /// `section.key`, or a top-level key.
    pub name: &'static str,
    /// `integer`, `float`, `bool`, `string`, `path`, `list` or `table`.
    pub kind: &'static str,
    pub doc: &'static str,
}

/// The keys before the model sections, in the README's order.
const BEFORE_MODELS: &[Key] = &[
    Key {
        name: "seed",
        kind: "integer",
        doc: "split, initial weights, shuffles, dropout",
    },
    Key {
        name: "data.path",
        kind: "path",
        doc: "training data (`--data` overrides)",
    },
    Key {
        name: "data.test_path",
        kind: "path",
        doc: "separate test data; then `test_fraction` is unused",
    },
    Key {
        name: "data.test_fraction",
        kind: "float",
        doc: "share of samples held out for the test report (`ecc.toml`: 0.33333 → 2000 of 6000)",
    },
    Key {
        name: "data.val_fraction",
        kind: "float",
        doc: "share of the rest for validation; `best` = the best epoch by `train.monitor` (without validation: the last epoch) (`ecc.toml`: 0)",
    },
    Key {
        name: "data.min_nodes",
        kind: "integer",
        doc: "smaller graphs are a data error",
    },
    Key {
        name: "data.max_nodes",
        kind: "integer",
        doc: "larger graphs are a limit error (files and streams)",
    },
    Key {
        name: "data.max_position",
        kind: "float",
        doc: "a node with |x|, |y| or |z| above this many metres is a data error in a file and a skipped, counted graph in a live stream (`hoi infer --input -`, `hoi ros2`): far outside any room (default 1000; `inf`: no bound)",
    },
    Key {
        name: "data.max_line_bytes",
        kind: "integer",
        doc: "a longer input line is a limit error (before it is held)",
    },
    Key {
        name: "data.max_rows",
        kind: "integer",
        doc: "a loaded file with more rows is a limit error (memory: ~500 B a row of a 2-node graph without pose; a row with `pose_*` / `feat_*` columns also keeps 4 bytes a value, so the bound is `max_rows` rows of at most `max_line_bytes` each)",
    },
    Key {
        name: "data.min_keypoint_confidence",
        kind: "float",
        doc: "a canonical row whose `confidence` column is below this is dropped, not read as a node (a missed or unsure keypoint is never a point at the origin); rows without a confidence are always kept; 0 keeps every row",
    },
    Key {
        name: "data.anchor",
        kind: "string",
        doc: "the human's class: never removed by augmentation",
    },
    Key {
        name: "data.unknown_object",
        kind: "string",
        doc: "a training setting: map object classes unseen in training to this class at eval / infer (otherwise an error); each use counts and names the mapped objects",
    },
    Key {
        name: "data.split",
        kind: "string",
        doc: "`sample`, `group` (whole recordings of the `group` column, stratified by label) or `time` (contiguous blocks of each recording); `auto`: `time` for a wide folder, `group` for a `group` column, `sample` otherwise ([splits](#splits-that-cannot-leak))",
    },
    Key {
        name: "data.split_gap",
        kind: "integer",
        doc: "`time` split: samples left out after each border between blocks",
    },
    Key {
        name: "data.folds",
        kind: "integer",
        doc: "set by `hoi cv`: the number of folds (0 = no cross-validation)",
    },
    Key {
        name: "data.fold",
        kind: "integer",
        doc: "set by `hoi cv`: the fold tested (the others train, data.val_fraction of them validates)",
    },
    Key {
        name: "graph.edge_distance",
        kind: "bool",
        doc: "append the distance to each edge attribute",
    },
];

/// The keys after the model sections.
const AFTER_MODELS: &[Key] = &[
    Key {
        name: "train.epochs",
        kind: "integer",
        doc: "passes over the training split",
    },
    Key {
        name: "train.batch_size",
        kind: "integer",
        doc: "graphs per step",
    },
    Key {
        name: "train.learning_rate",
        kind: "float",
        doc: "Adam",
    },
    Key {
        name: "train.weight_decay",
        kind: "float",
        doc: "L2, PyTorch's Adam semantics",
    },
    Key {
        name: "train.shuffle",
        kind: "bool",
        doc: "reshuffle every epoch",
    },
    Key {
        name: "train.device",
        kind: "string",
        doc: "`--device` overrides",
    },
    Key {
        name: "train.optimizer",
        kind: "string",
        doc: "`adam` (weight decay added to the gradient, PyTorch's `Adam`) or `adamw` (decoupled: θ ← θ (1 − lr λ) each step)",
    },
    Key {
        name: "train.schedule",
        kind: "string",
        doc: "the learning rate over epochs: `constant`, `step` (× `step_gamma` every `step_epochs`) or `cosine` (PyTorch's `CosineAnnealingLR` towards `min_learning_rate`, which it would reach one epoch after the last)",
    },
    Key {
        name: "train.warmup_epochs",
        kind: "integer",
        doc: "epochs of linear warm-up (lr · 1/w, 2/w, …) before the schedule",
    },
    Key {
        name: "train.step_epochs",
        kind: "integer",
        doc: "`step` schedule: epochs between two decays",
    },
    Key {
        name: "train.step_gamma",
        kind: "float",
        doc: "`step` schedule: the factor of each decay",
    },
    Key {
        name: "train.min_learning_rate",
        kind: "float",
        doc: "`cosine` schedule: the rate it heads for",
    },
    Key {
        name: "train.gradient_clip_norm",
        kind: "float",
        doc: "scale the gradient down to this global L2 norm when above it (`clip_grad_norm_`; 0 = off)",
    },
    Key {
        name: "train.monitor",
        kind: "string",
        doc: "what picks `best` and what early stopping watches: `val_acc`, `val_loss` or `val_macro_f1`",
    },
    Key {
        name: "train.mode",
        kind: "string",
        doc: "whether `monitor` is better `min` or `max`; `auto`: lower for `val_loss`, higher for the others",
    },
    Key {
        name: "train.patience",
        kind: "integer",
        doc: "stop after this many epochs without an improvement of `monitor` by more than `min_delta` (0 = never; needs a validation split)",
    },
    Key {
        name: "train.min_delta",
        kind: "float",
        doc: "the smallest change of `monitor` that counts as an improvement for early stopping",
    },
    Key {
        name: "train.class_weights",
        kind: "string",
        doc: "loss weight per class: `none`, `balanced` (n / (classes × n_class) on the training split) or a table `{ label = weight }` (others weigh 1)",
    },
    Key {
        name: "train.save_top_k",
        kind: "integer",
        doc: "keep the checkpoints of the k best epochs by `monitor` as `checkpoints/epoch-NNNN.safetensors` (1 = `best` only; `best` is always the top one)",
    },
    Key {
        name: "train.fused",
        kind: "bool",
        doc: "on the CPU, train with the model's hand-written forward and backward pass (several times faster, gradients held to burn's autodiff by tests) where the architecture allows: for `ecc` a one-Linear edge network, mean or sum aggregation, no `graph.edge_distance`, no dropout; for `gcn-gru` no `temporal.dropout`. Validation and evaluation use the same forward pass. `false`: burn's autodiff",
    },
    Key {
        name: "augment.remove_probability",
        kind: "float",
        doc: "drop each removable object of a training graph with this probability, every epoch",
    },
    Key {
        name: "augment.removable",
        kind: "list",
        doc: "classes that may be removed (`[]` = all but the anchor)",
    },
    Key {
        name: "confidence.threshold",
        kind: "float",
        doc: "`infer` answers `unknown` below this top probability",
    },
    Key {
        name: "confidence.calibrate",
        kind: "bool",
        doc: "fit a softmax temperature on the validation split after training",
    },
    Key {
        name: "smoothing.method",
        kind: "string",
        doc: "temporal smoothing of a stream's answers per track (sample and robot; a camera frame in `hoi ros2`), before `confidence.threshold`: `none` (default), `hmm` (forward filter) or `ema` (moving average); `hoi infer --set smoothing.method=hmm` ([smoothing](#answers-that-do-not-flicker))",
    },
    Key {
        name: "smoothing.switch_probability",
        kind: "float",
        doc: "`hmm`: the chance the activity changes between two answers, 0 < p < 1 (default 0.01: an activity lasts 100 answers on average, 20 s at 5 Hz)",
    },
    Key {
        name: "smoothing.alpha",
        kind: "float",
        doc: "`ema`: the weight of the newest answer, 0 < α ≤ 1 (default 0.2)",
    },
    Key {
        name: "camera.fx",
        kind: "float",
        doc: "focal length along x (pixels) for `u, v, depth` rows",
    },
    Key {
        name: "camera.fy",
        kind: "float",
        doc: "focal length along y (pixels)",
    },
    Key {
        name: "camera.cx",
        kind: "float",
        doc: "principal point x (pixels)",
    },
    Key {
        name: "camera.cy",
        kind: "float",
        doc: "principal point y (pixels)",
    },
    Key {
        name: "camera.translation",
        kind: "list",
        doc: "camera-to-world translation (metres); `[0, 0, 0]` when `[camera]` leaves it out",
    },
    Key {
        name: "camera.rotation",
        kind: "list",
        doc: "camera-to-world rotation (quaternion x, y, z, w); `[0, 0, 0, 1]` when `[camera]` leaves it out",
    },
    Key {
        name: "ros2.node",
        kind: "string",
        doc: "the ROS 2 node's name (`hoi ros2`, `hoi record`; `--node`, `--ros-args -r __node:=NAME`)",
    },
    Key {
        name: "ros2.namespace",
        kind: "string",
        doc: "the node's namespace, `/` or `/robot1` (`--ros-args -r __ns:=/NS`); topics are absolute names and keep theirs",
    },
    Key {
        name: "ros2.detections_topic",
        kind: "string",
        doc: "`vision_msgs/Detection3DArray` topic read, one graph per message",
    },
    Key {
        name: "ros2.label_topic",
        kind: "string",
        doc: "`std_msgs/String` topic whose latest message labels what follows (`hoi record`, `hoi import rosbag`)",
    },
    Key {
        name: "ros2.answer_topic",
        kind: "string",
        doc: "`vision_msgs/Classification` topic `hoi ros2` publishes",
    },
    Key {
        name: "ros2.pose_topic",
        kind: "string",
        doc: "`std_msgs/Float32MultiArray` topic of the worker's pose (`hoi robot --ros2`)",
    },
    Key {
        name: "ros2.domain_id",
        kind: "integer",
        doc: "ROS 2 domain, 0 to 232; unset: `ROS_DOMAIN_ID`, else 0",
    },
    Key {
        name: "ros2.rmw",
        kind: "string",
        doc: "middleware: `dds` (the wire of rmw_cyclonedds_cpp and rmw_fastrtps_cpp) or `zenoh` (rmw_zenoh_cpp's key expressions, through a Zenoh router, `tcp/localhost:7447` unless `ZENOH_CONFIG_OVERRIDE` or `ZENOH_SESSION_CONFIG_URI` says otherwise); unset: `RMW_IMPLEMENTATION`, else `dds`",
    },
    Key {
        name: "ros2.reliability",
        kind: "string",
        doc: "QoS reliability of the subscriptions (detections, poses, labels): `best_effort` (default: matches best-effort publishers, as most perception drivers are, and reliable ones) or `reliable` (matches reliable publishers only); answers are always published reliable",
    },
    Key {
        name: "ros2.depth",
        kind: "integer",
        doc: "QoS history depth (keep-last) of each reader and writer, 1 to 10000",
    },
    Key {
        name: "ros2.classes",
        kind: "table",
        doc: "class id → object name (`{ \"47\" = \"cup\" }`); ids without a name keep their id",
    },
    Key {
        name: "ros2.translation",
        kind: "list",
        doc: "header-frame-to-world translation of detections (metres)",
    },
    Key {
        name: "ros2.rotation",
        kind: "list",
        doc: "header-frame-to-world rotation (quaternion x, y, z, w)",
    },
];

/// `model`: its doc names every family and its section(s), from the list
/// of families, so that a new one is named here without an edit.
static MODEL: std::sync::LazyLock<Key> = std::sync::LazyLock::new(|| {
    let families = super::families::installed();
    let quoted = |f: &&super::FamilyInfo| format!("`{}`", f.name);
    let names = match families.split_last() {
        Some((last, [])) => quoted(last),
        Some((last, rest)) => format!(
            "{} or {}",
            rest.iter().map(quoted).collect::<Vec<_>>().join(", "),
            quoted(last)
        ),
        None => String::new(),
    };
    let sections = families
        .iter()
        .map(|f| {
            f.sections
                .iter()
                .map(|s| format!("`[{}]`", s.name))
                .collect::<Vec<_>>()
                .join(" + ")
        })
        .collect::<Vec<_>>()
        .join(", ");
    Key {
        name: "model",
        kind: "string",
        // Built once a process; a `Key`'s doc is a `&'static str` like
        // every other key's.
        doc: Box::leak(format!("the network: {names} ({sections})").into_boxed_str()),
    }
});

/// Every key, in the README's order: the run's, then each model family's
/// section(s) ([`super::FamilyInfo::keys`]), then training's.
pub fn keys() -> impl Iterator<Item = &'static Key> {
    std::iter::once(&*MODEL)
        .chain(BEFORE_MODELS.iter())
        .chain(
            super::families::installed()
                .iter()
                .flat_map(|f| f.keys.iter()),
        )
        .chain(AFTER_MODELS.iter())
}

/// The key's default as TOML text, or `None` where the default config has
/// no value (an optional key).
pub fn default_of(name: &str) -> Option<String> {
    let defaults = toml::Table::try_from(Config::default()).expect("the default config serialises");
    let value = match name.split_once('.') {
        Some((section, key)) => defaults.get(section)?.as_table()?.get(key)?,
        None => defaults.get(name)?,
    };
    Some(value.to_string())
}

/// The README's config reference: one row per key.
pub fn markdown() -> String {
    let mut s = String::from("| key | type | default | meaning |\n|---|---|---|---|\n");
    for k in keys() {
        let default = default_of(k.name).map_or("—".to_string(), |d| format!("`{d}`"));
        s += &format!("| `{}` | {} | {default} | {} |\n", k.name, k.kind, k.doc);
    }
    s
}

/// `hoi config schema`: every key with its type, default and doc line.
pub fn text() -> String {
    let width = keys().map(|k| k.name.len()).max().unwrap_or(0);
    let mut s = String::new();
    for k in keys() {
        let default = default_of(k.name).unwrap_or_else(|| "—".to_string());
        s += &format!(
            "{:<width$}  {:<7}  {default}\n{:<width$}  {}\n",
            k.name, k.kind, "", k.doc
        );
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every key of the default config is documented, and every documented
    /// key is one the config reads (optional keys have no default).
    #[test]
    fn the_schema_lists_exactly_the_config_keys() {
        let defaults = toml::Table::try_from(Config::default()).unwrap();
        let mut keys = Vec::new();
        for (k, v) in &defaults {
            match v {
                toml::Value::Table(t) => keys.extend(t.keys().map(|sub| format!("{k}.{sub}"))),
                _ => keys.push(k.clone()),
            }
        }
        for k in &keys {
            assert!(super::keys().any(|d| d.name == k), "{k} is not documented");
        }
        for d in super::keys() {
            let kind_of = |v: &toml::Value| match v {
                toml::Value::Integer(_) => "integer",
                toml::Value::Float(_) => "float",
                toml::Value::Boolean(_) => "bool",
                toml::Value::Array(_) => "list",
                toml::Value::Table(_) => "table",
                _ => "string",
            };
            match default_of(d.name) {
                Some(text) => {
                    let v: toml::Value =
                        toml::from_str::<toml::Table>(&format!("x = {text}")).unwrap()["x"].clone();
                    assert_eq!(kind_of(&v), d.kind, "{}", d.name);
                }
                // An optional key is one the parser accepts all the same.
                None => {
                    let (section, key) = d.name.split_once('.').unwrap();
                    let mut inner = toml::Table::new();
                    inner.insert(key.into(), toml::Value::Integer(0));
                    let mut outer = toml::Table::new();
                    outer.insert(section.into(), toml::Value::Table(inner));
                    assert!(super::super::keys::check_keys(&outer).is_ok(), "{}", d.name);
                }
            }
        }
    }

    /// The README's config reference is this schema, as `hoi config schema
    /// --markdown` prints it.
    #[test]
    fn the_readme_reference_is_generated_from_the_schema() {
        let readme =
            std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/README.md")).unwrap();
        let (start, end) = (
            "<!-- config-reference: start -->\n",
            "<!-- config-reference: end -->",
        );
        let from = readme.find(start).expect("the start marker") + start.len();
        let to = readme.find(end).expect("the end marker");
        assert_eq!(
            &readme[from..to],
            markdown(),
            "README.md's config reference is stale: paste `hoi config schema --markdown` between the markers"
        );
    }
}
