//! The training side every model of single scene graphs shares (ECC, GAT):
//! the training file and a test file loaded and encoded, split by sample or
//! group so that no recording sits on both sides, batches with objects
//! removed where `[augment]` asks, and the labels of each part.

use std::borrow::Cow;
use std::path::{Path, PathBuf};

use anyhow::{Result, bail};
use rand_chacha::ChaCha8Rng;

use super::encoding::{EncodedGraph, Encoder};
use crate::config::Config;
use crate::data::Dataset;
use crate::data::Vocabulary;
use crate::train::split::{Member, members as members_of, split_of};
use crate::train::{Part, Split, SplitSamples, TaughtFrom};

/// Everything loaded and checked before a run directory is touched.
struct Prepared {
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
    /// Canonical rows dropped for a low `confidence`.
    masked_rows: usize,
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
fn warn_if_unrelated(base: &TaughtFrom, objects: &Vocabulary, labels: &Vocabulary) {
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

fn prepare(config: Config, base: Option<&TaughtFrom>) -> Result<Prepared> {
    let crate::models::training_data::TrainingData {
        file: train_file,
        data: mut train,
        objects,
        labels,
    } = crate::models::training_data::TrainingData::load_packed(&config)?;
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
    crate::models::training_data::check_labels(&labels, &train_file)?;
    let unknown_object = crate::models::training_data::unknown_object_class(&config, &objects)?;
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
    // One graph unpacked at a time, encoded and fingerprinted, its nodes
    // then dropped: the training file is never held twice.
    let mut graphs = Vec::with_capacity(train.len());
    let mut fingerprints = Vec::with_capacity(train.len());
    for i in 0..train.len() {
        let g = train.take_graph(i);
        graphs.push(encoder.encode(&g, &train_file)?);
        fingerprints.push(crate::data::fingerprint::of_graph(&g));
    }
    let members: Vec<Member> = (0..train.len())
        .map(|i| Member {
            sample: train.sample(i),
            number: train.sample_number(i),
            label: train.label(i),
        })
        .collect();
    let test_fraction = if test.is_some() {
        0.0
    } else {
        config.data.test_fraction
    };
    let split = split_of(
        &members,
        &train.rest.groups,
        &config.data,
        test_fraction,
        config.seed,
    )?;
    let test_graphs = match &test {
        Some(t) => {
            let file = config.data.test_path.clone().expect("test path set");
            let encoded = encode_all(t, &file)?;
            crate::data::note_unseen(&t.graphs, &objects, config.data.unknown_object.as_deref());
            encoded
        }
        None => Vec::new(),
    };
    if config.confidence.calibrate && split.val.is_empty() {
        bail!("confidence.calibrate needs a validation split: set data.val_fraction above 0");
    }
    if split.train.is_empty() {
        bail!("the split leaves no training graphs: lower data.test_fraction or data.val_fraction");
    }
    // Each sample's fingerprint, its graphs' chained in order.
    let mut of_sample = vec![0; train.samples()];
    for (m, graph) in members.iter().zip(fingerprints) {
        of_sample[m.number] = crate::data::fingerprint::chain(of_sample[m.number], graph);
    }
    let test_members = test.as_ref().map(|t| members_of(&t.graphs));
    let samples = split.samples_of(&members, &of_sample, test_members.as_deref());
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
        skipped_rows: train.rest.skipped_rows + test.as_ref().map_or(0, |t| t.skipped_rows),
        masked_rows: train.rest.masked_rows + test.as_ref().map_or(0, |t| t.masked_rows),
    })
}

/// The labels of `graphs` in `order`.
pub(crate) fn truth_of(graphs: &[&EncodedGraph], order: &[usize]) -> Vec<usize> {
    order
        .iter()
        .map(|&i| graphs[i].label.expect("training graphs are labelled"))
        .collect()
}

/// A run's scene graphs, encoded and split, before any network is built.
pub(crate) struct SceneGraphs {
    p: Prepared,
    removable: Vec<bool>,
    val: Vec<EncodedGraph>,
    test: Vec<EncodedGraph>,
}

impl SceneGraphs {
    /// Loads, encodes and splits `config`'s data (with `base`'s classes first
    /// when a trained run is taught more, `--from`).
    pub(crate) fn new(config: Config, base: Option<&TaughtFrom>) -> Result<Self> {
        let mut p = prepare(config, base)?;
        let removable = crate::data::augment::removable_classes(&p.config.removal(), &p.objects);
        // Moved, not copied: training reads `p.graphs` at training indices
        // only, so the held-out graphs leave an empty graph behind.
        let mut take = |i: usize| std::mem::take(&mut p.graphs[i]);
        let val = p.split.val.iter().map(|&i| take(i)).collect();
        let test = if p.test_file.is_some() {
            std::mem::take(&mut p.test_graphs)
        } else {
            p.split.test.iter().map(|&i| take(i)).collect()
        };
        Ok(Self {
            p,
            removable,
            val,
            test,
        })
    }

    pub(crate) fn config(&self) -> &Config {
        &self.p.config
    }

    pub(crate) fn objects(&self) -> &Vocabulary {
        &self.p.objects
    }

    pub(crate) fn labels(&self) -> &Vocabulary {
        &self.p.labels
    }

    pub(crate) fn samples(&self) -> &SplitSamples {
        &self.p.samples
    }

    pub(crate) fn train_len(&self) -> usize {
        self.p.split.train.len()
    }

    /// The encoded graphs of the test split (or test file).
    pub(crate) fn test_graphs(&self) -> &[EncodedGraph] {
        &self.test
    }

    /// The start-of-run line: what was loaded and how it was split, then
    /// `how` (the training step the model runs).
    pub(crate) fn summary(&self, how: &str) -> String {
        let p = &self.p;
        format!(
            "hoi train: {} graphs from {} ({} train / {} val / {} test{}{}; split by {}), {} classes, {} object classes, device {:?}{how}",
            p.graphs.len()
                + if p.test_file.is_some() {
                    self.test.len()
                } else {
                    0
                },
            p.train_file.display(),
            p.split.train.len(),
            p.split.val.len(),
            self.test.len(),
            if p.skipped_rows > 0 {
                format!(", {} wide-format rows skipped", p.skipped_rows)
            } else {
                String::new()
            },
            if p.masked_rows > 0 {
                format!(
                    ", {} rows below data.min_keypoint_confidence masked",
                    p.masked_rows
                )
            } else {
                String::new()
            },
            p.split.rule,
            p.labels.len(),
            p.objects.len(),
            p.config.train.device,
        )
    }

    /// The training graphs at `positions`, with objects removed where
    /// `[augment]` asks (drawn from `rng`, the epoch's augmentation RNG).
    pub(crate) fn batch<'a>(
        &'a self,
        positions: &[usize],
        rng: &mut ChaCha8Rng,
    ) -> Vec<Cow<'a, EncodedGraph>> {
        let (p, cfg) = (&self.p, &self.p.config);
        let picked = positions.iter().map(|&k| &p.graphs[p.split.train[k]]);
        if cfg.augment.remove_probability > 0.0 {
            picked
                .map(|g| {
                    Cow::Owned(super::encoding::drop_random(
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

    pub(crate) fn part(&self, part: Part) -> &[EncodedGraph] {
        match part {
            Part::Val => &self.val,
            Part::Test => &self.test,
        }
    }

    pub(crate) fn truth(&self, part: Part) -> Vec<usize> {
        self.part(part)
            .iter()
            .map(|g| g.label.expect("labelled"))
            .collect()
    }

    pub(crate) fn train_truth(&self) -> Vec<usize> {
        self.p
            .split
            .train
            .iter()
            .map(|&i| self.p.graphs[i].label.expect("labelled"))
            .collect()
    }
}
