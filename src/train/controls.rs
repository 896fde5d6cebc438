//! Training controls as a PyTorch Lightning user expects them: a learning-rate
//! schedule with warm-up, `best` and early stopping by a monitored validation
//! metric, and class weights for skewed recordings. Gradient clipping and
//! AdamW's decoupled decay live in the optimiser (`optim.rs`).
//!
//! Everything here is a function of the config and the epoch history, never
//! of state kept aside: a resumed run recomputes the same rate, the same best
//! epoch and the same stop, so `--resume` still ends with the same weights.
//!
//! ```text
//! warm-up (e < w):  lr · (e + 1) / w
//! constant:         lr
//! step:             lr · γ^⌊(e − w) / step_epochs⌋
//! cosine:           lr_min + ½ (lr − lr_min) (1 + cos(π (e − w) / (epochs − w)))
//! ```
//!
//! The cosine is PyTorch's `CosineAnnealingLR` with `T_max = epochs − w`: it
//! heads for `lr_min`, which it would reach one epoch after the last.

use anyhow::{Result, bail};

use crate::checkpoint::EpochMetrics;
use crate::config::{ClassWeights, Monitor, MonitorMode, Schedule, TrainConfig, WeightRule};
use crate::data::Vocabulary;

/// The learning rate of 0-based epoch `epoch`.
pub fn learning_rate(t: &TrainConfig, epoch: usize) -> f64 {
    let w = t.warmup_epochs;
    if epoch < w {
        return t.learning_rate * (epoch + 1) as f64 / w as f64;
    }
    let e = (epoch - w) as f64;
    match t.schedule {
        Schedule::Constant => t.learning_rate,
        Schedule::Step => t.learning_rate * t.step_gamma.powi((e as usize / t.step_epochs) as i32),
        Schedule::Cosine => {
            let span = t.epochs.saturating_sub(w).max(1) as f64;
            t.min_learning_rate
                + 0.5
                    * (t.learning_rate - t.min_learning_rate)
                    * (1.0 + (std::f64::consts::PI * e / span).cos())
        }
    }
}

/// The monitored metric of an epoch as a score where higher is better (negated
/// where `mode` says lower is better), or `None` without a validation split.
pub fn score(m: &EpochMetrics, monitor: Monitor, mode: MonitorMode) -> Option<f64> {
    let value = match monitor {
        Monitor::ValLoss => m.val_loss,
        Monitor::ValAcc => m.val_acc,
        Monitor::ValMacroF1 => m.val_macro_f1,
    }?;
    let lower_is_better = match mode {
        MonitorMode::Auto => monitor == Monitor::ValLoss,
        MonitorMode::Min => true,
        MonitorMode::Max => false,
    };
    let value = if lower_is_better { -value } else { value };
    // A diverged epoch (NaN, ±inf loss) is never better than any other.
    Some(if value.is_finite() {
        value
    } else {
        f64::NEG_INFINITY
    })
}

/// Whether early stopping ends the run after the last epoch of `history`:
/// `patience` epochs in a row without beating the best score before them by
/// more than `min_delta` (Lightning's `EarlyStopping`). Never without a
/// validation split or with patience 0.
pub fn should_stop(history: &[EpochMetrics], t: &TrainConfig) -> bool {
    if t.patience == 0 {
        return false;
    }
    let mut best: Option<f64> = None;
    let mut waited = 0;
    for m in history {
        let Some(s) = score(m, t.monitor, t.mode) else {
            return false;
        };
        if best.is_none_or(|b| s > b + t.min_delta) {
            best = Some(s);
            waited = 0;
        } else {
            waited += 1;
        }
    }
    waited >= t.patience
}

/// The `save_top_k` best epochs (1-based) by `monitor`, best first; ties go to the
/// earlier epoch, as `best` does. Without a validation split every epoch is
/// the best so far: the last k.
pub fn top_epochs(history: &[EpochMetrics], t: &TrainConfig) -> Vec<usize> {
    let mut scored: Vec<(usize, f64)> = history
        .iter()
        .map(|m| {
            (
                m.epoch,
                score(m, t.monitor, t.mode).unwrap_or(m.epoch as f64),
            )
        })
        .collect();
    scored.sort_by(|a, b| b.1.total_cmp(&a.1).then(a.0.cmp(&b.0)));
    scored
        .into_iter()
        .take(t.save_top_k)
        .map(|(e, _)| e)
        .collect()
}

/// The loss weight of each class, `None` for equal weights. `balanced` is
/// n / (classes × n_class) over the training examples' labels `truth`.
pub fn class_weights(
    t: &TrainConfig,
    labels: &Vocabulary,
    truth: &[usize],
) -> Result<Option<Vec<f32>>> {
    Ok(match &t.class_weights {
        ClassWeights::Rule(WeightRule::None) => None,
        ClassWeights::Rule(WeightRule::Balanced) => {
            let mut counts = vec![0usize; labels.len()];
            for &y in truth {
                counts[y] += 1;
            }
            let n = truth.len() as f64;
            let c = labels.len() as f64;
            Some(
                counts
                    .iter()
                    .map(|&k| {
                        if k == 0 {
                            0.0
                        } else {
                            (n / (c * k as f64)) as f32
                        }
                    })
                    .collect(),
            )
        }
        ClassWeights::Table(table) => {
            if let Some(unknown) = table.keys().find(|l| labels.get(l).is_none()) {
                bail!(
                    "train.class_weights names {unknown:?}, which is not a label of the training data ({})",
                    labels.names().join(", ")
                );
            }
            Some(
                labels
                    .names()
                    .iter()
                    .map(|l| table.get(l).copied().unwrap_or(1.0) as f32)
                    .collect(),
            )
        }
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cfg() -> TrainConfig {
        TrainConfig {
            epochs: 10,
            learning_rate: 0.1,
            ..TrainConfig::default()
        }
    }

    #[test]
    fn schedules_by_hand() {
        let mut t = cfg();
        let rates = |t: &TrainConfig| {
            (0..t.epochs)
                .map(|e| learning_rate(t, e))
                .collect::<Vec<_>>()
        };
        assert!(rates(&t).iter().all(|&r| r == 0.1));
        (t.schedule, t.step_epochs, t.step_gamma) = (Schedule::Step, 4, 0.5);
        let want = [0.1, 0.1, 0.1, 0.1, 0.05, 0.05, 0.05, 0.05, 0.025, 0.025];
        for (got, want) in rates(&t).iter().zip(want) {
            assert!((got - want).abs() < 1e-15, "{:?}", rates(&t));
        }
        // Cosine over 10 epochs after 2 of warm-up, from 0.1 to 0.01:
        // 0.05, 0.1, then 0.01 + 0.045 (1 + cos(π k / 8)) for k = 0..8.
        (t.schedule, t.warmup_epochs, t.min_learning_rate) = (Schedule::Cosine, 2, 0.01);
        let r = rates(&t);
        assert!(
            (r[0] - 0.05).abs() < 1e-15 && (r[1] - 0.1).abs() < 1e-15,
            "{r:?}"
        );
        for k in 0..8 {
            let want = 0.01 + 0.045 * (1.0 + (std::f64::consts::PI * k as f64 / 8.0).cos());
            assert!((r[2 + k] - want).abs() < 1e-15, "{r:?}");
        }
        assert!((r[2] - 0.1).abs() < 1e-15 && (r[6] - 0.055).abs() < 1e-15);
    }

    fn history(val_acc: &[f64]) -> Vec<EpochMetrics> {
        val_acc
            .iter()
            .enumerate()
            .map(|(i, &a)| EpochMetrics {
                epoch: i + 1,
                train_loss: 0.0,
                train_acc: 0.0,
                val_loss: Some(1.0 - a),
                val_acc: Some(a),
                val_macro_f1: Some(a),
                learning_rate: None,
                seconds: None,
                checkpoint_seconds: None,
            })
            .collect()
    }

    /// On a scripted accuracy curve, the epoch after which the run stops.
    #[test]
    fn early_stopping_on_a_scripted_curve() {
        let curve = [0.50, 0.60, 0.65, 0.64, 0.655, 0.66, 0.62, 0.61, 0.60, 0.70];
        let stop_after =
            |t: &TrainConfig| (1..=curve.len()).find(|&n| should_stop(&history(&curve[..n]), t));
        let mut t = cfg();
        assert_eq!(stop_after(&t), None, "patience 0 never stops");
        t.patience = 3;
        // Best 0.66 at epoch 6; 7, 8, 9 do not beat it: stop after epoch 9.
        assert_eq!(stop_after(&t), Some(9));
        // With min_delta 0.01, 0.655 and 0.66 do not beat 0.65 by more than
        // 0.01: epochs 4, 5, 6 wait, and the run stops after epoch 6.
        t.min_delta = 0.01;
        assert_eq!(stop_after(&t), Some(6));
        // The loss (1 - acc) is lower-is-better: the same stops.
        (t.monitor, t.min_delta) = (Monitor::ValLoss, 0.0);
        assert_eq!(stop_after(&t), Some(9));
    }

    #[test]
    fn top_epochs_by_hand() {
        let curve = [0.50, 0.60, 0.65, 0.64, 0.655, 0.66, 0.62, 0.65];
        let h = history(&curve);
        let mut t = cfg();
        t.save_top_k = 4;
        // 0.66 (6), 0.655 (5), then 0.65 twice: epoch 3 before epoch 8.
        assert_eq!(top_epochs(&h, &t), vec![6, 5, 3, 8]);
        (t.monitor, t.save_top_k) = (Monitor::ValLoss, 2);
        assert_eq!(top_epochs(&h, &t), vec![6, 5]);
        // `max` on the loss picks the worst accuracies.
        t.mode = MonitorMode::Max;
        assert_eq!(top_epochs(&h, &t), vec![1, 2]);
        (t.monitor, t.mode, t.save_top_k) = (Monitor::ValAcc, MonitorMode::Auto, 5);
        assert_eq!(top_epochs(&h[..2], &t), vec![2, 1]);
    }

    #[test]
    fn balanced_weights_are_n_over_classes_times_count() {
        let labels = Vocabulary::from_names(["a", "b", "c"]);
        let mut t = cfg();
        t.class_weights = ClassWeights::Rule(WeightRule::Balanced);
        // 6 a, 3 b, 1 c: 10 / (3 × 6), 10 / (3 × 3), 10 / 3.
        let truth: Vec<usize> = [vec![0; 6], vec![1; 3], vec![2]].concat();
        let w = class_weights(&t, &labels, &truth).unwrap().unwrap();
        for (got, want) in w.iter().zip([10.0 / 18.0, 10.0 / 9.0, 10.0 / 3.0]) {
            assert!((f64::from(*got) - want).abs() < 1e-6, "{w:?}");
        }
        t.class_weights = ClassWeights::Table([("b".to_string(), 2.5)].into());
        assert_eq!(
            class_weights(&t, &labels, &truth).unwrap(),
            Some(vec![1.0, 2.5, 1.0])
        );
        t.class_weights = ClassWeights::Table([("z".to_string(), 2.0)].into());
        let e = class_weights(&t, &labels, &truth).unwrap_err().to_string();
        assert!(e.contains("\"z\", which is not a label"), "{e}");
    }

    /// PyTorch's weighted mean: Σ w_y (−ln p_y) / Σ w_y. Logits (0, 0) and
    /// (ln 3, 0) with targets 0 and 1: −ln ½ and −ln ¼, weighed 1 and 3.
    #[test]
    fn weighted_cross_entropy_by_hand() {
        use burn::tensor::{Device, Int, Tensor, TensorData};
        let device = Device::flex();
        let logits = Tensor::<2>::from_data(
            TensorData::new(vec![0.0f32, 0.0, 3f32.ln(), 0.0], [2, 2]),
            &device,
        );
        let targets = Tensor::<1, Int>::from_data(TensorData::new(vec![0i64, 1], [2]), &device);
        let weights = Tensor::<1>::from_data(TensorData::new(vec![1.0f32, 3.0], [2]), &device);
        let got: f32 =
            crate::train::weighted_cross_entropy(logits.clone(), targets.clone(), weights)
                .into_scalar();
        let want = (2f64.ln() + 3.0 * 4f64.ln()) / 4.0;
        assert!((f64::from(got) - want).abs() < 1e-6, "{got} vs {want}");
        // Equal weights give the plain mean.
        let ones = Tensor::<1>::from_data(TensorData::new(vec![1.0f32, 1.0], [2]), &device);
        let plain: f32 = crate::train::cross_entropy(logits.clone(), targets.clone()).into_scalar();
        let equal: f32 = crate::train::weighted_cross_entropy(logits, targets, ones).into_scalar();
        assert!((plain - equal).abs() < 1e-6);
    }
}
