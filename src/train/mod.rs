//! `hoi train`: split, train with Adam, validate, checkpoint, and report on the
//! test split with the best checkpoint. One loop for every model: each family
//! ([`crate::models::Family`]) brings a [`Learner`] (`models/*/learner.rs`:
//! scene graphs for ECC and GAT, windows of sequences for GCN-GRU). The
//! families come from the layer above as a [`Dispatch`]
//! ([`crate::models::DISPATCH`]): this module names no model.
//!
//! Reproducibility: the split, the initial weights, the per-epoch shuffles and the
//! dropout masks all derive from the config's seed (and the epoch number), never
//! from state that a kill could lose. So `--resume` from the `last` checkpoint
//! replays exactly what the uninterrupted run would have done.
//!
//! | file | what it holds |
//! |---|---|
//! | `run.rs` | [`TrainOptions`], [`run`], [`RunStart`], [`Dispatch`], the run directory, [`start`] |
//! | `learner.rs` | the [`Learner`] seam and the held-out [`Part`]s |
//! | `fit.rs` | the loop: epochs, validation, early stopping, resume, [`time_epochs`] |
//! | `records.rs` | each epoch's checkpoints, `metrics.csv` and the curves |
//! | `final_report.rs` | calibration and the test report after the last epoch |
//! | `loss.rs` | targets, (weighted) cross-entropy, [`loss_and_accuracy`] |
//! | [`split`], [`controls`], [`optim`], [`cv`], [`interrupt`] | splits, schedules and stopping, Adam, `hoi cv`, Ctrl-C |
//! | [`bench`] | `hoi bench`'s seam: what a family's case is asked for, and its measuring tools |

pub mod bench;
pub mod controls;
pub mod cv;
mod final_report;
mod fit;
pub mod interrupt;
mod learner;
mod loss;
pub mod optim;
mod records;
mod run;
pub mod split;
pub(crate) mod writer;

use fit::Phases;
pub(crate) use fit::time_epochs;
pub(crate) use learner::{Learner, Part};
pub(crate) use loss::{FusedStep, LossWeights};
pub use loss::{cross_entropy, loss_and_accuracy, targets, weighted_cross_entropy};
pub use run::{Dispatch, RunStart, TaughtFrom, TrainOptions, run, train_config};
pub(crate) use run::{default_run_dir, start};
pub use split::{Split, SplitSamples};
