//! `hoi train`: split, train with Adam, validate, checkpoint, and report on the
//! test split with the best checkpoint. One loop for every model: each family
//! ([`crate::models::Family`]) brings a [`Learner`] (`models/*/learner.rs`:
//! scene graphs for ECC and GAT, windows of sequences for GCN-GRU).
//!
//! Reproducibility: the split, the initial weights, the per-epoch shuffles and the
//! dropout masks all derive from the config's seed (and the epoch number), never
//! from state that a kill could lose. So `--resume` from the `last` checkpoint
//! replays exactly what the uninterrupted run would have done.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result, bail};
use burn::module::Module;
use burn::tensor::activation::log_softmax;
use burn::tensor::{Device, Int, Tensor, TensorData};
use indicatif::{ProgressBar, ProgressStyle};
use rand::SeedableRng;
use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;

use crate::checkpoint::weights;
use crate::checkpoint::{self, Architecture, CardBase, EpochMetrics};
use crate::config::{Backend, Config};
use crate::data::Vocabulary;
use crate::report::plot::{self, Series};
use crate::report::{self, Report};
use crate::train::optim::Adam;
use crate::{device, files};
use writer::{Op, Writer};

pub mod controls;
pub mod cv;
pub mod interrupt;
pub mod optim;
pub mod split;
pub(crate) mod writer;

pub use split::{Split, SplitSamples};

/// What `hoi train` is asked for (its flags, in `cli/train.rs`): a new run
/// from a config, `resume` an interrupted one, or `from` a trained run taught
/// the new labels and objects of `data`. `None` keeps the config's value.
#[derive(Debug, Clone, Default)]
pub struct TrainOptions {
    pub config: Option<PathBuf>,
    pub data: Option<PathBuf>,
    pub test_data: Option<PathBuf>,
    /// The run directory [default: runs/<config name>].
    pub out: Option<PathBuf>,
    /// Epochs in all; with `resume`, the run's new total.
    pub epochs: Option<usize>,
    pub device: Option<Backend>,
    pub seed: Option<u64>,
    pub split: Option<crate::config::SplitRule>,
    /// `KEY=VALUE` config overrides, checked like the file.
    pub sets: Vec<String>,
    pub resume: Option<PathBuf>,
    pub from: Option<PathBuf>,
    /// Replace the run in `out` (hoi's own files only).
    pub force: bool,
    pub quiet: bool,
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

/// Class indices as a target tensor for [`cross_entropy`].
pub fn targets(truth: &[usize], device: &Device) -> Tensor<1, Int> {
    let t: Vec<i64> = truth.iter().map(|&t| t as i64).collect();
    Tensor::from_data(TensorData::new(t, [truth.len()]), device)
}

/// Mean cross-entropy of logits [B, C] against targets [B].
pub fn cross_entropy(logits: Tensor<2>, targets: Tensor<1, Int>) -> Tensor<1> {
    let b = targets.dims()[0];
    let picked = log_softmax(logits, 1).gather(1, targets.reshape([b, 1]));
    picked.mean().neg()
}

/// The class weights of [`controls::class_weights`], on the host (for a
/// fused step) and on the device (for autodiff).
pub(crate) struct LossWeights {
    host: Vec<f32>,
    tensor: Tensor<1>,
}

impl LossWeights {
    fn new(w: Vec<f32>, device: &Device) -> Self {
        let n = w.len();
        Self {
            tensor: Tensor::from_data(TensorData::new(w.clone(), [n]), device),
            host: w,
        }
    }
}

/// A training step computed without autodiff (see [`Learner::fused_step`]).
pub(crate) struct FusedStep {
    /// The batch's (class-weighted) mean cross-entropy.
    pub loss: f64,
    /// Logits, one row per example, in the order of `truth`.
    pub logits: Vec<f32>,
    pub truth: Vec<usize>,
    /// Every trained parameter's gradient, by parameter path, flattened.
    pub gradients: std::collections::BTreeMap<String, Vec<f32>>,
}

/// Cross-entropy with a weight per class, PyTorch's weighted mean:
/// Σ w_y · (−ln p_y) / Σ w_y over the batch.
pub fn weighted_cross_entropy(
    logits: Tensor<2>,
    targets: Tensor<1, Int>,
    weights: Tensor<1>,
) -> Tensor<1> {
    let [b, _] = logits.dims();
    let picked = log_softmax(logits, 1)
        .gather(1, targets.clone().reshape([b, 1]))
        .reshape([b]);
    let w = weights.select(0, targets);
    (picked * w.clone()).sum().neg() / w.sum()
}

/// Runs `hoi train`; returns the run directory.
pub fn run(opts: &TrainOptions) -> Result<PathBuf> {
    let started = Instant::now();
    let mut base = None;
    let (mut config, out, resume) = match (&opts.resume, &opts.from) {
        (Some(dir), _) => (Config::load(&dir.join("config.toml"))?, dir.clone(), true),
        (None, Some(from)) => {
            let ck = checkpoint::load(&checkpoint::path(from, "best"))?;
            let config = ck.card.config.clone().with_sets(&opts.sets)?;
            base = Some(TaughtFrom {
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
            let config = Config::resolve(opts.config.as_deref(), &opts.sets)?;
            let out = opts
                .out
                .clone()
                .unwrap_or_else(|| default_run_dir(opts.config.as_deref(), ""));
            (config, out, false)
        }
    };
    if let Some(e) = opts.epochs {
        // The cosine's length is the run's epochs: changed mid-run, the rate
        // would jump back up and a later resume would compute another one.
        if resume
            && config.train.schedule == crate::config::Schedule::Cosine
            && e != config.train.epochs
        {
            bail!(
                "--resume --epochs {e}: this run's cosine schedule spans its {} epochs; a longer run is a new run (hoi train --config {}/config.toml --out NEW)",
                config.train.epochs,
                out.display()
            );
        }
        config.train.epochs = e;
    }
    if !resume {
        opts.override_data(&mut config)?;
    }
    if let Some(d) = opts.device {
        config.train.device = d;
    }
    config.validate()?;
    let run = RunStart {
        out: out.clone(),
        resume,
        force: opts.force,
        quiet: opts.quiet,
        taught_from: base,
        started,
    };
    crate::models::family(config.model).train(config, &run)?;
    Ok(out)
}

/// What a run starts from, besides its config: where it goes, whether it
/// continues one there (`--resume`) or may replace one (`--force`), and the
/// trained run it is taught more from (`--from`).
pub struct RunStart {
    pub out: PathBuf,
    pub resume: bool,
    pub force: bool,
    pub quiet: bool,
    pub taught_from: Option<TaughtFrom>,
    /// When the command started (its time line covers everything).
    pub started: Instant,
}

/// The vocabularies of a run being taught more (`--from`), and its weights.
pub struct TaughtFrom {
    pub objects: Vocabulary,
    pub labels: Vocabulary,
    pub weights: Vec<crate::checkpoint::weights::NamedTensor>,
}

impl RunStart {
    /// The error of a family that cannot grow a trained run (`kind`).
    pub fn refuse_taught_from(&self, kind: &str) -> Result<()> {
        if self.taught_from.is_some() {
            bail!(
                "--from (teaching a trained run more classes) is for ecc and gat models; train a {kind} model afresh on the new data"
            );
        }
        Ok(())
    }
}

impl TrainOptions {
    /// What the flags say of a new run's data and split (`--data`,
    /// `--test-data`, `--seed`, `--split`), over the config's; data paths are
    /// stored absolute in the run's config.toml, so that `--resume` finds the
    /// data from any working folder.
    pub(crate) fn override_data(&self, config: &mut Config) -> Result<()> {
        if let Some(d) = &self.data {
            config.data.path = Some(d.clone());
        }
        if let Some(d) = &self.test_data {
            config.data.test_path = Some(d.clone());
        }
        if let Some(s) = self.seed {
            config.seed = s;
        }
        if let Some(rule) = self.split {
            config.data.split = rule;
        }
        for path in [&mut config.data.path, &mut config.data.test_path]
            .into_iter()
            .flatten()
        {
            *path = std::path::absolute(&*path)
                .with_context(|| format!("cannot resolve {}", path.display()))?;
        }
        Ok(())
    }
}

/// `runs/<config name><suffix>`: where a run goes without `--out`.
pub(crate) fn default_run_dir(config: Option<&Path>, suffix: &str) -> PathBuf {
    let stem = config
        .and_then(|p| p.file_stem())
        .and_then(|s| s.to_str())
        .unwrap_or("run");
    PathBuf::from("runs").join(format!("{stem}{suffix}"))
}

/// Which held-out part of the data a prediction is for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Part {
    Val,
    Test,
}

/// A model family as the training loop sees it (each family's `learner.rs`:
/// the ECC and GAT networks on scene graphs, the GCN-GRU network on windows
/// of sequences), built by [`crate::models::Family::train`].
pub(crate) trait Learner {
    type Net: Module;
    fn config(&self) -> &Config;
    fn card_base(&self) -> (&Architecture, &Vocabulary, &Vocabulary);
    /// One line for the start of the run: what was loaded and how it was split.
    fn summary(&self) -> String;
    /// Where each sample went (`split.json`).
    fn samples(&self) -> &SplitSamples;
    fn train_len(&self) -> usize;
    /// A fresh network, weights drawn from the config's seed.
    fn init(&self, device: &Device) -> Result<Self::Net>;
    /// Applied after `init` and after loading weights (fixed embeddings).
    fn finish(&self, net: Self::Net) -> Self::Net {
        net
    }
    /// Logits [B, classes] and targets of the training examples at `positions`
    /// (indices into the training split). `rng` is the epoch's augmentation RNG.
    fn logits(
        &self,
        net: &Self::Net,
        positions: &[usize],
        rng: &mut ChaCha8Rng,
        device: &Device,
    ) -> (Tensor<2>, Vec<usize>);
    /// The step of [`Learner::logits`] with its loss and gradients computed
    /// by a hand-written backward pass, where the model has one for this
    /// configuration and device (`class_weights` by class); `None`: the
    /// loop uses burn's autodiff. It must draw from `rng` as `logits` does.
    fn fused_step(
        &self,
        _net: &Self::Net,
        _positions: &[usize],
        _rng: &mut ChaCha8Rng,
        _class_weights: Option<&[f32]>,
    ) -> Option<FusedStep> {
        None
    }
    /// Class logits of every example of `part`, in order.
    fn logits_of(&self, net: &Self::Net, part: Part, device: &Device) -> Vec<Vec<f32>>;
    /// The label of every example of `part`.
    fn truth(&self, part: Part) -> Vec<usize>;
    /// The label of every training example (class weights).
    fn train_truth(&self) -> Vec<usize>;
    /// The network of a checkpoint of this run.
    fn load(&self, ck: &checkpoint::Checkpoint, device: &Device) -> Result<Self::Net>;
    /// What one example is called in reports (`graph`, `window`).
    fn example_unit(&self) -> &'static str {
        "graph"
    }
    /// The largest magnitude `net`'s shared features (what a robot sends its
    /// fleet) reach on the training split, for models that share any: the
    /// card keeps it, so a robot can refuse a peer's values far beyond it.
    fn feature_bound(&self, _net: &Self::Net, _device: &Device) -> Option<f64> {
        None
    }
}

/// Trains `config` into the run directory `out`, replacing a run there (for
/// commands that train many models, such as `hoi ablate`).
pub fn train_config(config: Config, out: &Path, quiet: bool) -> Result<()> {
    let run = RunStart {
        out: out.to_path_buf(),
        resume: false,
        force: true,
        quiet,
        taught_from: None,
        started: Instant::now(),
    };
    config.validate()?;
    crate::models::family(config.model).train(config, &run)
}

/// Creates (or, resuming, tidies) the run directory, then trains.
pub(crate) fn start<L: Learner>(learner: &L, run: &RunStart) -> Result<()> {
    let (out, resume, force, quiet, started) = (
        run.out.as_path(),
        run.resume,
        run.force,
        run.quiet,
        run.started,
    );
    let taught_from = run.taught_from.as_ref().map(|t| t.weights.clone());
    let device = device::select(learner.config().train.device)?;
    let cfg = learner.config();
    // Before the run directory is touched: a table may name a label the data
    // does not have.
    let weights =
        controls::class_weights(&cfg.train, learner.card_base().2, &learner.train_truth())?;
    if cfg.train.patience > 0 && learner.truth(Part::Val).is_empty() {
        bail!(
            "train.patience = {}: early stopping watches the validation split; set data.val_fraction above 0",
            cfg.train.patience
        );
    }
    if !resume {
        prepare_run_dir(out, force, learner.config())?;
        files::write_atomic(
            &out.join("config.toml"),
            learner.config().to_toml().as_bytes(),
        )?;
    } else {
        // A kill can leave temporaries of files it was replacing; the files
        // themselves are whole (old or new version).
        files::remove_temporaries(out)?;
    }
    // Deterministic from the config, so rewriting it on resume is harmless.
    files::write_atomic(
        &out.join("split.json"),
        serde_json::to_string_pretty(learner.samples())?.as_bytes(),
    )?;
    if !quiet {
        eprintln!("{}", learner.summary());
    }
    let load = started.elapsed().as_secs_f64();
    let phases = fit(learner, out, resume, taught_from, weights, &device, quiet)?;
    if !quiet {
        let phases = Phases { load, ..phases };
        eprintln!("{}", phases.line(started.elapsed().as_secs_f64()));
    }
    Ok(())
}

/// Makes `out` ready for a new run without touching a file hoi did not write:
/// refuses the working folder (or one above it) and any folder holding files
/// that are not hoi's, and with `force` removes the run files of an earlier run
/// (never its data, never the data this run reads).
fn prepare_run_dir(out: &Path, force: bool, config: &Config) -> Result<()> {
    if let (Ok(here), Ok(dir)) = (std::env::current_dir(), std::fs::canonicalize(out))
        && here.starts_with(&dir)
    {
        bail!(
            "--out {} is the working folder{}: a run needs a folder of its own, such as --out runs/NAME",
            out.display(),
            if here == dir { "" } else { " or one above it" }
        );
    }
    if !out.exists() {
        return Ok(());
    }
    if !out.is_dir() {
        bail!(
            "--out {} is a file, not a folder: choose a new folder for the run",
            out.display()
        );
    }
    let foreign = files::foreign_files(out)?;
    if !foreign.is_empty() {
        const SHOWN: usize = 5;
        let mut names: Vec<String> = foreign
            .iter()
            .take(SHOWN)
            .map(|p| p.display().to_string())
            .collect();
        if foreign.len() > SHOWN {
            names.push(format!("and {} more", foreign.len() - SHOWN));
        }
        // Runs written before hoi kept manifests are the user's to remove.
        let old_run = foreign.iter().any(|p| p == Path::new("config.toml"))
            && out.join("checkpoints").is_dir()
            && !out.join(files::MANIFEST).exists();
        bail!(
            "{} holds files hoi did not write ({}): hoi trains only into a new or empty folder or over a run of its own, and never removes your files; choose another --out{}",
            out.display(),
            names.join(", "),
            if old_run {
                format!(
                    " (a run written before hoi kept a {} manifest: remove it yourself if it is no longer needed)",
                    files::MANIFEST
                )
            } else {
                String::new()
            }
        );
    }
    if files::is_run(out) {
        if !force {
            bail!(
                "{} already holds a run: pass --resume {} to continue it, --force to replace it, or --out elsewhere",
                out.display(),
                out.display()
            );
        }
        let data: Vec<PathBuf> = [&config.data.path, &config.data.test_path]
            .into_iter()
            .flatten()
            .cloned()
            .collect();
        files::remove_run_files(out, &data)?;
    }
    Ok(())
}

/// What training carries from epoch to epoch, and what a checkpoint restores.
struct Progress<N> {
    net: N,
    adam: Adam,
    history: Vec<EpochMetrics>,
    /// The best epoch so far (1-based) and its validation accuracy.
    best: Option<(usize, f64)>,
}

/// Trains for the epochs the run has not done yet, checkpointing after each,
/// then reports on the test split with the best checkpoint.
fn fit<L: Learner>(
    learner: &L,
    out: &Path,
    resume: bool,
    taught_from: Option<Vec<crate::checkpoint::weights::NamedTensor>>,
    class_weights: Option<Vec<f32>>,
    device: &Device,
    quiet: bool,
) -> Result<Phases> {
    let mut phases = Phases::default();
    let cfg = learner.config();
    let (architecture, objects, labels) = learner.card_base();
    let base = CardBase {
        config: cfg,
        architecture,
        objects,
        labels,
    };
    let ad = device.clone().autodiff();
    let weights = class_weights.map(|w| LossWeights::new(w, &ad));
    let mut progress = initial_progress(learner, out, resume, taught_from, &ad)?;
    if resume {
        remove_pushed_out(out, &progress.history, &cfg.train)?;
    }
    let batches_per_epoch = learner.train_len().div_ceil(cfg.train.batch_size);
    let bar = progress_bar(
        quiet,
        cfg.train.epochs * batches_per_epoch,
        progress.history.len() * batches_per_epoch,
    );
    let interrupted = |history: &[EpochMetrics]| interrupt::Interrupted {
        epochs: history.len(),
        dir: out.to_path_buf(),
    };
    let stopped_early = |history: &[EpochMetrics]| {
        let stop = controls::should_stop(history, &cfg.train);
        if stop && !quiet {
            bar.suspend(|| eprintln!("{}", early_stop_line(history, &cfg.train)));
        }
        stop
    };
    let resumed_stopped = stopped_early(&progress.history);
    // Every run file the loop writes goes through this one writer, in order
    // (see `writer`'s comment for why a kill still leaves a whole run).
    let mut queue = Writer::start(out)?;
    // The loop's ends (an interruption, early stopping, the last epoch) wait
    // for every queued write first: a report or a note about the saved epoch
    // must find it on disk. `?` on an error drops the writer, which also
    // waits for the writes queued before it.
    let drain = |queue: Writer, phases: &mut Phases| -> Result<()> {
        let waiting = Instant::now();
        let done = queue.finish();
        phases.checkpoints += waiting.elapsed().as_secs_f64();
        done
    };
    for epoch in progress.history.len()..cfg.train.epochs {
        if resumed_stopped {
            break;
        }
        let epoch_started = Instant::now();
        let Some((net, m)) = train_epoch(
            learner,
            progress.net,
            &mut progress.adam,
            weights.as_ref(),
            epoch,
            &bar,
            &ad,
        ) else {
            bar.finish_and_clear();
            drain(queue, &mut phases)?;
            return Err(interrupted(&progress.history).into());
        };
        progress.net = net;
        phases.epochs += epoch_started.elapsed().as_secs_f64();
        let validation_started = Instant::now();
        let mut m = validate(learner, &progress.net, m, device);
        phases.validation += validation_started.elapsed().as_secs_f64();
        // An epoch's time includes its validation, as it always has.
        m.seconds = Some(epoch_started.elapsed().as_secs_f64());
        show_epoch(&bar, &m, cfg.train.epochs, quiet);
        let saving = Instant::now();
        save_epoch(out, &base, &mut progress, m, &cfg.train, &mut queue)?;
        phases.checkpoints += saving.elapsed().as_secs_f64();
        if stopped_early(&progress.history) {
            break;
        }
        if interrupt::requested() && progress.history.len() < cfg.train.epochs {
            bar.finish_and_clear();
            drain(queue, &mut phases)?;
            return Err(interrupted(&progress.history).into());
        }
    }
    bar.finish_and_clear();
    drain(queue, &mut phases)?;
    let reporting = Instant::now();
    final_report(learner, out, &progress.history, device, quiet)?;
    phases.report = reporting.elapsed().as_secs_f64();
    Ok(phases)
}

/// Where a training command's time went, said at its end: what a user waits
/// for, not only the epochs (`metrics.csv`'s `seconds` are the epochs with
/// their validation, before the checkpoints are written).
#[derive(Debug, Default)]
struct Phases {
    /// From the command's start to the first epoch: the data read and
    /// encoded, the split, the run directory.
    load: f64,
    /// The epochs' training steps and their validation.
    epochs: f64,
    validation: f64,
    /// What the loop waited for the run's files: copying each epoch's
    /// checkpoint (`last`, `best` when it improved, top-k) to the host,
    /// rendering metrics.csv and the curves, queueing them for the background
    /// writer (which encodes and writes them while training goes on), and
    /// the wait for its last writes at the end.
    checkpoints: f64,
    /// The best checkpoint on the test split (and calibration).
    report: f64,
}

impl Phases {
    fn line(&self, total: f64) -> String {
        format!(
            "time: {total:.1} s in all: loading {:.1} s, training {:.1} s, validation {:.1} s, checkpoints {:.1} s, testing {:.1} s ({} CPU threads)",
            self.load,
            self.epochs,
            self.validation,
            self.checkpoints,
            self.report,
            crate::device::threads()
        )
    }
}

/// An epoch on the progress bar, and every tenth (and the last) as a line.
fn show_epoch(bar: &ProgressBar, m: &EpochMetrics, epochs: usize, quiet: bool) {
    bar.set_message(format!(
        "loss {:.4} acc {:.3}{}",
        m.train_loss,
        m.train_acc,
        m.val_acc
            .map_or(String::new(), |a| format!(" val_acc {a:.3}"))
    ));
    let stride = (epochs / 10).max(1);
    if !quiet && (m.epoch.is_multiple_of(stride) || m.epoch == epochs) {
        // `println` on a hidden bar (stderr not a terminal) prints nothing.
        bar.suspend(|| eprintln!("{}", epoch_line(m)));
    }
}

/// Why training stopped before its last epoch.
fn early_stop_line(history: &[EpochMetrics], train: &crate::config::TrainConfig) -> String {
    format!(
        "early stopping after epoch {}: {} has not improved by more than {} for {} epochs (best: epoch {})",
        history.len(),
        train.monitor.name(),
        train.min_delta,
        train.patience,
        progress_best_epoch(history, train)
    )
}

/// A fresh network (grown from a taught run's weights, if any), or, resuming,
/// the state of the run's `last` checkpoint.
fn initial_progress<L: Learner>(
    learner: &L,
    out: &Path,
    resume: bool,
    taught_from: Option<Vec<crate::checkpoint::weights::NamedTensor>>,
    ad: &Device,
) -> Result<Progress<L::Net>> {
    let cfg = learner.config();
    let (architecture, objects, labels) = learner.card_base();
    let mut net = learner.init(ad)?;
    if let Some(old) = &taught_from {
        net = checkpoint::weights::grow(net, old)?;
    }
    let mut progress = Progress {
        net,
        adam: Adam::for_config(&cfg.train),
        history: Vec::new(),
        best: None,
    };
    let last = checkpoint::path(out, "last");
    if resume && !last.exists() {
        eprintln!(
            "note: {} has no `last` checkpoint (the run stopped before its first epoch ended): starting from epoch 1",
            out.display()
        );
    }
    // A run killed before its first checkpoint resumes from the start.
    if resume && last.exists() {
        let ck = checkpoint::load(&last)?;
        if &ck.card.architecture != architecture
            || &ck.card.objects != objects
            || &ck.card.labels != labels
        {
            bail!(
                "{}: the checkpoint was trained on another model or vocabulary than this config and data give",
                last.display()
            );
        }
        progress.net = weights::assign(progress.net, &ck.model)?;
        progress.adam.load_state(ck.card.adam_step, &ck.adam, ad)?;
        progress.history = ck.card.history.clone();
        restore_seconds(out, &mut progress.history);
        // A kill between saving `last` and writing metrics.csv leaves the file an
        // epoch behind the checkpoint: rewrite it from the checkpoint's history.
        write_metrics(out, &progress.history)?;
        progress.best = ck.card.best_epoch.map(|e| {
            let score =
                controls::score(&progress.history[e - 1], cfg.train.monitor, cfg.train.mode);
            (e, score.unwrap_or(f64::INFINITY))
        });
    }
    let done = progress.history.len();
    if resume && done > cfg.train.epochs {
        // `--epochs` below what an interrupted run already did.
        eprintln!(
            "note: --epochs {} is the run's total, and {} has done {done} epochs: nothing to train (pass --epochs above {done} to train on); the report below is its best checkpoint's",
            cfg.train.epochs,
            out.display(),
        );
    } else if resume && done == cfg.train.epochs {
        eprintln!(
            "note: {} already finished its {done} epochs: nothing to train (pass --epochs N, a total above {done}, to train on); the report below is its best checkpoint's",
            out.display(),
        );
    }
    progress.net = learner.finish(progress.net);
    Ok(progress)
}

fn progress_bar(quiet: bool, total: usize, done: usize) -> ProgressBar {
    // Off a terminal (a pipe, a CI log) the epoch lines say it all: a bar
    // would be control characters in a file. The bar has no colours, so
    // NO_COLOR has nothing to turn off.
    let bar = if quiet || !std::io::IsTerminal::is_terminal(&std::io::stderr()) {
        ProgressBar::hidden()
    } else {
        ProgressBar::new(total as u64)
    };
    bar.set_style(
        ProgressStyle::with_template("{elapsed_precise} [{bar:30}] epoch {prefix} {msg}")
            .expect("valid template")
            .progress_chars("=> "),
    );
    bar.set_position(done as u64);
    bar
}

/// One pass over the training split (`epoch` is 0-based): the trained network
/// and the epoch's metrics on the training examples (no validation, no time);
/// `None` when a stop was asked for ([`interrupt`]): the epoch is abandoned and
/// the run stays at its last saved one.
fn train_epoch<L: Learner>(
    learner: &L,
    mut net: L::Net,
    adam: &mut Adam,
    class_weights: Option<&LossWeights>,
    epoch: usize,
    bar: &ProgressBar,
    ad: &Device,
) -> Option<(L::Net, EpochMetrics)> {
    let cfg = learner.config();
    // Dropout masks come from the device RNG: seed it per epoch so a resumed run
    // draws the same masks.
    ad.seed(cfg.seed.wrapping_mul(1_000_003).wrapping_add(epoch as u64));
    bar.set_prefix(format!("{}/{}", epoch + 1, cfg.train.epochs));
    // The schedule's rate for this epoch, from the epoch alone (exact resume).
    adam.learning_rate = controls::learning_rate(&cfg.train, epoch);
    let classes = learner.card_base().2.len();
    let (mut loss_sum, mut correct, mut seen) = (0.0f64, 0usize, 0usize);
    let positions: Vec<usize> = (0..learner.train_len()).collect();
    let order = epoch_order(&positions, cfg.seed, epoch, cfg.train.shuffle);
    // Objects removed for this epoch (`[augment]`), from the seed and the epoch.
    let mut augment_rng = ChaCha8Rng::seed_from_u64(cfg.seed);
    augment_rng.set_stream(500_000 + epoch as u64);
    for chunk in order.chunks(cfg.train.batch_size) {
        if interrupt::requested() {
            return None;
        }
        let host_weights = class_weights.map(|w| w.host.as_slice());
        let (loss_value, flat, truth) =
            match learner.fused_step(&net, chunk, &mut augment_rng, host_weights) {
                Some(step) => {
                    net = adam.step_host(net, &step.gradients);
                    (step.loss, step.logits, step.truth)
                }
                None => {
                    let (logits, truth) = learner.logits(&net, chunk, &mut augment_rng, ad);
                    let loss = match class_weights {
                        Some(w) => weighted_cross_entropy(
                            logits.clone(),
                            targets(&truth, ad),
                            w.tensor.clone(),
                        ),
                        None => cross_entropy(logits.clone(), targets(&truth, ad)),
                    };
                    let grads = loss.backward();
                    net = adam.step(net, &grads);
                    let loss_value =
                        loss.into_data().try_to_vec::<f32>().expect("f32 loss")[0] as f64;
                    let flat = logits.into_data().try_to_vec::<f32>().expect("f32 logits");
                    (loss_value, flat, truth)
                }
            };
        correct += flat
            .chunks(classes)
            .zip(&truth)
            .filter(|(row, t)| report::argmax(row) == **t)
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
    let n = learner.train_len() as f64;
    let m = EpochMetrics {
        epoch: epoch + 1,
        train_loss: loss_sum / n,
        train_acc: correct as f64 / n,
        val_loss: None,
        val_acc: None,
        val_macro_f1: None,
        learning_rate: Some(adam.learning_rate),
        seconds: None,
        checkpoint_seconds: None,
    };
    Some((net, m))
}

/// `epochs` epochs of `hoi train`'s loop from the learner's first weights,
/// without a run directory: the trained network and each epoch's seconds
/// (what `hoi bench` measures, so that it times the loop users run).
pub(crate) fn time_epochs<L: Learner>(
    learner: &L,
    epochs: usize,
    ad: &Device,
) -> Result<(L::Net, Vec<f64>)> {
    let cfg = learner.config();
    let mut net = learner.finish(learner.init(ad)?);
    let mut adam = Adam::for_config(&cfg.train);
    let weights =
        controls::class_weights(&cfg.train, learner.card_base().2, &learner.train_truth())?
            .map(|w| LossWeights::new(w, ad));
    let bar = ProgressBar::hidden();
    let mut seconds = Vec::with_capacity(epochs);
    for epoch in 0..epochs {
        let t = std::time::Instant::now();
        let (trained, _) = train_epoch(learner, net, &mut adam, weights.as_ref(), epoch, &bar, ad)
            .context("interrupted")?;
        net = trained;
        let _ = ad.sync();
        seconds.push(t.elapsed().as_secs_f64());
    }
    Ok((net, seconds))
}

/// `m` with the validation loss and accuracy, where there is a validation split.
fn validate<L: Learner>(
    learner: &L,
    net: &L::Net,
    mut m: EpochMetrics,
    device: &Device,
) -> EpochMetrics {
    let truth = learner.truth(Part::Val);
    if !truth.is_empty() {
        let logits = learner.logits_of(&net.valid(), Part::Val, device);
        let (l, a) = loss_and_accuracy(&logits, &truth);
        let predicted: Vec<usize> = logits.iter().map(|l| report::argmax(l)).collect();
        let f1 = Report::new(learner.card_base().2, &truth, &predicted).macro_f1();
        (m.val_loss, m.val_acc, m.val_macro_f1) = (Some(l), Some(a), Some(f1));
    }
    m
}

fn epoch_line(m: &EpochMetrics) -> String {
    format!(
        "epoch {:>4}  train_loss {:.4}  train_acc {:.4}  val_loss {}  val_acc {}  {:.2}s",
        m.epoch,
        m.train_loss,
        m.train_acc,
        m.val_loss.map_or("-".into(), |v| format!("{v:.4}")),
        m.val_acc.map_or("-".into(), |v| format!("{v:.4}")),
        m.seconds.unwrap_or(0.0)
    )
}

/// Removes the top-k files of epochs no longer among the k best (also those a
/// kill left between writing a new one and removing the old).
fn remove_pushed_out(
    out: &Path,
    history: &[EpochMetrics],
    train: &crate::config::TrainConfig,
) -> Result<()> {
    for file in pushed_out(out, history, train) {
        if file.exists() {
            files::remove_own(&file)?;
        }
    }
    Ok(())
}

/// The top-k files of the epochs of `history` that are not among the k best
/// (where they exist: a file is only removed if it is there).
fn pushed_out(
    out: &Path,
    history: &[EpochMetrics],
    train: &crate::config::TrainConfig,
) -> Vec<PathBuf> {
    if train.save_top_k <= 1 {
        return Vec::new();
    }
    let top = controls::top_epochs(history, train);
    (1..=history.len())
        .filter(|e| !top.contains(e))
        .map(|e| checkpoint::path(out, &epoch_name(e)))
        .collect()
}

/// The checkpoint name of one of the top-k epochs.
fn epoch_name(epoch: usize) -> String {
    format!("epoch-{epoch:04}")
}

/// The epoch with the best monitored score (1-based), the last without one.
fn progress_best_epoch(history: &[EpochMetrics], train: &crate::config::TrainConfig) -> usize {
    history
        .iter()
        .filter_map(|m| controls::score(m, train.monitor, train.mode).map(|s| (m.epoch, s)))
        .fold(None, |best: Option<(usize, f64)>, (e, s)| match best {
            Some((_, b)) if b >= s => best,
            _ => Some((e, s)),
        })
        .map_or(history.len(), |(e, _)| e)
}

/// Records epoch `m`: its top-k file when it is among the k best, `best` when
/// the monitored metric improved (without a validation split, every epoch is
/// the best so far), `last` always, then `metrics.csv` and the curves. The
/// bytes are made here; `queue` writes them, in this order, in the background.
fn save_epoch<N: Module>(
    out: &Path,
    base: &CardBase,
    progress: &mut Progress<N>,
    m: EpochMetrics,
    train: &crate::config::TrainConfig,
    queue: &mut Writer,
) -> Result<()> {
    let epoch = m.epoch;
    // Without a validation split every epoch is the best so far.
    let score = controls::score(&m, train.monitor, train.mode);
    let improved = progress
        .best
        .is_none_or(|(_, b)| score.is_none_or(|s| s > b));
    let score = score.unwrap_or(f64::INFINITY);
    progress.history.push(m);
    let started = Instant::now();
    let best_after = if improved {
        Some(epoch)
    } else {
        progress.best.map(|b| b.0)
    };
    // The top-k file, `best` and `last` of one epoch hold the same card (this
    // history, `best_after`) and tensors, hence the same bytes: copied to the
    // host here (the network trains on), encoded once by the writer.
    let snapshot = checkpoint::snapshot(
        base,
        &progress.net,
        &progress.adam,
        &progress.history,
        best_after,
    );
    let mut paths = Vec::new();
    // The top-k file before `last`: a kill after `last` is saved must not
    // leave an epoch the resumed run will not write again without its file.
    if train.save_top_k > 1 && controls::top_epochs(&progress.history, train).contains(&epoch) {
        paths.push(checkpoint::path(out, &epoch_name(epoch)));
    }
    if improved {
        paths.push(checkpoint::path(out, "best"));
        progress.best = Some((epoch, score));
    }
    paths.push(checkpoint::path(out, "last"));
    let mut ops = vec![Op::Checkpoint(paths, Box::new(snapshot))];
    ops.extend(
        pushed_out(out, &progress.history, train)
            .into_iter()
            .map(Op::RemoveIfPresent),
    );
    queue.send(ops)?;
    if let Some(m) = progress.history.last_mut() {
        m.checkpoint_seconds = Some(started.elapsed().as_secs_f64());
    }
    let records = metrics_files(out, &progress.history)?
        .into_iter()
        .map(|(path, bytes)| Op::Write(path, std::sync::Arc::new(bytes)))
        .collect();
    queue.send(records)
}

/// Calibrates the best and last checkpoints on the validation split (never on
/// test examples) and reports the best on the test split.
fn final_report<L: Learner>(
    learner: &L,
    out: &Path,
    history: &[EpochMetrics],
    device: &Device,
    quiet: bool,
) -> Result<()> {
    let cfg = learner.config();
    for which in ["best", "last"] {
        let file = checkpoint::path(out, which);
        let net = learner.finish(learner.load(&checkpoint::load(&file)?, device)?);
        if let Some(bound) = learner.feature_bound(&net, device) {
            checkpoint::update_card(&file, |c| c.feature_bound = Some(bound))?;
        }
    }
    let ck = checkpoint::load(&checkpoint::path(out, "best"))?;
    let best_net = learner.finish(learner.load(&ck, device)?);
    let temperature = if cfg.confidence.calibrate {
        let truth = learner.truth(Part::Val);
        let t = report::fit_temperature(&learner.logits_of(&best_net, Part::Val, device), &truth);
        checkpoint::set_temperature(&checkpoint::path(out, "best"), t)?;
        // `last` gets its own, so `--checkpoint last` answers calibrated too
        // (and its threshold means what it means for `best`).
        let last_file = checkpoint::path(out, "last");
        let last = checkpoint::load(&last_file)?;
        let last_net = learner.finish(learner.load(&last, device)?);
        let t_last =
            report::fit_temperature(&learner.logits_of(&last_net, Part::Val, device), &truth);
        checkpoint::set_temperature(&last_file, t_last)?;
        if !quiet {
            eprintln!(
                "calibrated on {} validation examples: temperature {t:.3} (best), {t_last:.3} (last)",
                truth.len()
            );
        }
        t
    } else {
        1.0
    };
    let truth = learner.truth(Part::Test);
    if truth.is_empty() {
        if !quiet {
            let data = &cfg.data;
            let why = if data.folds >= 2 {
                format!(
                    "fold {} of {} holds no test samples",
                    data.fold + 1,
                    data.folds
                )
            } else if data.test_path.is_none() && data.test_fraction > 0.0 {
                format!(
                    "data.test_fraction = {} of {} samples rounds to none: the data is too small for a test split (give more samples, or --test-data)",
                    data.test_fraction,
                    learner.samples().train.len() + learner.samples().val.len()
                )
            } else {
                "data.test_fraction = 0 and no test data".to_string()
            };
            eprintln!("no test split ({why}): skipping the test report");
        }
        return Ok(());
    }
    let probs: Vec<Vec<f32>> = learner
        .logits_of(&best_net, Part::Test, device)
        .iter()
        .map(|l| report::softmax(l, temperature))
        .collect();
    let labels = learner.card_base().2;
    let mut report = Report::from_probabilities(labels, &truth, &probs, cfg.confidence.threshold);
    report.unit = learner.example_unit().to_string();
    let best_epoch = ck.card.best_epoch.unwrap_or(0);
    report.write(
        &out.join("test"),
        &format!("test split, best epoch {best_epoch}"),
    )?;
    if !quiet {
        let total: f64 = history.iter().filter_map(|m| m.seconds).sum();
        // The report is the command's output (stdout, as `hoi eval`'s);
        // progress and notes go to stderr.
        println!(
            "test report (best checkpoint, epoch {best_epoch}), {:.1}s training ({:.3}s/epoch):\n{}",
            total,
            total / history.len().max(1) as f64,
            report.table()
        );
        println!("run directory: {}", out.display());
    }
    Ok(())
}

/// Mean cross-entropy (exact, from logits) and accuracy of `truth`.
pub fn loss_and_accuracy(logits: &[Vec<f32>], truth: &[usize]) -> (f64, f64) {
    let hits = logits
        .iter()
        .zip(truth)
        .filter(|(l, t)| report::argmax(l) == **t)
        .count();
    let n = truth.len().max(1) as f64;
    (
        report::calibration::nll(logits, truth, 1.0),
        hits as f64 / n,
    )
}

/// Takes the epoch times of a resumed run back from its `metrics.csv` (they are
/// measurements, not training state, so checkpoints do not carry them).
fn restore_seconds(out: &Path, history: &mut [EpochMetrics]) {
    let Ok(mut r) = csv::Reader::from_path(out.join("metrics.csv")) else {
        return;
    };
    for row in r.records().flatten() {
        let Some(e) = row.get(0).and_then(|e| e.parse::<usize>().ok()) else {
            continue;
        };
        if !(1..=history.len()).contains(&e) {
            continue;
        }
        let time = |column: usize| row.get(column).and_then(|s| s.parse::<f64>().ok());
        history[e - 1].seconds = time(5);
        // Column 8 (checkpoint_seconds) is absent in files written before it.
        history[e - 1].checkpoint_seconds = time(8);
    }
}

/// Writes `metrics.csv` and the curves of `history` (see [`metrics_files`]).
fn write_metrics(out: &Path, history: &[EpochMetrics]) -> Result<()> {
    for (path, bytes) in metrics_files(out, history)? {
        files::write_atomic(&path, &bytes)?;
    }
    Ok(())
}

/// `metrics.csv`, `loss.svg` and `accuracy.svg` of `history`: paths and bytes.
fn metrics_files(out: &Path, history: &[EpochMetrics]) -> Result<Vec<(PathBuf, Vec<u8>)>> {
    let mut written = Vec::new();
    let mut w = csv::Writer::from_writer(Vec::new());
    w.write_record([
        "epoch",
        "train_loss",
        "train_acc",
        "val_loss",
        "val_acc",
        "seconds",
        "learning_rate",
        "val_macro_f1",
        "checkpoint_seconds",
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
            m.learning_rate.map_or(String::new(), |v| format!("{v:e}")),
            opt(m.val_macro_f1),
            m.checkpoint_seconds
                .map_or(String::new(), |s| format!("{s:.3}")),
        ])?;
    }
    written.push((out.join("metrics.csv"), w.into_inner()?));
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
        written.push((out.join(file), svg.into_bytes()));
    }
    Ok(written)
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
                        ..Node::default()
                    }],
                })
            })
            .collect()
    }

    #[test]
    fn split_is_by_sample_seeded_and_sized() {
        let data = crate::data::Dataset {
            graphs: graphs(100, 3),
            ..Default::default()
        };
        let gs = &data.graphs;
        let cfg = crate::config::DataConfig::default();
        let s = split::split(&data, &cfg, 0.2, 7).unwrap();
        assert_eq!(s.test.len(), 20 * 3);
        assert_eq!(s.val.len(), 8 * 3);
        assert_eq!(s.train.len(), 72 * 3);
        assert_eq!(s.rule, "sample: 100 samples at random");
        let side = |idx: &[usize]| {
            idx.iter()
                .map(|&i| gs[i].sample.clone())
                .collect::<std::collections::HashSet<_>>()
        };
        assert!(side(&s.train).is_disjoint(&side(&s.test)));
        assert!(side(&s.train).is_disjoint(&side(&s.val)));
        assert_eq!(s, split::split(&data, &cfg, 0.2, 7).unwrap());
        assert_ne!(s, split::split(&data, &cfg, 0.2, 8).unwrap());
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
