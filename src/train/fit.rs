//! The one training loop: the network and Adam carried from epoch to epoch
//! ([`Progress`], restored from `last` on `--resume`), one pass over the
//! training split per epoch (a fused step where the model has one, burn's
//! autodiff otherwise), validation, early stopping, Ctrl-C, the progress
//! bar, and where the command's time went ([`Phases`]).

use std::path::Path;
use std::time::Instant;

use anyhow::{Context, Result, bail};
use burn::module::Module;
use burn::tensor::Device;
use indicatif::{ProgressBar, ProgressStyle};
use rand::SeedableRng;
use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;

use super::final_report::final_report;
use super::records::{
    progress_best_epoch, remove_pushed_out, restore_seconds, save_epoch, write_metrics,
};
use super::writer::Writer;
use super::{
    Learner, LossWeights, Part, RunStart, controls, cross_entropy, interrupt, loss_and_accuracy,
    targets, weighted_cross_entropy,
};
use crate::checkpoint::{self, CardBase, CheckArchitecture, EpochMetrics, weights};
use crate::report::{self, Report};
use crate::train::optim::Adam;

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

/// What training carries from epoch to epoch, and what a checkpoint restores.
pub(super) struct Progress<N> {
    pub(super) net: N,
    pub(super) adam: Adam,
    pub(super) history: Vec<EpochMetrics>,
    /// The best epoch so far (1-based) and its validation accuracy.
    pub(super) best: Option<(usize, f64)>,
}

/// Trains for the epochs the run has not done yet, checkpointing after each,
/// then reports on the test split with the best checkpoint.
pub(super) fn fit<L: Learner>(
    learner: &L,
    run: &RunStart,
    taught_from: Option<Vec<weights::NamedTensor>>,
    class_weights: Option<Vec<f32>>,
    device: &Device,
) -> Result<Phases> {
    let (out, resume, quiet, check) = (
        run.out.as_path(),
        run.resume,
        run.quiet,
        run.check_architecture,
    );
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
    let mut progress = initial_progress(learner, out, resume, taught_from, &ad, check)?;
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
    final_report(learner, out, &progress.history, device, quiet, check)?;
    phases.report = reporting.elapsed().as_secs_f64();
    Ok(phases)
}

/// Where a training command's time went, said at its end: what a user waits
/// for, not only the epochs (`metrics.csv`'s `seconds` are the epochs with
/// their validation, before the checkpoints are written).
#[derive(Debug, Default)]
pub(super) struct Phases {
    /// From the command's start to the first epoch: the data read and
    /// encoded, the split, the run directory.
    pub(super) load: f64,
    /// The epochs' training steps and their validation.
    pub(super) epochs: f64,
    pub(super) validation: f64,
    /// What the loop waited for the run's files: copying each epoch's
    /// checkpoint (`last`, `best` when it improved, top-k) to the host,
    /// rendering metrics.csv and the curves, queueing them for the background
    /// writer (which encodes and writes them while training goes on), and
    /// the wait for its last writes at the end.
    pub(super) checkpoints: f64,
    /// The best checkpoint on the test split (and calibration).
    pub(super) report: f64,
}

impl Phases {
    pub(super) fn line(&self, total: f64) -> String {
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
    taught_from: Option<Vec<weights::NamedTensor>>,
    ad: &Device,
    check: CheckArchitecture,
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
        let ck = checkpoint::load(&last, check)?;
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

#[cfg(test)]
mod tests {
    use super::*;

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
