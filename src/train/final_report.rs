//! After the last epoch: the best and last checkpoints calibrated on the
//! validation split (never on test examples), the feature bound recorded in
//! their cards, and the test report of the best checkpoint
//! (`test/report.json`, the table on stdout).

use std::path::Path;

use anyhow::Result;
use burn::tensor::Device;

use super::{Learner, Part};
use crate::checkpoint::{self, CheckArchitecture, EpochMetrics};
use crate::report::{self, Report};

/// Calibrates the best and last checkpoints on the validation split (never on
/// test examples) and reports the best on the test split.
pub(super) fn final_report<L: Learner>(
    learner: &L,
    out: &Path,
    history: &[EpochMetrics],
    device: &Device,
    quiet: bool,
    check: CheckArchitecture,
) -> Result<()> {
    let cfg = learner.config();
    for which in ["best", "last"] {
        let file = checkpoint::path(out, which);
        let net = learner.finish(learner.load(&checkpoint::load(&file, check)?, device)?);
        if let Some(bound) = learner.feature_bound(&net, device) {
            checkpoint::update_card(&file, |c| c.feature_bound = Some(bound))?;
        }
    }
    let ck = checkpoint::load(&checkpoint::path(out, "best"), check)?;
    let best_net = learner.finish(learner.load(&ck, device)?);
    let temperature = if cfg.confidence.calibrate {
        let truth = learner.truth(Part::Val);
        let t = report::fit_temperature(&learner.logits_of(&best_net, Part::Val, device), &truth);
        checkpoint::set_temperature(&checkpoint::path(out, "best"), t)?;
        // `last` gets its own, so `--checkpoint last` answers calibrated too
        // (and its threshold means what it means for `best`).
        let last_file = checkpoint::path(out, "last");
        let last = checkpoint::load(&last_file, check)?;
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
