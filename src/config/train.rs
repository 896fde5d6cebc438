//! The `[train]` section: epochs, the optimiser and its schedule, what
//! selects the best epoch, and the class weights of the loss.

use anyhow::{Result, bail};
use serde::{Deserialize, Serialize};

use super::Backend;

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TrainConfig {
    pub epochs: usize,
    pub batch_size: usize,
    pub learning_rate: f64,
    pub weight_decay: f64,
    /// Reshuffle the training graphs every epoch.
    pub shuffle: bool,
    pub device: Backend,
    /// `adam` (weight decay added to the gradient, PyTorch's Adam) or `adamw`
    /// (decoupled: the weights shrink by lr × weight_decay each step).
    pub optimizer: Optimizer,
    /// The learning rate over epochs (see `train::controls::learning_rate`).
    pub schedule: Schedule,
    /// Epochs of linear warm-up (1/w, 2/w, … of the rate) before the schedule.
    pub warmup_epochs: usize,
    /// `step`: the rate is multiplied by `step_gamma` every `step_epochs`.
    pub step_epochs: usize,
    pub step_gamma: f64,
    /// `cosine`: the rate the schedule ends at.
    pub min_learning_rate: f64,
    /// Scale the gradient down to this global L2 norm when above it (0 = off).
    pub gradient_clip_norm: f64,
    /// What picks `best` and what early stopping watches.
    pub monitor: Monitor,
    /// Whether `monitor` is better higher or lower (`auto`: lower for the
    /// loss, higher for the others).
    pub mode: MonitorMode,
    /// Stop after this many epochs without an improvement of the monitored
    /// metric by more than `min_delta` (0 = never stop early).
    pub patience: usize,
    pub min_delta: f64,
    /// Weights of the classes in the loss: `none`, `balanced` (n / (classes ×
    /// n_class) on the training split) or a table `{ label = weight }`.
    pub class_weights: ClassWeights,
    /// Keep the checkpoints of the k best epochs by `monitor`
    /// (`checkpoints/epoch-NNNN.safetensors`) besides `best` and `last`
    /// (1 = `best` only).
    pub save_top_k: usize,
    /// Train with the model's hand-written forward and backward pass on the
    /// CPU where the architecture allows (`models::ecc::fused`,
    /// `models::gcn_gru::fused`); false: burn's autodiff, as on the GPU.
    pub fused: bool,
}

impl Default for TrainConfig {
    fn default() -> Self {
        Self {
            epochs: 100,
            batch_size: 1000,
            learning_rate: 1e-3,
            weight_decay: 0.0,
            shuffle: true,
            device: Backend::Flex,
            optimizer: Optimizer::Adam,
            schedule: Schedule::Constant,
            warmup_epochs: 0,
            step_epochs: 30,
            step_gamma: 0.1,
            min_learning_rate: 0.0,
            gradient_clip_norm: 0.0,
            monitor: Monitor::ValAcc,
            mode: MonitorMode::Auto,
            patience: 0,
            min_delta: 0.0,
            class_weights: ClassWeights::default(),
            save_top_k: 1,
            fused: true,
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Optimizer {
    Adam,
    Adamw,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Schedule {
    Constant,
    Step,
    Cosine,
}

/// A validation metric; loss is better lower, the others higher.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Monitor {
    ValLoss,
    ValAcc,
    ValMacroF1,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum MonitorMode {
    Auto,
    Min,
    Max,
}

impl Monitor {
    /// Its name in the config and in `metrics.csv`.
    pub fn name(self) -> &'static str {
        match self {
            Self::ValLoss => "val_loss",
            Self::ValAcc => "val_acc",
            Self::ValMacroF1 => "val_macro_f1",
        }
    }
}

/// How the loss weighs the classes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum ClassWeights {
    /// `none` or `balanced`.
    Rule(WeightRule),
    /// A weight per label (labels left out weigh 1).
    Table(std::collections::BTreeMap<String, f64>),
}

impl Default for ClassWeights {
    fn default() -> Self {
        Self::Rule(WeightRule::None)
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum WeightRule {
    None,
    Balanced,
}

impl TrainConfig {
    /// The `[train]` counts and rates.
    pub(super) fn validate(&self) -> Result<()> {
        if self.epochs == 0 {
            bail!("train.epochs = 0 is out of range: expected at least 1");
        }
        if self.batch_size == 0 {
            bail!("train.batch_size = 0 is out of range: expected at least 1");
        }
        if !(self.learning_rate.is_finite() && self.learning_rate > 0.0) {
            bail!(
                "train.learning_rate = {} is out of range: expected a positive number",
                self.learning_rate
            );
        }
        if !(self.weight_decay.is_finite() && self.weight_decay >= 0.0) {
            bail!(
                "train.weight_decay = {} is out of range: expected 0 or more",
                self.weight_decay
            );
        }
        if self.warmup_epochs >= self.epochs && self.warmup_epochs > 0 {
            bail!(
                "train.warmup_epochs = {} is out of range: expected fewer than train.epochs = {}",
                self.warmup_epochs,
                self.epochs
            );
        }
        if self.step_epochs == 0 {
            bail!("train.step_epochs = 0 is out of range: expected at least 1");
        }
        if self.save_top_k == 0 {
            bail!("train.save_top_k = 0 is out of range: expected at least 1 (1 = best only)");
        }
        if !(self.step_gamma.is_finite() && self.step_gamma > 0.0 && self.step_gamma <= 1.0) {
            bail!(
                "train.step_gamma = {} is out of range: expected 0 < value <= 1",
                self.step_gamma
            );
        }
        if !(self.min_learning_rate.is_finite()
            && (0.0..=self.learning_rate).contains(&self.min_learning_rate))
        {
            bail!(
                "train.min_learning_rate = {} is out of range: expected 0 <= value <= train.learning_rate",
                self.min_learning_rate
            );
        }
        for (key, v) in [
            ("gradient_clip_norm", self.gradient_clip_norm),
            ("min_delta", self.min_delta),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                bail!("train.{key} = {v} is out of range: expected 0 or more");
            }
        }
        if let ClassWeights::Table(t) = &self.class_weights
            && let Some((label, w)) = t.iter().find(|(_, w)| !(w.is_finite() && **w > 0.0))
        {
            bail!("train.class_weights.{label} = {w} is out of range: expected a positive number");
        }
        Ok(())
    }
}
