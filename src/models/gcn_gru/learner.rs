//! The GCN-GRU model's side of training: sequences split by sample, windows of
//! T + 1 steps as examples.

use crate::models::gcn_gru::config::GcnConfig;
use crate::models::gcn_gru::config::SequenceConfig;
use crate::models::gcn_gru::config::TemporalConfig;
use std::collections::HashSet;
use std::path::PathBuf;

use anyhow::{Result, bail};
use burn::tensor::{Device, Tensor};
use rand_chacha::ChaCha8Rng;

use crate::checkpoint::weights;
use crate::checkpoint::{Architecture, Checkpoint};
use crate::config::{Backend, Config};
use crate::data::Vocabulary;
use crate::models::fused_ops;
use crate::models::gcn_gru::encoding::{
    SequenceSet, SetOptions, StarBatch, StarEncoder, Window, WindowBatch, robot_vocabulary,
    view_slots,
};
use crate::models::gcn_gru::fused::{self, FusedGcnGru};
use crate::models::gcn_gru::network::{GcnGru, GcnGruArchitecture, RobotSlots};
use crate::train::split::Names;
use crate::train::split::split;
use crate::train::{FusedStep, Learner, Part, SplitSamples};

/// Sequences loaded, checked and cut into windows before a run directory is touched.
pub(crate) struct GcnGruLearner {
    config: Config,
    train_file: PathBuf,
    objects: Vocabulary,
    labels: Vocabulary,
    architecture: Architecture,
    arch: GcnGruArchitecture,
    set: SequenceSet,
    /// The separate test file's sequences (`data.test_path`), if any.
    test_set: Option<SequenceSet>,
    train: Vec<Window>,
    val: Vec<Window>,
    test: Vec<Window>,
    samples: SplitSamples,
}

impl GcnGruLearner {
    pub(crate) fn new(config: Config) -> Result<Self> {
        let crate::models::training_data::TrainingData {
            file: train_file,
            data,
            objects,
            labels,
        } = crate::models::training_data::TrainingData::load(&config)?;
        crate::models::training_data::check_labels(&labels, &train_file)?;
        check_fits(&config, &data, &objects, &train_file)?;
        crate::models::training_data::unknown_object_class(&config, &objects)?;
        let robots = robot_vocabulary(&data.graphs, config.section::<SequenceConfig>().robots);
        let views = view_slots(&robots, &config.section::<SequenceConfig>().views)?;
        let encoder = StarEncoder::new(&config, &objects, data.feat_dim);
        let opts = SetOptions {
            encoder: &encoder,
            robots: &robots,
            labels: &labels,
            labelled: true,
            strict_robots: false,
        };
        let set = SequenceSet::build(&data.graphs, &train_file, &opts)?;
        let test_set = match &config.data.test_path {
            Some(p) => {
                let t = config.load_data(p, crate::data::LabelPolicy::Required)?;
                let set = SequenceSet::build(&t.graphs, p, &opts)?;
                crate::data::note_unseen(
                    &t.graphs,
                    &objects,
                    config.data.unknown_object.as_deref(),
                );
                Some(set)
            }
            None => None,
        };
        let q = &config.section::<SequenceConfig>();
        let architecture = GcnGruArchitecture {
            vocabulary_size: objects.len(),
            classes: labels.len(),
            robots: robots.names().to_vec(),
            steps: q.history + 1,
            stride: q.stride,
            pose_dim: encoder.pose_dim,
            feat_dim: encoder.feat_dim,
            gcn: config.section::<GcnConfig>().clone(),
            temporal: config.section::<TemporalConfig>().clone(),
            robot_slots: RobotSlots::Fixed,
        };
        let test_fraction = if test_set.is_some() {
            0.0
        } else {
            config.data.test_fraction
        };
        let split = split(&data, &config.data, test_fraction, config.seed)?;
        let samples = split.samples(&data.graphs, None);
        let windows_of = |set: &SequenceSet| set.windows(q.history, q.stride, q.every, &views);
        let (train, val, test, test_names) =
            split_windows(&samples, &set, test_set.as_ref(), &windows_of);
        if train.is_empty() {
            bail!(
                "no training windows: the sequences are shorter than sequence.history × sequence.stride = {} frames, or the split leaves none",
                q.history as u64 * q.stride
            );
        }
        if config.confidence.calibrate && val.is_empty() {
            bail!("confidence.calibrate needs a validation split: set data.val_fraction above 0");
        }
        Ok(Self {
            samples: SplitSamples {
                test: test_names,
                ..samples
            },
            config,
            train_file,
            objects,
            labels,
            architecture: Architecture::of(&architecture),
            arch: architecture,
            set,
            test_set,
            train,
            val,
            test,
        })
    }

    fn arch(&self) -> &GcnGruArchitecture {
        &self.arch
    }

    /// Why burn's autodiff (or forward pass) runs instead of the fused one,
    /// if it does.
    fn not_fused(&self, training: bool) -> Option<&'static str> {
        if self.config.train.device == Backend::Wgpu {
            return Some("the GPU");
        }
        fused::unsupported(self.arch(), training)
    }

    /// Whether training takes the fused step (else burn's autodiff), as
    /// [`Learner::summary`] says: what `hoi bench` timed.
    pub(crate) fn trains_fused(&self) -> bool {
        self.config.train.fused && self.not_fused(true).is_none()
    }

    /// `net`'s weights laid out for the fused pass, where `train.fused` asks
    /// for it and it covers the network.
    fn fused(&self, net: &GcnGru, training: bool) -> Option<FusedGcnGru> {
        if !self.config.train.fused || self.not_fused(training).is_some() {
            return None;
        }
        Some(
            FusedGcnGru::new(self.arch(), &weights::collect(net))
                .expect("the network's own tensors"),
        )
    }

    fn part(&self, part: Part) -> (&SequenceSet, &[Window]) {
        match part {
            Part::Val => (&self.set, &self.val),
            Part::Test => (self.test_set.as_ref().unwrap_or(&self.set), &self.test),
        }
    }
}

/// Why `config` cannot train a GCN-GRU on `data` (read from `file`), if it cannot.
fn check_fits(
    config: &Config,
    data: &crate::data::Dataset,
    objects: &Vocabulary,
    file: &std::path::Path,
) -> Result<()> {
    if objects.get(&config.data.anchor).is_none() {
        bail!(
            "{}: no `{}` node in the training data: the star graph's centre is data.anchor",
            file.display(),
            config.data.anchor
        );
    }
    if config.section::<TemporalConfig>().pose
        && data.pose_dim != config.section::<TemporalConfig>().pose_dim
    {
        bail!(
            "{}:1: {} pose_* column(s), the config expects {} (temporal.pose_dim); set temporal.pose = false to train without a pose",
            file.display(),
            data.pose_dim,
            config.section::<TemporalConfig>().pose_dim
        );
    }
    if config.section::<GcnConfig>().node_features && data.feat_dim == 0 {
        bail!(
            "{}:1: gcn.node_features = true but the header has no feat_* columns",
            file.display()
        );
    }
    if config.augment.remove_probability > 0.0 {
        bail!("augment.remove_probability applies to the ecc model; set it to 0 for gcn-gru");
    }
    Ok(())
}

/// The windows (`windows_of` a set) of each side of the split, the test side
/// from the test file when there is one, and the test side's sample names.
fn split_windows(
    samples: &SplitSamples,
    set: &SequenceSet,
    test_set: Option<&SequenceSet>,
    windows_of: &dyn Fn(&SequenceSet) -> Vec<Window>,
) -> (Vec<Window>, Vec<Window>, Vec<Window>, Names) {
    let all = windows_of(set);
    let side = |names: &Names| {
        let names: HashSet<&str> = names.iter().collect();
        all.iter()
            .filter(|w| names.contains(set.sequences[w.sequence].sample.as_str()))
            .cloned()
            .collect::<Vec<Window>>()
    };
    let (train, val) = (side(&samples.train), side(&samples.val));
    match test_set {
        Some(t) => (
            train,
            val,
            windows_of(t),
            t.sequences.iter().map(|s| s.sample.as_str()).collect(),
        ),
        None => (train, val, side(&samples.test), samples.test.clone()),
    }
}

impl Learner for GcnGruLearner {
    type Net = GcnGru;

    fn config(&self) -> &Config {
        &self.config
    }

    fn card_base(&self) -> (&Architecture, &Vocabulary, &Vocabulary) {
        (&self.architecture, &self.objects, &self.labels)
    }

    fn summary(&self) -> String {
        let test_sequences = self
            .test_set
            .as_ref()
            .map_or(self.samples.test.len(), |t| t.sequences.len());
        format!(
            "hoi train: {} from {} ({} train / {} val / {} test; split by {}), windows {} / {} / {} (T = {}, stride {}, every {}), {} {}, {} classes, {} object classes, device {:?}{}",
            crate::report::plural(self.set.sequences.len(), "sequence"),
            self.train_file.display(),
            self.samples.train.len(),
            self.samples.val.len(),
            test_sequences,
            self.samples.rule,
            self.train.len(),
            self.val.len(),
            self.test.len(),
            self.config.section::<SequenceConfig>().history,
            self.config.section::<SequenceConfig>().stride,
            self.config.section::<SequenceConfig>().every,
            crate::report::plural(self.arch().robots.len(), "robot"),
            self.arch().robots.join(","),
            self.labels.len(),
            self.objects.len(),
            self.config.train.device,
            match (self.config.train.fused, self.not_fused(true)) {
                (false, _) => ", autodiff".to_string(),
                (true, None) => ", fused training step".to_string(),
                (true, Some(why)) => format!(", autodiff (train.fused does not cover {why})"),
            }
        )
    }

    fn samples(&self) -> &SplitSamples {
        &self.samples
    }

    fn example_unit(&self) -> &'static str {
        "window"
    }

    /// [`crate::checkpoint::FEATURE_MARGIN`] × the largest |value| of a GCN
    /// embedding of any view in the training windows' sequences.
    fn feature_bound(&self, net: &GcnGru, device: &Device) -> Option<f64> {
        let sequences: HashSet<usize> = self.train.iter().map(|w| w.sequence).collect();
        let robots = self.arch().robots.len();
        let mut graphs: Vec<u32> = Vec::new();
        for &s in &sequences {
            let seq = &self.set.sequences[s];
            for &f in &seq.frames {
                graphs.extend((0..robots).filter_map(|r| seq.graph_at(f, r)));
            }
        }
        graphs.sort_unstable();
        graphs.dedup();
        let mut largest = 0f64;
        for chunk in graphs.chunks(512) {
            let stars: Vec<&_> = chunk
                .iter()
                .map(|&g| &self.set.graphs[g as usize])
                .collect();
            let batch = StarBatch::new(&stars, self.arch().extra_inputs(), device);
            let values = net.embed(&batch).into_data().try_to_vec::<f32>().ok()?;
            largest = values
                .iter()
                .fold(largest, |m, v| m.max(f64::from(v.abs())));
        }
        Some(crate::checkpoint::FEATURE_MARGIN * largest.max(1e-3))
    }

    fn train_len(&self) -> usize {
        self.train.len()
    }

    fn init(&self, device: &Device) -> Result<GcnGru> {
        Ok(GcnGru::init(self.arch(), self.config.seed, device))
    }

    fn logits(
        &self,
        net: &GcnGru,
        positions: &[usize],
        _rng: &mut ChaCha8Rng,
        device: &Device,
    ) -> (Tensor<2>, Vec<usize>) {
        let windows: Vec<Window> = positions.iter().map(|&k| self.train[k]).collect();
        let a = self.arch();
        let batch = WindowBatch::new(&self.set, &windows, a.layout(), a.extra_inputs(), device);
        let truth = windows
            .iter()
            .map(|w| self.set.sequences[w.sequence].label.expect("labelled"))
            .collect();
        (net.forward(&batch, a.layout()), truth)
    }

    fn fused_step(
        &self,
        net: &GcnGru,
        positions: &[usize],
        _rng: &mut ChaCha8Rng,
        class_weights: Option<&[f32]>,
    ) -> Option<FusedStep> {
        let weights = self.fused(net, true)?;
        let windows: Vec<Window> = positions.iter().map(|&k| self.train[k]).collect();
        let step = weights.step(&self.set, &windows, class_weights, fused_ops::cores());
        Some(FusedStep {
            loss: step.loss,
            logits: step.logits,
            truth: windows
                .iter()
                .map(|w| self.set.sequences[w.sequence].label.expect("labelled"))
                .collect(),
            gradients: step.gradients,
        })
    }

    fn logits_of(&self, net: &GcnGru, part: Part, device: &Device) -> Vec<Vec<f32>> {
        let (set, windows) = self.part(part);
        match self.fused(net, false) {
            Some(weights) if !windows.is_empty() => {
                weights.logits(set, windows, fused_ops::cores())
            }
            _ => net.logits_of(self.arch(), set, windows, device),
        }
    }

    fn truth(&self, part: Part) -> Vec<usize> {
        let (set, windows) = self.part(part);
        windows
            .iter()
            .map(|w| set.sequences[w.sequence].label.expect("labelled"))
            .collect()
    }

    fn train_truth(&self) -> Vec<usize> {
        self.train
            .iter()
            .map(|w| self.set.sequences[w.sequence].label.expect("labelled"))
            .collect()
    }

    fn load(&self, ck: &Checkpoint, device: &Device) -> Result<GcnGru> {
        GcnGru::from_checkpoint(ck, device)
    }
}
