//! What the loop writes of each epoch: its checkpoints (`last`, `best`
//! when the monitored metric improved, the top-k files, and the removal of
//! those pushed out of the k best), `metrics.csv` and the loss and accuracy
//! curves, all handed to the background writer in order; and, resuming, the
//! epoch times taken back from `metrics.csv`.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::Result;
use burn::module::Module;

use super::controls;
use super::fit::Progress;
use super::writer::{Op, Writer};
use crate::checkpoint::{self, CardBase, EpochMetrics};
use crate::files;
use crate::report::plot::{self, Series};

/// Removes the top-k files of epochs no longer among the k best (also those a
/// kill left between writing a new one and removing the old).
pub(super) fn remove_pushed_out(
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
pub(super) fn progress_best_epoch(
    history: &[EpochMetrics],
    train: &crate::config::TrainConfig,
) -> usize {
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
pub(super) fn save_epoch<N: Module>(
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

/// Takes the epoch times of a resumed run back from its `metrics.csv` (they are
/// measurements, not training state, so checkpoints do not carry them).
pub(super) fn restore_seconds(out: &Path, history: &mut [EpochMetrics]) {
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
pub(super) fn write_metrics(out: &Path, history: &[EpochMetrics]) -> Result<()> {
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
