//! `hoi cv`: K-fold cross-validation, the figure to report for a small
//! dataset (the seed's 352 graphs give a test split of 70, whose accuracy
//! moves by several points with the seed).
//!
//! Each fold is an ordinary run directory (`fold-1` … `fold-K`, resumable,
//! its config naming its fold): the test side is fold k of K by the data's
//! split rule (scenes, recordings stratified by label, or contiguous blocks of
//! each recording; see [`super::split`]); the other K − 1 folds train, with
//! `data.val_fraction` of their units held out for validation (0: none).
//! An `--out` that holds a cross-validation is refused unless `--resume` or
//! `--force` says what to do with it, as `hoi train` does.
//! `cv.csv` and `cv.md` hold each fold's test accuracy and macro-F1 and their
//! mean ± standard deviation.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};

use crate::config::Config;

/// What `hoi cv` is asked for (its flags, in `cli/cv.rs`). `None` keeps the
/// config's value.
#[derive(Debug, Clone)]
pub struct CvOptions {
    pub config: Option<PathBuf>,
    pub data: Option<PathBuf>,
    /// K, at least 2.
    pub folds: usize,
    /// The folder of the fold runs and the summary [default: runs/<config name>-cv].
    pub out: Option<PathBuf>,
    /// Epochs of each fold's training.
    pub epochs: Option<usize>,
    pub seed: Option<u64>,
    pub split: Option<crate::config::SplitRule>,
    /// `KEY=VALUE` config overrides, as for `hoi train`.
    pub sets: Vec<String>,
    /// Replace the cross-validation in `out`; not with `resume`.
    pub force: bool,
    /// Continue the cross-validation in `out`.
    pub resume: bool,
    pub quiet: bool,
}

/// One fold's test figures.
#[derive(Debug, Clone, PartialEq)]
pub struct FoldResult {
    /// Samples of the training and validation sides.
    pub trained: usize,
    pub validated: usize,
    /// Test graphs.
    pub graphs: usize,
    pub accuracy: f64,
    pub macro_f1: f64,
}

/// Runs `hoi cv` with the families of `models`.
pub fn run(opts: &CvOptions, models: super::Dispatch) -> Result<()> {
    let mut config = Config::resolve(opts.config.as_deref(), &opts.sets)?;
    if let Some(e) = opts.epochs {
        config.train.epochs = e;
    }
    // As `hoi train` takes them.
    super::TrainOptions {
        data: opts.data.clone(),
        seed: opts.seed,
        split: opts.split,
        ..Default::default()
    }
    .override_data(&mut config)?;
    config.data.folds = opts.folds;
    config.data.fold = 0;
    config.validate()?;
    let out = opts
        .out
        .clone()
        .unwrap_or_else(|| super::default_run_dir(opts.config.as_deref(), "-cv"));
    let earlier = earlier_results(&out)?;
    if !earlier.is_empty() && !opts.force && !opts.resume {
        bail!(
            "{} already holds a cross-validation ({}): pass --resume to continue it, --force to replace it, or --out elsewhere",
            out.display(),
            earlier.join(", ")
        );
    }
    if opts.force {
        // Folds beyond this K belong to the cross-validation being replaced.
        for name in &earlier {
            let fold = name
                .strip_prefix("fold-")
                .and_then(|k| k.parse::<usize>().ok());
            if fold.is_some_and(|k| k > opts.folds) {
                crate::files::remove_run_files(&out.join(name), &[])?;
            }
        }
    }
    let mut results = Vec::new();
    for fold in 0..opts.folds {
        let mut c = config.clone();
        c.data.fold = fold;
        let dir = out.join(format!("fold-{}", fold + 1));
        if opts.resume && crate::files::is_run(&dir) {
            let stored = Config::load(&dir.join("config.toml"))?;
            if stored.to_toml() != c.to_toml() {
                bail!(
                    "--resume: {} was run with another config than this command gives (compare `hoi config show --config {}` with this command's flags): run the same command with --resume, or --force to replace the cross-validation",
                    dir.display(),
                    dir.join("config.toml").display()
                );
            }
            super::run(
                &super::TrainOptions {
                    resume: Some(dir.clone()),
                    quiet: true,
                    ..Default::default()
                },
                models,
            )?;
        } else {
            super::train_config(c, &dir, true, models)?;
        }
        let r = read_fold(&dir)?;
        if !opts.quiet {
            eprintln!(
                "fold {}/{}: accuracy {:.2} %, macro-F1 {:.2} % on {} test graphs, trained on {} samples ({} of them for validation) ({})",
                fold + 1,
                opts.folds,
                100.0 * r.accuracy,
                100.0 * r.macro_f1,
                r.graphs,
                r.trained + r.validated,
                r.validated,
                dir.display()
            );
        }
        results.push(r);
    }
    let rule = std::fs::read_to_string(out.join("fold-1").join("split.json"))
        .ok()
        .and_then(|t| serde_json::from_str::<serde_json::Value>(&t).ok())
        .and_then(|v| {
            v["rule"]
                .as_str()
                .map(|r| r.split(';').next().unwrap_or(r).to_string())
        })
        .unwrap_or_default();
    let validation = if config.data.val_fraction > 0.0 {
        format!(
            "{} % of them held out for validation (data.val_fraction)",
            100.0 * config.data.val_fraction
        )
    } else {
        "no validation (data.val_fraction = 0)".to_string()
    };
    let md = markdown(&results, &rule, &validation);
    crate::files::write_atomic(&out.join("cv.md"), md.as_bytes())?;
    crate::files::write_atomic(&out.join("cv.csv"), csv_table(&results)?.as_bytes())?;
    print!("{md}");
    if !opts.quiet {
        eprintln!("wrote {}/cv.md and cv.csv", out.display());
    }
    Ok(())
}

/// What a cross-validation wrote in `out` before: its fold runs and summary.
fn earlier_results(out: &Path) -> Result<Vec<String>> {
    let mut found = Vec::new();
    let Ok(entries) = std::fs::read_dir(out) else {
        return Ok(found);
    };
    for entry in entries {
        let entry = entry.with_context(|| format!("cannot read {}", out.display()))?;
        let name = entry.file_name().to_string_lossy().into_owned();
        let is_fold = name.starts_with("fold-") && crate::files::is_run(&entry.path());
        let is_summary =
            (name == "cv.md" || name == "cv.csv") && crate::files::is_hoi_file(&entry.path());
        if is_fold || is_summary {
            found.push(name);
        }
    }
    // fold-2 before fold-10.
    found.sort_by_key(|n| {
        let k = n
            .strip_prefix("fold-")
            .and_then(|k| k.parse::<usize>().ok());
        (k.is_none(), k, n.clone())
    });
    Ok(found)
}

/// A fold run's test report (`test/report.json`) and the sizes of its
/// training and validation sides (`split.json`).
fn read_fold(dir: &Path) -> Result<FoldResult> {
    let split: serde_json::Value = std::fs::read_to_string(dir.join("split.json"))
        .ok()
        .and_then(|t| serde_json::from_str(&t).ok())
        .unwrap_or_default();
    let count = |part: &str| split[part].as_array().map_or(0, Vec::len);
    let file = dir.join("test").join("report.json");
    let text = std::fs::read_to_string(&file).with_context(|| {
        format!(
            "{}: the fold has no test report (is its test fold empty?)",
            file.display()
        )
    })?;
    let v: serde_json::Value =
        serde_json::from_str(&text).with_context(|| format!("{}: unreadable", file.display()))?;
    let f1: Vec<f64> = v["per_class"]
        .as_object()
        .map(|m| m.values().filter_map(|c| c["f1"].as_f64()).collect())
        .unwrap_or_default();
    Ok(FoldResult {
        trained: count("train"),
        validated: count("val"),
        graphs: v["graphs"].as_u64().unwrap_or(0) as usize,
        accuracy: v["accuracy"].as_f64().unwrap_or(0.0),
        macro_f1: f1.iter().sum::<f64>() / f1.len().max(1) as f64,
    })
}

/// The mean and the sample standard deviation (n − 1; 0 for one value).
pub fn mean_sd(values: &[f64]) -> (f64, f64) {
    let n = values.len() as f64;
    let mean = values.iter().sum::<f64>() / n.max(1.0);
    if values.len() < 2 {
        return (mean, 0.0);
    }
    let var = values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1.0);
    (mean, var.sqrt())
}

fn markdown(results: &[FoldResult], rule: &str, validation: &str) -> String {
    let k = results.len();
    let mut s = format!(
        "{k}-fold cross-validation (split by {rule}): each fold tested once, trained on the other {}, {validation}\n\n| fold | trained on | test graphs | accuracy (%) | macro-F1 (%) |\n|---|---:|---:|---:|---:|\n",
        k.saturating_sub(1)
    );
    for (i, r) in results.iter().enumerate() {
        s.push_str(&format!(
            "| {} | {} | {} | {:.2} | {:.2} |\n",
            i + 1,
            r.trained,
            r.graphs,
            100.0 * r.accuracy,
            100.0 * r.macro_f1
        ));
    }
    let (acc, acc_sd) = mean_sd(&results.iter().map(|r| r.accuracy).collect::<Vec<_>>());
    let (f1, f1_sd) = mean_sd(&results.iter().map(|r| r.macro_f1).collect::<Vec<_>>());
    s.push_str(&format!(
        "| mean ± sd | | {} | {:.2} ± {:.2} | {:.2} ± {:.2} |\n",
        results.iter().map(|r| r.graphs).sum::<usize>(),
        100.0 * acc,
        100.0 * acc_sd,
        100.0 * f1,
        100.0 * f1_sd
    ));
    s
}

fn csv_table(results: &[FoldResult]) -> Result<String> {
    let mut w = csv::Writer::from_writer(Vec::new());
    w.write_record(["fold", "test_graphs", "accuracy", "macro_f1"])?;
    for (i, r) in results.iter().enumerate() {
        w.write_record([
            (i + 1).to_string(),
            r.graphs.to_string(),
            format!("{:.6}", r.accuracy),
            format!("{:.6}", r.macro_f1),
        ])?;
    }
    let (acc, acc_sd) = mean_sd(&results.iter().map(|r| r.accuracy).collect::<Vec<_>>());
    let (f1, f1_sd) = mean_sd(&results.iter().map(|r| r.macro_f1).collect::<Vec<_>>());
    let total = results.iter().map(|r| r.graphs).sum::<usize>().to_string();
    w.write_record(["mean", &total, &format!("{acc:.6}"), &format!("{f1:.6}")])?;
    w.write_record(["sd", "", &format!("{acc_sd:.6}"), &format!("{f1_sd:.6}")])?;
    Ok(String::from_utf8(w.into_inner()?)?)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mean_and_sample_standard_deviation_by_hand() {
        // 2, 4, 4, 4, 5, 5, 7, 9: mean 5, squared deviations sum to 32, / 7.
        let (m, sd) = mean_sd(&[2.0, 4.0, 4.0, 4.0, 5.0, 5.0, 7.0, 9.0]);
        assert_eq!(m, 5.0);
        assert!((sd - (32.0f64 / 7.0).sqrt()).abs() < 1e-12);
        assert_eq!(mean_sd(&[0.5]), (0.5, 0.0));
    }

    #[test]
    fn the_table_holds_every_fold_and_the_summary() {
        let r = |a: f64, f: f64| FoldResult {
            trained: 18,
            validated: 2,
            graphs: 10,
            accuracy: a,
            macro_f1: f,
        };
        let md = markdown(
            &[r(0.9, 0.8), r(0.7, 0.6)],
            "sample: 20 samples at random",
            "no validation",
        );
        assert!(md.contains("trained on the other 1, no validation"), "{md}");
        assert!(md.contains("| 1 | 18 | 10 | 90.00 | 80.00 |"), "{md}");
        assert!(
            md.contains("| mean ± sd | | 20 | 80.00 ± 14.14 | 70.00 ± 14.14 |"),
            "{md}"
        );
    }
}
