//! `hoi eval`'s pipeline: a run's model on labelled data, as a classification
//! report. Either model; the data is read with the run's own camera and limits.

use std::path::Path;

use anyhow::{Result, bail};

use crate::config::Backend;
use crate::data::LabelPolicy;
use crate::models::{self, Trained};
use crate::report::Report;

/// The report of the run's `which` checkpoint on the labelled file `data`.
pub fn evaluate(run: &Path, which: &str, data: &Path, device: Backend) -> Result<Report> {
    match models::load(run, which, device)? {
        Trained::GcnGru(model) => {
            let config = &model.checkpoint.card.config;
            let dataset = config.load_data(data, LabelPolicy::Required)?;
            let (truth, probs) = model.evaluate(&dataset.graphs, data)?;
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
                .collect::<Result<Vec<_>, _>>()?;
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
