//! The ECC model's side of training: scene graphs, split by sample, optional
//! augmentation, word vectors, and growing a trained network (`--from`).

use std::borrow::Cow;
use std::path::{Path, PathBuf};

use anyhow::{Result, bail};
use burn::module::Module;
use burn::tensor::{Device, Tensor};
use rand_chacha::ChaCha8Rng;

use crate::checkpoint::weights;
use crate::checkpoint::{Architecture, Checkpoint};
use crate::config::{Backend, Config};
use crate::data::Dataset;
use crate::data::Vocabulary;
use crate::models::ecc::encoding::{self, EncodedGraph, Encoder};
use crate::models::ecc::fused::{self, FusedEcc};
use crate::models::ecc::network::{EccArchitecture, EccNet};
use crate::models::ecc::predict;
use crate::models::fused_ops;
use crate::train::split::split;
use crate::train::{FusedStep, Learner, Part, Split, SplitSamples};

/// Everything loaded and checked before a run directory is touched.
pub(crate) struct Prepared {
    config: Config,
    train_file: PathBuf,
    test_file: Option<PathBuf>,
    objects: Vocabulary,
    labels: Vocabulary,
    graphs: Vec<EncodedGraph>,
    test_graphs: Vec<EncodedGraph>,
    split: Split,
    samples: SplitSamples,
    skipped_rows: usize,
    /// Fixed node inputs from `ecc.word_vectors`, one row per object class.
    embedding_rows: Option<Vec<f32>>,
}

/// The vocabularies of a run being taught more (`--from`), and its weights.
pub(crate) struct EccBase {
    pub objects: Vocabulary,
    pub labels: Vocabulary,
    pub weights: Vec<crate::checkpoint::weights::NamedTensor>,
}

/// `base`'s names in their order, then the new ones, sorted.
fn extend(base: &Vocabulary, new: &Vocabulary) -> Vocabulary {
    let mut v = base.clone();
    for name in new.names() {
        v.push(name);
    }
    v
}

/// `--from` teaches a run more classes of the same setting; data that shares
/// no object class and no label with it is most likely another task, and the
/// merged model would answer both badly without a word.
fn warn_if_unrelated(base: &EccBase, objects: &Vocabulary, labels: &Vocabulary) {
    let shares =
        |old: &Vocabulary, new: &Vocabulary| new.names().iter().any(|n| old.get(n).is_some());
    if !shares(&base.objects, objects) && !shares(&base.labels, labels) {
        eprintln!(
            "warning: --from: the new data shares no object class and no label with the run \
             (it knows objects {} and labels {}; the data has objects {} and labels {}); \
             the model will answer both tasks: train afresh (without --from) if they are unrelated",
            base.objects.names().join(", "),
            base.labels.names().join(", "),
            objects.names().join(", "),
            labels.names().join(", ")
        );
    }
}

fn prepare(config: Config, base: Option<&EccBase>) -> Result<Prepared> {
    let crate::models::TrainingData {
        file: train_file,
        data: train,
        objects,
        labels,
    } = crate::models::TrainingData::load(&config)?;
    let test = match &config.data.test_path {
        Some(p) => Some(config.load_data(p, crate::data::LabelPolicy::Required)?),
        None => None,
    };
    if let Some(b) = base {
        warn_if_unrelated(b, &objects, &labels);
    }
    // Taught from a trained run: its classes keep their indices, new ones follow.
    let (objects, labels) = match base {
        Some(b) => (extend(&b.objects, &objects), extend(&b.labels, &labels)),
        None => (objects, labels),
    };
    crate::models::check_labels(&labels, &train_file)?;
    let unknown_object = crate::models::unknown_object_class(&config, &objects)?;
    let encoder = Encoder {
        objects: &objects,
        labels: &labels,
        min_nodes: config.data.min_nodes,
        max_nodes: config.data.max_nodes,
        max_position: config.data.max_position,
        unknown_object,
    };
    let encode_all = |d: &Dataset, file: &Path| -> Result<Vec<EncodedGraph>> {
        d.graphs
            .iter()
            .map(|g| encoder.encode(g, file).map_err(Into::into))
            .collect()
    };
    let graphs = encode_all(&train, &train_file)?;
    let test_fraction = if test.is_some() {
        0.0
    } else {
        config.data.test_fraction
    };
    let split = split(&train, &config.data, test_fraction, config.seed)?;
    let test_graphs = match &test {
        Some(t) => {
            let file = config.data.test_path.clone().expect("test path set");
            let encoded = encode_all(t, &file)?;
            crate::data::note_unseen(&t.graphs, &objects, config.data.unknown_object.as_deref());
            encoded
        }
        None => Vec::new(),
    };
    let embedding_rows = match &config.ecc.word_vectors {
        Some(path) => {
            let names: Vec<&str> = objects.names().iter().map(String::as_str).collect();
            Some(crate::data::wordvec::table(
                path,
                &names,
                config.ecc.embedding_dim,
            )?)
        }
        None => None,
    };
    if config.confidence.calibrate && split.val.is_empty() {
        bail!("confidence.calibrate needs a validation split: set data.val_fraction above 0");
    }
    if split.train.is_empty() {
        bail!("the split leaves no training graphs: lower data.test_fraction or data.val_fraction");
    }
    let samples = split.samples(&train.graphs, test.as_ref().map(|t| t.graphs.as_slice()));
    Ok(Prepared {
        test_file: config.data.test_path.clone(),
        config,
        train_file,
        objects,
        labels,
        graphs,
        test_graphs,
        split,
        samples,
        skipped_rows: train.skipped_rows + test.map_or(0, |t| t.skipped_rows),
        embedding_rows,
    })
}

/// The labels of `graphs` in `order`.
fn truth_of(graphs: &[&EncodedGraph], order: &[usize]) -> Vec<usize> {
    order
        .iter()
        .map(|&i| graphs[i].label.expect("training graphs are labelled"))
        .collect()
}

/// The ECC network on scene graphs.
pub(crate) struct EccLearner {
    p: Prepared,
    architecture: Architecture,
    removable: Vec<bool>,
    val: Vec<EncodedGraph>,
    test: Vec<EncodedGraph>,
}

impl EccLearner {
    pub(crate) fn new(config: Config, base: Option<&EccBase>) -> Result<Self> {
        let p = prepare(config, base)?;
        let architecture = Architecture::Ecc(EccArchitecture {
            vocabulary_size: p.objects.len(),
            classes: p.labels.len(),
            edge_dim: encoding::edge_dim(p.config.graph.edge_distance),
            ecc: p.config.ecc.clone(),
        });
        let removable = crate::data::augment::removable_classes(&p.config, &p.objects);
        let val = p.split.val.iter().map(|&i| p.graphs[i].clone()).collect();
        let test = if p.test_file.is_some() {
            p.test_graphs.clone()
        } else {
            p.split.test.iter().map(|&i| p.graphs[i].clone()).collect()
        };
        Ok(Self {
            p,
            architecture,
            removable,
            val,
            test,
        })
    }

    /// The encoded graphs of the test split (or test file).
    pub(crate) fn test_graphs(&self) -> &[EncodedGraph] {
        &self.test
    }

    /// Why the fused pass (`models::ecc::fused`) cannot run this network on
    /// this device (`training`: the step, not only the forward pass).
    fn not_fused(&self, training: bool) -> Option<&'static str> {
        let cfg = &self.p.config;
        if cfg.train.device == Backend::Wgpu {
            return Some("the GPU");
        }
        let arch = self
            .architecture
            .ecc()
            .expect("an ECC learner's architecture");
        fused::unsupported(arch, cfg.graph.edge_distance, training)
    }

    /// `net`'s weights laid out for the fused pass, where `train.fused` asks
    /// for it and it covers the network.
    fn fused(&self, net: &EccNet, training: bool) -> Option<FusedEcc> {
        if !self.p.config.train.fused || self.not_fused(training).is_some() {
            return None;
        }
        let arch = self
            .architecture
            .ecc()
            .expect("an ECC learner's architecture");
        let trained_embedding = training && self.p.embedding_rows.is_none();
        Some(
            FusedEcc::new(arch, &weights::collect(net), trained_embedding)
                .expect("the network's own tensors"),
        )
    }

    /// The training graphs at `positions`, with objects removed where
    /// `[augment]` asks (drawn from `rng`, the epoch's augmentation RNG).
    fn batch<'a>(
        &'a self,
        positions: &[usize],
        rng: &mut ChaCha8Rng,
    ) -> Vec<Cow<'a, EncodedGraph>> {
        let (p, cfg) = (&self.p, &self.p.config);
        let picked = positions.iter().map(|&k| &p.graphs[p.split.train[k]]);
        if cfg.augment.remove_probability > 0.0 {
            picked
                .map(|g| {
                    Cow::Owned(crate::data::augment::drop_random(
                        g,
                        &self.removable,
                        cfg.augment.remove_probability,
                        cfg.data.min_nodes,
                        rng,
                    ))
                })
                .collect()
        } else {
            picked.map(Cow::Borrowed).collect()
        }
    }

    fn part(&self, part: Part) -> &[EncodedGraph] {
        match part {
            Part::Val => &self.val,
            Part::Test => &self.test,
        }
    }
}

impl Learner for EccLearner {
    type Net = EccNet;

    fn config(&self) -> &Config {
        &self.p.config
    }

    fn card_base(&self) -> (&Architecture, &Vocabulary, &Vocabulary) {
        (&self.architecture, &self.p.objects, &self.p.labels)
    }

    fn summary(&self) -> String {
        let p = &self.p;
        format!(
            "hoi train: {} graphs from {} ({} train / {} val / {} test{}; split by {}), {} classes, {} object classes, device {:?}{}",
            p.graphs.len() + p.test_graphs.len(),
            p.train_file.display(),
            p.split.train.len(),
            p.split.val.len(),
            self.test.len(),
            if p.skipped_rows > 0 {
                format!(", {} wide-format rows skipped", p.skipped_rows)
            } else {
                String::new()
            },
            p.split.rule,
            p.labels.len(),
            p.objects.len(),
            p.config.train.device,
            match (p.config.train.fused, self.not_fused(true)) {
                (false, _) => ", autodiff".to_string(),
                (true, None) => ", fused training step".to_string(),
                (true, Some(why)) => format!(", autodiff (train.fused does not cover {why})"),
            }
        )
    }

    fn samples(&self) -> &SplitSamples {
        &self.p.samples
    }

    fn train_len(&self) -> usize {
        self.p.split.train.len()
    }

    fn init(&self, device: &Device) -> Result<EccNet> {
        Ok(EccNet::init(
            self.architecture.ecc()?,
            self.p.config.seed,
            device,
        ))
    }

    fn finish(&self, net: EccNet) -> EccNet {
        match &self.p.embedding_rows {
            Some(rows) => net.with_fixed_embedding(rows.clone()),
            None => net,
        }
    }

    fn logits(
        &self,
        net: &EccNet,
        positions: &[usize],
        rng: &mut ChaCha8Rng,
        device: &Device,
    ) -> (Tensor<2>, Vec<usize>) {
        let graphs = self.batch(positions, rng);
        let refs: Vec<&EncodedGraph> = graphs.iter().map(|g| g.as_ref()).collect();
        let edge_distance = self.p.config.graph.edge_distance;
        let (logits, order) = net.forward_by_size(&refs, edge_distance, device);
        (logits, truth_of(&refs, &order))
    }

    fn fused_step(
        &self,
        net: &EccNet,
        positions: &[usize],
        rng: &mut ChaCha8Rng,
        class_weights: Option<&[f32]>,
    ) -> Option<FusedStep> {
        let weights = self.fused(net, true)?;
        let graphs = self.batch(positions, rng);
        let refs: Vec<&EncodedGraph> = graphs.iter().map(|g| g.as_ref()).collect();
        let step = weights.step(&refs, class_weights, fused_ops::cores());
        Some(FusedStep {
            loss: step.loss,
            truth: truth_of(&refs, &step.order),
            logits: step.logits,
            gradients: step.gradients,
        })
    }

    fn logits_of(&self, net: &EccNet, part: Part, device: &Device) -> Vec<Vec<f32>> {
        let graphs = self.part(part);
        match self.fused(net, false) {
            Some(weights) => predict::fused_logits(&weights, graphs),
            None => predict::logits(net, graphs, self.p.config.graph.edge_distance, device),
        }
    }

    fn truth(&self, part: Part) -> Vec<usize> {
        self.part(part)
            .iter()
            .map(|g| g.label.expect("labelled"))
            .collect()
    }

    fn train_truth(&self) -> Vec<usize> {
        self.p
            .split
            .train
            .iter()
            .map(|&i| self.p.graphs[i].label.expect("labelled"))
            .collect()
    }

    fn load(&self, ck: &Checkpoint, device: &Device) -> Result<EccNet> {
        ck.network(device)
    }
}

/// Copies a trained network's weights into a larger one: every tensor of the same
/// shape as is, the old rows of the embedding, and the old columns of the
/// classifier. New classes keep their fresh initialisation.
pub(crate) fn grow<M: Module>(
    net: M,
    old: &[crate::checkpoint::weights::NamedTensor],
) -> Result<M> {
    let mut tensors = weights::collect(&net);
    for t in &mut tensors {
        let Some(o) = old.iter().find(|o| o.name == t.name) else {
            bail!(
                "--from: the trained run has no tensor {:?}: another architecture",
                t.name
            );
        };
        if o.shape == t.shape {
            t.values.clone_from(&o.values);
        } else if t.shape.len() == 2 && o.shape[1] == t.shape[1] && o.shape[0] <= t.shape[0] {
            // More rows: the embedding with new object classes.
            t.values[..o.values.len()].copy_from_slice(&o.values);
        } else if t.shape.len() == 2 && o.shape[0] == t.shape[0] && o.shape[1] <= t.shape[1] {
            // More columns: the classifier [in, classes] with new labels.
            let (cols_old, cols_new) = (o.shape[1], t.shape[1]);
            for r in 0..t.shape[0] {
                t.values[r * cols_new..r * cols_new + cols_old]
                    .copy_from_slice(&o.values[r * cols_old..(r + 1) * cols_old]);
            }
        } else if t.shape.len() == 1 && o.shape[0] <= t.shape[0] {
            t.values[..o.values.len()].copy_from_slice(&o.values);
        } else {
            bail!(
                "--from: tensor {:?} is {:?} in the trained run and {:?} here",
                t.name,
                o.shape,
                t.shape
            );
        }
    }
    weights::assign(net, &tensors)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn grow_keeps_old_weights_rows_and_columns() {
        use crate::config::EccConfig;
        let arch = |vocabulary_size, classes| EccArchitecture {
            vocabulary_size,
            classes,
            edge_dim: 3,
            ecc: EccConfig {
                embedding_dim: 4,
                widths: vec![3, 5],
                fc: vec![6],
                ..EccConfig::default()
            },
        };
        let device = Device::flex();
        let old = weights::collect(&EccNet::init(&arch(3, 2), 1, &device));
        let grown = weights::collect(&grow(EccNet::init(&arch(4, 3), 2, &device), &old).unwrap());
        let get =
            |ts: &[weights::NamedTensor], n: &str| ts.iter().find(|t| t.name == n).unwrap().clone();
        assert_eq!(get(&grown, "layers.1.root"), get(&old, "layers.1.root"));
        assert_eq!(
            get(&grown, "embedding").values[..12],
            get(&old, "embedding").values[..]
        );
        let (g, o) = (get(&grown, "head.1.weight"), get(&old, "head.1.weight"));
        assert_eq!((g.shape.clone(), o.shape.clone()), (vec![6, 3], vec![6, 2]));
        for r in 0..6 {
            assert_eq!(g.values[r * 3..r * 3 + 2], o.values[r * 2..r * 2 + 2]);
        }
    }
}
