//! `hoi eval`'s pipeline: a run's model on labelled data, as a classification
//! report. Either model; the data is read with the run's own camera and limits.

use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;

use anyhow::{Result, bail};

use crate::config::Backend;
use crate::data::{Graph, LabelPolicy, note_unseen};
use crate::models::{self, Trained};
use crate::report::Report;

/// The report of the run's `which` checkpoint on the labelled file `data`.
pub fn evaluate(run: &Path, which: &str, data: &Path, device: Backend) -> Result<Report> {
    let (report, dataset) = evaluate_quietly(run, which, data, device)?;
    if let Some(w) = seen_in_training(run, data, &dataset.graphs)? {
        eprintln!("{w}");
    }
    Ok(report)
}

/// A warning when `data` holds samples the run trained on, or chose its best
/// epoch with: they are then in the report, which overstates how the model
/// does on new data. Samples are matched by id and content fingerprint
/// (`split.json`'s `seen`), wherever the file lives; a run written before
/// fingerprints is matched by the path of its training file.
fn seen_in_training(run: &Path, data: &Path, graphs: &[Graph]) -> Result<Option<String>> {
    let config = crate::config::Config::load(&run.join("config.toml"))?;
    let split: serde_json::Value = match std::fs::read_to_string(run.join("split.json")) {
        Ok(text) => serde_json::from_str(&text).unwrap_or_default(),
        Err(_) => serde_json::Value::Null,
    };
    let names = |part: &str| -> BTreeSet<&str> {
        split[part]
            .as_array()
            .map(|a| a.iter().filter_map(|v| v.as_str()).collect())
            .unwrap_or_default()
    };
    let (train_names, val_names) = (names("train"), names("val"));
    let (train, val, test) = (train_names.len(), val_names.len(), names("test").len());
    let same_path = config.data.path.as_deref().is_some_and(|p| {
        match (std::fs::canonicalize(p), std::fs::canonicalize(data)) {
            (Ok(a), Ok(b)) => a == b,
            _ => false,
        }
    });
    // (trained on, validated on, samples of `data`)
    let (t, v, total) = match split["seen"].as_object().filter(|m| !m.is_empty()) {
        Some(seen) => {
            let fingerprints = crate::data::fingerprint::of_samples(graphs);
            let (mut t, mut v) = (0, 0);
            for (sample, h) in &fingerprints {
                let hex = crate::data::fingerprint::hex(*h);
                if seen.get(*sample).and_then(|s| s.as_str()) != Some(hex.as_str()) {
                    continue;
                }
                if train_names.contains(sample) {
                    t += 1;
                } else if val_names.contains(sample) {
                    v += 1;
                }
            }
            (t, v, fingerprints.len())
        }
        None if same_path => (train, val, train + val + test),
        None => (0, 0, 0),
    };
    if t + v == 0 {
        return Ok(None);
    }
    // The training file itself, or a copy: every sample the run saw, and
    // besides them only its test split.
    let held_out = if config.data.test_path.is_some() {
        0
    } else {
        test
    };
    let copy = t == train && v == val && total == t + v + held_out;
    let what = format!(
        "{} of its {total} samples were trained on ({t}) or used to choose the checkpoint ({v})",
        t + v
    );
    let what = match (copy, config.data.test_path.is_some()) {
        (true, true) => format!(
            "all {} of its samples were trained on ({t}) or used to choose the checkpoint ({v})",
            t + v
        ),
        (true, false) => format!("{what}; only {test} are the run's test split"),
        (false, _) => what,
    };
    let is = if same_path {
        "is this run's training data"
    } else if copy {
        "is a copy of this run's training data (matched by sample id and content)"
    } else {
        "holds samples this run saw in training (matched by sample id and content)"
    };
    Ok(Some(format!(
        "warning: {} {is}: {what}. This report overstates accuracy on new data: \
         the run's test report ({}) is the honest figure, or evaluate on data it never saw",
        data.display(),
        run.join("test").display()
    )))
}

fn evaluate_quietly(
    run: &Path,
    which: &str,
    data: &Path,
    device: Backend,
) -> Result<(Report, crate::data::Dataset)> {
    match models::load(run, which, device)? {
        Trained::Windows(model) => {
            let config = &model.checkpoint().card.config;
            let dataset = config.load_data(data, LabelPolicy::Required)?;
            model.check_input(dataset.has_frame, data)?;
            let (truth, probs) = model.evaluate(&dataset.graphs, data)?;
            note_unseen(
                &dataset.graphs,
                &model.checkpoint().card.objects,
                config.data.unknown_object.as_deref(),
            );
            if truth.is_empty() {
                bail!(
                    "{}: no evaluation windows: the sequences are shorter than the model's {} steps of {} frames",
                    data.display(),
                    model.window().steps,
                    model.window().stride
                );
            }
            let report = Report::from_probabilities(
                model.labels(),
                &truth,
                &probs,
                config.confidence.threshold,
            )
            .of_windows();
            Ok((report, dataset))
        }
        Trained::Graphs(mut model) => {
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
            let report = Report::from_probabilities(
                &model.checkpoint.card.labels,
                &truth,
                &probs,
                model.checkpoint.card.config.confidence.threshold,
            );
            Ok((report, dataset))
        }
    }
}

/// The object-set baseline: what the *set* of objects in a graph says
/// without their positions. Each test graph gets the label most training
/// graphs with the same set had (ties: the label first by name); a set never
/// seen in training gets the training data's most common label (ties the
/// same). Deterministic, so its figure can stand in the README. A model that
/// does not beat it has not learned from positions.
pub fn object_set_baseline(train: &[Graph], test: &[Graph]) -> f64 {
    type Votes = BTreeMap<String, usize>;
    let set =
        |g: &Graph| -> BTreeSet<String> { g.nodes.iter().map(|n| n.object.clone()).collect() };
    let mut by_set: BTreeMap<BTreeSet<String>, Votes> = BTreeMap::new();
    let mut overall = Votes::new();
    for g in train {
        let Some(label) = &g.label else { continue };
        *by_set
            .entry(set(g))
            .or_default()
            .entry(label.clone())
            .or_default() += 1;
        *overall.entry(label.clone()).or_default() += 1;
    }
    // The most votes; among equals the first by name (BTreeMap order).
    let winner = |v: &Votes| -> Option<String> {
        let top = v.values().copied().max()?;
        v.iter().find(|(_, n)| **n == top).map(|(l, _)| l.clone())
    };
    let fallback = winner(&overall);
    let hits = test
        .iter()
        .filter(|g| {
            let guess = by_set.get(&set(g)).and_then(winner).or(fallback.clone());
            guess.is_some() && guess == g.label
        })
        .count();
    hits as f64 / test.len().max(1) as f64
}

/// `hoi baseline`: the object-set baseline on the test side of the split
/// `hoi train` would make of the same data and config.
pub fn baseline(config_file: Option<&Path>, data: Option<&Path>) -> Result<String> {
    let mut config = match config_file {
        Some(p) => crate::config::Config::load(p)?,
        None => crate::config::Config::default(),
    };
    if let Some(d) = data {
        config.data.path = Some(d.to_path_buf());
    }
    config.validate()?;
    let Some(path) = config.data.path.clone() else {
        bail!("no data: pass --data PATH or set data.path in the config");
    };
    let dataset = config.load_data(&path, LabelPolicy::Required)?;
    let (train, test): (Vec<Graph>, Vec<Graph>) = match &config.data.test_path {
        Some(t) => (
            dataset.graphs.clone(),
            config.load_data(t, LabelPolicy::Required)?.graphs,
        ),
        None => {
            let split = crate::train::split::split(
                &dataset,
                &config.data,
                config.data.test_fraction,
                config.seed,
            )?;
            let pick = |idx: &[usize]| idx.iter().map(|&i| dataset.graphs[i].clone()).collect();
            let mut train: Vec<Graph> = pick(&split.train);
            train.extend(pick(&split.val));
            (train, pick(&split.test))
        }
    };
    if test.is_empty() {
        bail!("the split leaves no test graphs: raise data.test_fraction or give data.test_path");
    }
    let acc = object_set_baseline(&train, &test);
    Ok(format!(
        "object-set baseline (majority label per set of objects, no positions): {:.2} % on {} test graphs, voted by {} training graphs",
        100.0 * acc,
        test.len(),
        train.len()
    ))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::data::Node;

    fn g(label: &str, objects: &[&str]) -> Graph {
        Graph {
            sample: String::new(),
            frame: 0,
            robot: "0".into(),
            label: Some(label.into()),
            nodes: objects
                .iter()
                .map(|o| Node {
                    object: o.to_string(),
                    ..Node::default()
                })
                .collect(),
        }
    }

    #[test]
    fn the_object_set_baseline_by_hand() {
        let train = [
            g("eat", &["face", "cup"]),
            g("eat", &["face", "cup"]),
            g("read", &["face", "cup"]),
            // A tie on {face, book}: "read" < "work" by name.
            g("work", &["face", "book"]),
            g("read", &["face", "book"]),
        ];
        let test = [
            g("eat", &["cup", "face"]),   // {cup, face}: eat (2 votes to 1): right
            g("read", &["face", "book"]), // tie, read first by name: right
            g("work", &["face", "book"]), // the same guess: wrong
            g("eat", &["face", "pizza"]), // unseen set: the overall majority, eat (2) vs read (2): eat by name: right
        ];
        assert_eq!(object_set_baseline(&train, &test), 0.75);
    }
}
