//! `hoi train`: split, train with Adam, validate, checkpoint, and report on the
//! test split with the best checkpoint.
//!
//! Reproducibility: the split, the initial weights, the per-epoch shuffles and the
//! dropout masks all derive from the config's seed (and the epoch number), never
//! from state that a kill could lose. So `--resume` from the `last` checkpoint
//! replays exactly what the uninterrupted run would have done.

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result, bail};
use burn::module::Module;
use burn::tensor::activation::log_softmax;
use burn::tensor::{Device, Int, Tensor};
use indicatif::{ProgressBar, ProgressStyle};
use rand::SeedableRng;
use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

use crate::checkpoint::{self, CardBase, EpochMetrics};
use crate::config::{Backend, Config};
use crate::data::{self, Dataset, LabelPolicy};
use crate::eval::{self, Report};
use crate::graph::{self, Batch, EncodedGraph, Encoder, Vocabulary};
use crate::model::{Architecture, EccNet};
use crate::optim::Adam;
use crate::plot::{self, Series};
use crate::{device, fsutil, weights};

/// What the command line asks for (`hoi train`).
#[derive(Debug, Clone, Default, clap::Args)]
pub struct TrainOptions {
    /// Config file (TOML); see the README's config reference.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Training data: a canonical CSV file or a seed wide-format folder.
    #[arg(long)]
    pub data: Option<PathBuf>,
    /// Separate test data (otherwise data.test_fraction of --data).
    #[arg(long)]
    pub test_data: Option<PathBuf>,
    /// Run directory [default: runs/<config name>].
    #[arg(long)]
    pub out: Option<PathBuf>,
    #[arg(long)]
    pub epochs: Option<usize>,
    #[arg(long, value_enum)]
    pub device: Option<Backend>,
    #[arg(long)]
    pub seed: Option<u64>,
    /// Continue the run in DIR from its `last` checkpoint.
    #[arg(long, value_name = "DIR", conflicts_with_all = ["config", "data", "test_data", "out", "seed"])]
    pub resume: Option<PathBuf>,
    /// Start from the trained run DIR (its config and best weights) and add the
    /// labels and object classes of --data that it has not seen: the classifier
    /// head grows, the graph layers keep their weights [default --out: DIR-taught].
    #[arg(long, value_name = "DIR", conflicts_with_all = ["config", "resume"], requires = "data")]
    pub from: Option<PathBuf>,
    /// Replace an existing run directory.
    #[arg(long)]
    pub force: bool,
    /// Print only errors.
    #[arg(long, short)]
    pub quiet: bool,
}

/// Where each sample went.
#[derive(Debug, Clone, Serialize)]
pub struct SplitSamples {
    pub train: Vec<String>,
    pub val: Vec<String>,
    pub test: Vec<String>,
}

/// Graph indices per split.
#[derive(Debug, Clone, PartialEq)]
pub struct Split {
    pub train: Vec<usize>,
    pub val: Vec<usize>,
    pub test: Vec<usize>,
}

/// Splits by sample, so that no sample has graphs on two sides. Deterministic for
/// a seed, independent of everything but the order of first appearance.
pub fn split_by_sample(
    graphs: &[data::Graph],
    test_fraction: f64,
    val_fraction: f64,
    seed: u64,
) -> Split {
    let mut samples: Vec<&str> = Vec::new();
    let mut seen = HashMap::new();
    for g in graphs {
        seen.entry(g.sample.as_str()).or_insert_with(|| {
            samples.push(g.sample.as_str());
        });
    }
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(1);
    samples.shuffle(&mut rng);
    let s = samples.len();
    let n_test = ((s as f64) * test_fraction).round() as usize;
    let n_val = (((s - n_test) as f64) * val_fraction).round() as usize;
    let side: HashMap<&str, u8> = samples
        .iter()
        .enumerate()
        .map(|(i, &name)| {
            (
                name,
                if i < n_test {
                    2
                } else if i < n_test + n_val {
                    1
                } else {
                    0
                },
            )
        })
        .collect();
    let mut split = Split {
        train: vec![],
        val: vec![],
        test: vec![],
    };
    for (i, g) in graphs.iter().enumerate() {
        match side[g.sample.as_str()] {
            2 => split.test.push(i),
            1 => split.val.push(i),
            _ => split.train.push(i),
        }
    }
    split
}

/// The order of training graphs in `epoch` (0-based).
fn epoch_order(train: &[usize], seed: u64, epoch: usize, shuffle: bool) -> Vec<usize> {
    let mut order = train.to_vec();
    if shuffle {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        rng.set_stream(1000 + epoch as u64);
        order.shuffle(&mut rng);
    }
    order
}

/// Mean cross-entropy of logits [B, C] against targets [B].
pub fn cross_entropy(logits: Tensor<2>, targets: Tensor<1, Int>) -> Tensor<1> {
    let b = targets.dims()[0];
    let picked = log_softmax(logits, 1).gather(1, targets.reshape([b, 1]));
    picked.mean().neg()
}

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
    /// Fixed node inputs from `ecc.word_vectors`, one row per object class.
    embedding_rows: Option<Vec<f32>>,
}

/// The vocabularies of a run being taught more (`--from`), and its weights.
struct Base {
    objects: Vocabulary,
    labels: Vocabulary,
    weights: Vec<crate::weights::NamedTensor>,
}

/// `base`'s names in their order, then the new ones, sorted.
fn extend(base: &Vocabulary, new: &Vocabulary) -> Vocabulary {
    let mut v = base.clone();
    for name in new.names() {
        v.push(name);
    }
    v
}

fn prepare(config: Config, base: Option<&Base>) -> Result<Prepared> {
    let Some(train_file) = config.data.path.clone() else {
        bail!("no training data: pass --data PATH or set data.path in the config");
    };
    let camera = config.camera()?;
    let train = data::load(&train_file, LabelPolicy::Required, camera.as_ref())?;
    let test = match &config.data.test_path {
        Some(p) => Some(data::load(p, LabelPolicy::Required, camera.as_ref())?),
        None => None,
    };
    // The vocabulary and label set come from the training data only.
    let objects = Vocabulary::from_names(
        train
            .graphs
            .iter()
            .flat_map(|g| g.nodes.iter().map(|n| n.object.as_str())),
    );
    let labels = Vocabulary::from_names(train.graphs.iter().filter_map(|g| g.label.as_deref()));
    // Taught from a trained run: its classes keep their indices, new ones follow.
    let (objects, labels) = match base {
        Some(b) => (extend(&b.objects, &objects), extend(&b.labels, &labels)),
        None => (objects, labels),
    };
    if labels.len() < 2 {
        bail!(
            "{}: {} label(s) in the training data; a classifier needs at least 2",
            train_file.display(),
            labels.len()
        );
    }
    let unknown_object = match &config.data.unknown_object {
        Some(name) => Some(objects.get(name).with_context(|| {
            format!("data.unknown_object = {name:?} is not an object class of the training data")
        })?),
        None => None,
    };
    let encoder = Encoder {
        objects: &objects,
        labels: &labels,
        min_nodes: config.data.min_nodes,
        max_nodes: config.data.max_nodes,
        unknown_object,
    };
    let encode_all = |d: &Dataset, file: &Path| -> Result<Vec<EncodedGraph>> {
        d.graphs
            .iter()
            .map(|g| encoder.encode(g, file).map_err(Into::into))
            .collect()
    };
    let graphs = encode_all(&train, &train_file)?;
    let (split, test_graphs) = match &test {
        Some(t) => {
            let file = config.data.test_path.clone().expect("test path set");
            let mut s = split_by_sample(&train.graphs, 0.0, config.data.val_fraction, config.seed);
            s.test.clear();
            (s, encode_all(t, &file)?)
        }
        None => (
            split_by_sample(
                &train.graphs,
                config.data.test_fraction,
                config.data.val_fraction,
                config.seed,
            ),
            Vec::new(),
        ),
    };
    let embedding_rows = match &config.ecc.word_vectors {
        Some(path) => {
            let names: Vec<&str> = objects.names().iter().map(String::as_str).collect();
            Some(crate::wordvec::table(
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
    let names = |idx: &[usize], d: &Dataset| {
        let mut v: Vec<String> = idx.iter().map(|&i| d.graphs[i].sample.clone()).collect();
        v.dedup();
        v
    };
    let samples = SplitSamples {
        train: names(&split.train, &train),
        val: names(&split.val, &train),
        test: match &test {
            Some(t) => names(&(0..t.graphs.len()).collect::<Vec<_>>(), t),
            None => names(&split.test, &train),
        },
    };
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

/// Runs `hoi train`; returns the run directory.
pub fn run(opts: &TrainOptions) -> Result<PathBuf> {
    let mut base = None;
    let (mut config, out, resume) = match (&opts.resume, &opts.from) {
        (Some(dir), _) => (Config::load(&dir.join("config.toml"))?, dir.clone(), true),
        (None, Some(from)) => {
            let ck = checkpoint::load(&checkpoint::path(from, "best"))?;
            let config = ck.card.config.clone();
            base = Some(Base {
                objects: ck.card.objects,
                labels: ck.card.labels,
                weights: ck.model,
            });
            let out = opts.out.clone().unwrap_or_else(|| {
                let mut name = from.file_name().unwrap_or_default().to_os_string();
                name.push("-taught");
                from.with_file_name(name)
            });
            (config, out, false)
        }
        (None, None) => {
            let config = match &opts.config {
                Some(p) => Config::load(p)?,
                None => Config::default(),
            };
            let out = opts.out.clone().unwrap_or_else(|| {
                let stem = opts
                    .config
                    .as_ref()
                    .and_then(|p| p.file_stem())
                    .and_then(|s| s.to_str())
                    .unwrap_or("run");
                PathBuf::from("runs").join(stem)
            });
            (config, out, false)
        }
    };
    if let Some(e) = opts.epochs {
        config.train.epochs = e;
    }
    if !resume {
        if let Some(d) = &opts.data {
            config.data.path = Some(d.clone());
        }
        if let Some(d) = &opts.test_data {
            config.data.test_path = Some(d.clone());
        }
        if let Some(s) = opts.seed {
            config.seed = s;
        }
    }
    if let Some(d) = opts.device {
        config.train.device = d;
    }
    config.validate()?;
    let p = prepare(config, base.as_ref())?;
    let device = device::select(p.config.train.device)?;

    if !resume {
        if out.join("config.toml").exists() || out.join("checkpoints").exists() {
            if !opts.force {
                bail!(
                    "{} already holds a run: pass --resume {} to continue it, --force to replace it, or --out elsewhere",
                    out.display(),
                    out.display()
                );
            }
            std::fs::remove_dir_all(&out)
                .with_context(|| format!("cannot remove {}", out.display()))?;
        }
        fsutil::write_atomic(&out.join("config.toml"), p.config.to_toml().as_bytes())?;
    } else {
        // A kill can leave temporaries of files it was replacing; the files
        // themselves are whole (old or new version).
        fsutil::remove_temporaries(&out)?;
    }
    // Deterministic from the config, so rewriting it on resume is harmless.
    fsutil::write_atomic(
        &out.join("split.json"),
        serde_json::to_string_pretty(&p.samples)?.as_bytes(),
    )?;
    let say = |s: String| {
        if !opts.quiet {
            eprintln!("{s}");
        }
    };
    say(format!(
        "hoi train: {} graphs from {} ({} train / {} val / {} test{}), {} classes, {} object classes, device {:?}",
        p.graphs.len() + p.test_graphs.len(),
        p.train_file.display(),
        p.split.train.len(),
        p.split.val.len(),
        if p.test_file.is_some() {
            p.test_graphs.len()
        } else {
            p.split.test.len()
        },
        if p.skipped_rows > 0 {
            format!(", {} wide-format rows skipped", p.skipped_rows)
        } else {
            String::new()
        },
        p.labels.len(),
        p.objects.len(),
        p.config.train.device
    ));
    train_loop(&p, &out, resume, base.as_ref(), &device, opts.quiet)?;
    Ok(out)
}

fn train_loop(
    p: &Prepared,
    out: &Path,
    resume: bool,
    taught_from: Option<&Base>,
    device: &Device,
    quiet: bool,
) -> Result<()> {
    let cfg = &p.config;
    let arch = Architecture {
        vocabulary_size: p.objects.len(),
        classes: p.labels.len(),
        edge_dim: graph::edge_dim(cfg.graph.edge_distance),
        ecc: cfg.ecc.clone(),
    };
    let base = CardBase {
        config: cfg,
        architecture: &arch,
        objects: &p.objects,
        labels: &p.labels,
    };
    let ad = device.clone().autodiff();
    let mut net = EccNet::init(&arch, cfg.seed, &ad);
    if let Some(b) = taught_from {
        net = grow(net, &b.weights)?;
    }
    let mut adam = Adam::new(cfg.train.learning_rate, cfg.train.weight_decay);
    let mut history: Vec<EpochMetrics> = Vec::new();
    let mut best: Option<(usize, f64)> = None;
    let last = checkpoint::path(out, "last");
    // A run killed before its first checkpoint resumes from the start.
    if resume && last.exists() {
        let file = last;
        let ck = checkpoint::load(&file)?;
        if ck.card.architecture != arch
            || ck.card.objects != p.objects
            || ck.card.labels != p.labels
        {
            bail!(
                "{}: the checkpoint was trained on another model or vocabulary than this config and data give",
                file.display()
            );
        }
        net = weights::assign(net, &ck.model)?;
        adam.load_state(ck.card.adam_step, &ck.adam, &ad)?;
        history = ck.card.history.clone();
        restore_seconds(out, &mut history);
        // A kill between saving `last` and writing metrics.csv leaves the file an
        // epoch behind the checkpoint: rewrite it from the checkpoint's history.
        write_metrics(out, &history)?;
        // (the fixed embedding, if any, is re-applied below: it is the same file)
        best = ck
            .card
            .best_epoch
            .map(|e| (e, history[e - 1].val_acc.unwrap_or(f64::NEG_INFINITY)));
    }
    if let Some(rows) = &p.embedding_rows {
        net = net.with_fixed_embedding(rows.clone());
    }
    let batches_per_epoch = p.split.train.len().div_ceil(cfg.train.batch_size);
    let bar = if quiet {
        ProgressBar::hidden()
    } else {
        ProgressBar::new((cfg.train.epochs * batches_per_epoch) as u64)
    };
    bar.set_style(
        ProgressStyle::with_template("{elapsed_precise} [{bar:30}] epoch {prefix} {msg}")
            .expect("valid template")
            .progress_chars("=> "),
    );
    bar.set_position((history.len() * batches_per_epoch) as u64);
    let removable = crate::augment::removable_classes(cfg, &p.objects);
    let val_graphs: Vec<EncodedGraph> = p.split.val.iter().map(|&i| p.graphs[i].clone()).collect();
    let dist = cfg.graph.edge_distance;
    for epoch in history.len()..cfg.train.epochs {
        let started = Instant::now();
        // Dropout masks come from the device RNG: seed it per epoch so a resumed run
        // draws the same masks.
        ad.seed(cfg.seed.wrapping_mul(1_000_003).wrapping_add(epoch as u64));
        bar.set_prefix(format!("{}/{}", epoch + 1, cfg.train.epochs));
        let (mut loss_sum, mut correct, mut seen) = (0.0f64, 0usize, 0usize);
        let order = epoch_order(&p.split.train, cfg.seed, epoch, cfg.train.shuffle);
        // Objects removed for this epoch (`[augment]`), from the seed and the epoch.
        let mut augment_rng = ChaCha8Rng::seed_from_u64(cfg.seed);
        augment_rng.set_stream(500_000 + epoch as u64);
        for chunk in order.chunks(cfg.train.batch_size) {
            let augmented: Vec<EncodedGraph>;
            let refs: Vec<&EncodedGraph> = if cfg.augment.remove_probability > 0.0 {
                augmented = chunk
                    .iter()
                    .map(|&i| {
                        crate::augment::drop_random(
                            &p.graphs[i],
                            &removable,
                            cfg.augment.remove_probability,
                            cfg.data.min_nodes,
                            &mut augment_rng,
                        )
                    })
                    .collect();
                augmented.iter().collect()
            } else {
                chunk.iter().map(|&i| &p.graphs[i]).collect()
            };
            let batch = Batch::new(&refs, dist, &ad);
            let targets = batch.targets.clone().expect("training graphs are labelled");
            let logits = net.forward(&batch);
            let loss = cross_entropy(logits.clone(), targets);
            let grads = loss.backward();
            net = adam.step(net, &grads);
            let loss_value = loss.into_data().try_to_vec::<f32>().expect("f32 loss")[0] as f64;
            let c = p.labels.len();
            let flat = logits.into_data().try_to_vec::<f32>().expect("f32 logits");
            correct += flat
                .chunks(c)
                .zip(&refs)
                .filter(|(row, g)| Some(eval::argmax(row)) == g.label)
                .count();
            loss_sum += loss_value * chunk.len() as f64;
            seen += chunk.len();
            bar.inc(1);
            bar.set_message(format!(
                "loss {:.4} acc {:.3}",
                loss_sum / seen as f64,
                correct as f64 / seen as f64
            ));
        }
        let n = p.split.train.len() as f64;
        let (val_loss, val_acc) = if val_graphs.is_empty() {
            (None, None)
        } else {
            let valid = net.valid();
            let probs = eval::predict(&valid, &val_graphs, dist, device);
            let (l, a) = loss_and_accuracy(&probs, &val_graphs);
            (Some(l), Some(a))
        };
        let m = EpochMetrics {
            epoch: epoch + 1,
            train_loss: loss_sum / n,
            train_acc: correct as f64 / n,
            val_loss,
            val_acc,
            seconds: Some(started.elapsed().as_secs_f64()),
        };
        bar.set_message(format!(
            "loss {:.4} acc {:.3}{}",
            m.train_loss,
            m.train_acc,
            m.val_acc
                .map_or(String::new(), |a| format!(" val_acc {a:.3}"))
        ));
        let stride = (cfg.train.epochs / 10).max(1);
        if !quiet && (m.epoch.is_multiple_of(stride) || m.epoch == cfg.train.epochs) {
            let line = format!(
                "epoch {:>4}  train_loss {:.4}  train_acc {:.4}  val_loss {}  val_acc {}  {:.2}s",
                m.epoch,
                m.train_loss,
                m.train_acc,
                m.val_loss.map_or("-".into(), |v| format!("{v:.4}")),
                m.val_acc.map_or("-".into(), |v| format!("{v:.4}")),
                m.seconds.unwrap_or(0.0)
            );
            // `println` on a hidden bar (stderr not a terminal) prints nothing.
            bar.suspend(|| eprintln!("{line}"));
        }
        // Without a validation split, the last epoch is the best one.
        let score = m.val_acc.unwrap_or(f64::INFINITY);
        let improved = best.is_none_or(|(_, b)| score > b || m.val_acc.is_none());
        history.push(m);
        if improved {
            best = Some((epoch + 1, score));
            checkpoint::save(
                &checkpoint::path(out, "best"),
                &base,
                &net,
                &adam,
                &history,
                Some(epoch + 1),
            )?;
        }
        checkpoint::save(
            &checkpoint::path(out, "last"),
            &base,
            &net,
            &adam,
            &history,
            best.map(|b| b.0),
        )?;
        write_metrics(out, &history)?;
    }
    bar.finish_and_clear();
    // The final report uses the best checkpoint on graphs it never trained or
    // selected on.
    let ck = checkpoint::load(&checkpoint::path(out, "best"))?;
    let best_net = ck.network(device)?;
    // Temperature scaling on the validation split (never on test graphs).
    let temperature = if cfg.confidence.calibrate {
        let probs = eval::predict(&best_net, &val_graphs, dist, device);
        let truth: Vec<usize> = val_graphs
            .iter()
            .map(|g| g.label.expect("labelled"))
            .collect();
        let t = eval::fit_temperature(&probs, &truth);
        checkpoint::set_temperature(&checkpoint::path(out, "best"), t)?;
        if !quiet {
            eprintln!(
                "calibrated on {} validation graphs: temperature {t:.3}",
                val_graphs.len()
            );
        }
        t
    } else {
        1.0
    };
    let test: Vec<EncodedGraph> = if p.test_file.is_some() {
        p.test_graphs.clone()
    } else {
        p.split.test.iter().map(|&i| p.graphs[i].clone()).collect()
    };
    if test.is_empty() {
        if !quiet {
            eprintln!(
                "no test split (data.test_fraction = 0 and no test data): skipping the test report"
            );
        }
        return Ok(());
    }
    let mut probs = eval::predict(&best_net, &test, dist, device);
    probs
        .iter_mut()
        .for_each(|q| eval::apply_temperature(q, temperature));
    let truth: Vec<usize> = test.iter().map(|g| g.label.expect("labelled")).collect();
    let report = Report::from_probabilities(&p.labels, &truth, &probs);
    report.write(
        &out.join("test"),
        &format!("test split, best epoch {}", ck.card.best_epoch.unwrap_or(0)),
    )?;
    let total: f64 = history.iter().filter_map(|m| m.seconds).sum();
    if !quiet {
        eprintln!(
            "\ntest report (best checkpoint, epoch {}), {:.1}s training ({:.3}s/epoch):\n{}",
            ck.card.best_epoch.unwrap_or(0),
            total,
            total / history.len().max(1) as f64,
            report.table()
        );
        eprintln!("run directory: {}", out.display());
    }
    Ok(())
}

/// Copies a trained network's weights into a larger one: every tensor of the same
/// shape as is, the old rows of the embedding, and the old columns of the
/// classifier. New classes keep their fresh initialisation.
fn grow(net: EccNet, old: &[crate::weights::NamedTensor]) -> Result<EccNet> {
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

/// Mean negative log-likelihood and accuracy of probabilities against labels.
pub fn loss_and_accuracy(probs: &[Vec<f32>], graphs: &[EncodedGraph]) -> (f64, f64) {
    let mut loss = 0.0;
    let mut hits = 0usize;
    for (p, g) in probs.iter().zip(graphs) {
        let t = g.label.expect("labelled");
        loss -= f64::from(p[t].max(1e-12)).ln();
        hits += usize::from(eval::argmax(p) == t);
    }
    let n = graphs.len().max(1) as f64;
    (loss / n, hits as f64 / n)
}

/// Takes the epoch times of a resumed run back from its `metrics.csv` (they are
/// measurements, not training state, so checkpoints do not carry them).
fn restore_seconds(out: &Path, history: &mut [EpochMetrics]) {
    let Ok(mut r) = csv::Reader::from_path(out.join("metrics.csv")) else {
        return;
    };
    for row in r.records().flatten() {
        let (Some(epoch), Some(seconds)) = (row.get(0), row.get(5)) else {
            continue;
        };
        if let (Ok(e), Ok(s)) = (epoch.parse::<usize>(), seconds.parse::<f64>())
            && (1..=history.len()).contains(&e)
        {
            history[e - 1].seconds = Some(s);
        }
    }
}

fn write_metrics(out: &Path, history: &[EpochMetrics]) -> Result<()> {
    let mut w = csv::Writer::from_writer(Vec::new());
    w.write_record([
        "epoch",
        "train_loss",
        "train_acc",
        "val_loss",
        "val_acc",
        "seconds",
    ])?;
    let opt = |v: Option<f64>| v.map_or(String::new(), |v| format!("{v:.6}"));
    for m in history {
        w.write_record([
            m.epoch.to_string(),
            format!("{:.6}", m.train_loss),
            format!("{:.6}", m.train_acc),
            opt(m.val_loss),
            opt(m.val_acc),
            m.seconds.map_or(String::new(), |s| format!("{s:.3}")),
        ])?;
    }
    fsutil::write_atomic(&out.join("metrics.csv"), &w.into_inner()?)?;
    let series = |f: fn(&EpochMetrics) -> Option<f64>| -> Vec<(f64, f64)> {
        history
            .iter()
            .filter_map(|m| f(m).map(|v| (m.epoch as f64, v)))
            .collect()
    };
    type Pick = fn(&EpochMetrics) -> Option<f64>;
    let charts: [(&str, &str, &str, Pick, Pick); 2] = [
        (
            "loss.svg",
            "loss",
            "cross-entropy",
            |m| Some(m.train_loss),
            |m| m.val_loss,
        ),
        (
            "accuracy.svg",
            "accuracy",
            "accuracy",
            |m| Some(m.train_acc),
            |m| m.val_acc,
        ),
    ];
    for (file, title, y_label, train, val) in charts {
        let svg = plot::line_chart_svg(
            title,
            y_label,
            "epoch",
            &[
                Series {
                    name: "train",
                    color: "#1f77b4",
                    points: series(train),
                },
                Series {
                    name: "validation",
                    color: "#ff7f0e",
                    points: series(val),
                },
            ],
        );
        fsutil::write_atomic(&out.join(file), svg.as_bytes())?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::data::{Graph, Node};

    fn graphs(samples: usize, frames: u64) -> Vec<Graph> {
        (0..samples)
            .flat_map(|s| {
                (0..frames).map(move |f| Graph {
                    sample: format!("s{s}"),
                    frame: f,
                    robot: "0".into(),
                    label: Some("a".into()),
                    nodes: vec![Node {
                        object: "face".into(),
                        pos: [0.0; 3],
                        line: 1,
                    }],
                })
            })
            .collect()
    }

    #[test]
    fn split_is_by_sample_seeded_and_sized() {
        let gs = graphs(100, 3);
        let s = split_by_sample(&gs, 0.2, 0.1, 7);
        assert_eq!(s.test.len(), 20 * 3);
        assert_eq!(s.val.len(), 8 * 3);
        assert_eq!(s.train.len(), 72 * 3);
        let side = |idx: &[usize]| {
            idx.iter()
                .map(|&i| gs[i].sample.clone())
                .collect::<std::collections::HashSet<_>>()
        };
        assert!(side(&s.train).is_disjoint(&side(&s.test)));
        assert!(side(&s.train).is_disjoint(&side(&s.val)));
        assert_eq!(s, split_by_sample(&gs, 0.2, 0.1, 7));
        assert_ne!(s, split_by_sample(&gs, 0.2, 0.1, 8));
    }

    #[test]
    fn grow_keeps_old_weights_rows_and_columns() {
        use crate::config::EccConfig;
        let arch = |vocabulary_size, classes| Architecture {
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

    #[test]
    fn epoch_orders_differ_by_epoch_and_repeat_by_seed() {
        let train: Vec<usize> = (0..50).collect();
        assert_eq!(
            epoch_order(&train, 1, 3, true),
            epoch_order(&train, 1, 3, true)
        );
        assert_ne!(
            epoch_order(&train, 1, 3, true),
            epoch_order(&train, 1, 4, true)
        );
        assert_eq!(epoch_order(&train, 1, 3, false), train);
    }
}
