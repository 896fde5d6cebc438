//! `hoi eval`'s pipeline: a run's model on labelled data, as a classification
//! report. Either model; the data is read with the run's own camera and limits.

use std::path::Path;

use anyhow::{Result, bail};

use crate::config::Backend;
use crate::data::{LabelPolicy, note_unseen};
use crate::models::{self, Trained};
use crate::report::Report;

/// The report of the run's `which` checkpoint on the labelled file `data`.
pub fn evaluate(run: &Path, which: &str, data: &Path, device: Backend) -> Result<Report> {
    let report = evaluate_quietly(run, which, data, device)?;
    if let Some(w) = seen_in_training(run, data)? {
        eprintln!("{w}");
    }
    Ok(report)
}

/// A warning when `data` is the run's own training file: the samples it
/// trained on, or chose its best epoch with, are then in the report, which
/// overstates how the model does on new data. The run knows its split
/// (`split.json`), so the warning can say how many.
fn seen_in_training(run: &Path, data: &Path) -> Result<Option<String>> {
    let config = crate::config::Config::load(&run.join("config.toml"))?;
    let same = |a: &Path, b: &Path| match (std::fs::canonicalize(a), std::fs::canonicalize(b)) {
        (Ok(a), Ok(b)) => a == b,
        _ => false,
    };
    if !config.data.path.as_deref().is_some_and(|p| same(p, data)) {
        return Ok(None);
    }
    let split: serde_json::Value = match std::fs::read_to_string(run.join("split.json")) {
        Ok(text) => serde_json::from_str(&text).unwrap_or_default(),
        Err(_) => serde_json::Value::Null,
    };
    let count = |part: &str| split[part].as_array().map_or(0, Vec::len);
    let (train, val, test) = (count("train"), count("val"), count("test"));
    let what = if config.data.test_path.is_some() {
        format!(
            "all {} of its samples were trained on ({train}) or used to choose the checkpoint ({val})",
            train + val
        )
    } else {
        format!(
            "{} of its {} samples were trained on ({train}) or used to choose the checkpoint ({val}); only {test} are the run's test split",
            train + val,
            train + val + test
        )
    };
    Ok(Some(format!(
        "warning: {} is this run's training data: {what}. This report overstates accuracy on new data: \
         the run's test report ({}) is the honest figure, or evaluate on data it never saw",
        data.display(),
        run.join("test").display()
    )))
}

fn evaluate_quietly(run: &Path, which: &str, data: &Path, device: Backend) -> Result<Report> {
    match models::load(run, which, device)? {
        Trained::GcnGru(model) => {
            let config = &model.checkpoint.card.config;
            let dataset = config.load_data(data, LabelPolicy::Required)?;
            let (truth, probs) = model.evaluate(&dataset.graphs, data)?;
            note_unseen(
                &dataset.graphs,
                &model.checkpoint.card.objects,
                config.data.unknown_object.as_deref(),
            );
            if truth.is_empty() {
                bail!(
                    "{}: no evaluation windows: the sequences are shorter than the model's {} steps of {} frames",
                    data.display(),
                    model.arch.steps,
                    model.arch.stride
                );
            }
            Ok(Report::from_probabilities(model.labels(), &truth, &probs))
        }
        Trained::Ecc(mut model) => {
            let config = &model.checkpoint.card.config;
            let dataset = config.load_data(data, LabelPolicy::Required)?;
            model.learn_classes(&dataset.graphs)?;
            let encoder = model.encoder();
            let graphs = dataset
                .graphs
                .iter()
                .map(|g| encoder.encode(g, data))
                .collect::<Result<Vec<_>, _>>()
                .map_err(|e| model.input_error(e, dataset.has_frame || dataset.has_robot))?;
            note_unseen(
                &dataset.graphs,
                encoder.objects,
                model.checkpoint.card.config.data.unknown_object.as_deref(),
            );
            let probs = model.predict(&graphs);
            let truth: Vec<usize> = graphs
                .iter()
                .map(|g| g.label.expect("labels required"))
                .collect();
            Ok(Report::from_probabilities(
                &model.checkpoint.card.labels,
                &truth,
                &probs,
            ))
        }
    }
}
