//! The model's section of a run's page (`hoi report`): what the run's best
//! checkpoint says of its test split, by what the model answers: a few
//! explained test graphs (ECC, GAT: `hoi explain`'s drawing) or accuracy by
//! robot and by time since a sequence started (GCN-GRU). It lives here, above
//! [`crate::report`], so that the report names no model.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::Path;

use anyhow::Result;

use crate::config::{Backend, Config};
use crate::data::LabelPolicy;
use crate::models::{self, Trained};
use crate::report::html::{self, Section, inline_svg, table};
use crate::report::plot::escape;

/// The page of a run directory (`hoi report`), with its model's section.
pub fn run_page(run: &Path, backend: Backend) -> Result<String> {
    html::run_page(run, |config| model_section(run, config, backend))
}

/// What the model says of the test split: a few explained graphs (ECC), or
/// accuracy by robot and by time since the sequence started (GCN-GRU).
fn model_section(run: &Path, config: &Config, backend: Backend) -> Result<Option<Section>> {
    // The test side: a separate test file whole, or the test split's samples
    // of the training file (names alone would match across two files).
    let (path, keep): (&Path, Option<std::collections::HashSet<String>>) =
        match config.data.test_path.as_deref() {
            Some(test) => (test, None),
            None => {
                let split: serde_json::Value = match std::fs::read_to_string(run.join("split.json"))
                {
                    Ok(t) => serde_json::from_str(&t)?,
                    Err(_) => return Ok(None),
                };
                let names = split["test"]
                    .as_array()
                    .map(|a| {
                        a.iter()
                            .filter_map(|v| v.as_str().map(String::from))
                            .collect()
                    })
                    .unwrap_or_default();
                match config.data.path.as_deref() {
                    Some(p) => (p, Some(names)),
                    None => return Ok(None),
                }
            }
        };
    if !path.exists() {
        return Ok(None);
    }
    let data = config.load_data(path, LabelPolicy::Optional)?;
    let graphs: Vec<crate::data::Graph> = data
        .graphs
        .into_iter()
        .filter(|g| keep.as_ref().is_none_or(|k| k.contains(&g.sample)))
        .collect();
    if graphs.is_empty() {
        return Ok(None);
    }
    Ok(Some(match models::load(run, "best", backend)? {
        Trained::Graphs(mut model) => explained_section(&mut model, graphs, path)?,
        Trained::Windows(model) => by_robot_section(&*model, graphs, path)?,
    }))
}

/// A few test graphs as `hoi explain` draws them.
fn explained_section(
    model: &mut crate::models::scene::model::GraphModel,
    graphs: Vec<crate::data::Graph>,
    path: &Path,
) -> Result<Section> {
    // Graphs the model is not certain of: at p ≈ 1 every object's effect on
    // the probability is nil, and the page would show nothing of why. Taken
    // in data order below SATURATED, then the least confident of the rest.
    const CANDIDATES: usize = 200;
    const SHOWN: usize = 3;
    const SATURATED: f64 = 0.99;
    let candidates: Vec<crate::data::Graph> = graphs.into_iter().take(CANDIDATES).collect();
    let all = crate::models::scene::explain::explain(model, &candidates, path)?;
    let probabilities: Vec<f64> = all.iter().map(|e| e.probability).collect();
    let order = not_saturated_first(&probabilities, SATURATED, SHOWN);
    let few: Vec<&crate::data::Graph> = order.iter().map(|&i| &candidates[i]).collect();
    let explained: Vec<&crate::models::scene::explain::Explanation> =
        order.iter().map(|&i| &all[i]).collect();
    let mut body = String::from(
        "<p>Each object removed in turn: red supported the answer, blue spoke against it; the number is its effect on the answer's log-odds, ln p / (1 − p) (<code>hoi explain</code>). Shown: test graphs the model is least sure of, below p = 0.99 where there are any.</p>",
    );
    for e in explained {
        let _ = write!(
            body,
            "<h3>{} (true: {}): {} p = {:.3}</h3>{}",
            escape(&e.sample),
            escape(
                few.iter()
                    .find(|g| g.sample == e.sample)
                    .and_then(|g| g.label.as_deref())
                    .unwrap_or("?")
            ),
            escape(&e.answer),
            e.probability,
            inline_svg(&crate::models::scene::explain::importance_svg(e))
        );
    }
    Ok(Section {
        id: "explained",
        heading: "explained test graphs".into(),
        body,
    })
}

/// Accuracy of every frame `hoi infer` answers on the test sequences, by
/// robot and by seconds since the sequence started.
fn by_robot_section(
    model: &dyn crate::models::windows::WindowModel,
    graphs: Vec<crate::data::Graph>,
    path: &Path,
) -> Result<Section> {
    let labels = model.labels().clone();
    let label_of: BTreeMap<String, Option<usize>> = graphs
        .iter()
        .map(|g| {
            (
                g.sample.clone(),
                g.label.as_deref().and_then(|l| labels.get(l)),
            )
        })
        .collect();
    let first: BTreeMap<String, u64> = graphs.iter().fold(BTreeMap::new(), |mut m, g| {
        m.entry(g.sample.clone()).or_insert(g.frame);
        m
    });
    let mut tracker = model.tracker();
    let mut predictions = Vec::new();
    for g in graphs {
        predictions.extend(tracker.push(g, path)?);
    }
    predictions.extend(tracker.finish(path)?);
    // (right, all) by robot and by second since the sequence's first frame.
    let mut by_robot: BTreeMap<String, (usize, usize)> = BTreeMap::new();
    let mut by_time: BTreeMap<u64, (usize, usize)> = BTreeMap::new();
    for p in &predictions {
        let Some(Some(truth)) = label_of.get(&p.sample) else {
            continue;
        };
        let right = usize::from(crate::report::argmax(&p.probabilities) == *truth);
        let r = by_robot.entry(p.robot.clone()).or_default();
        (r.0, r.1) = (r.0 + right, r.1 + 1);
        let second = ((p.frame - first[&p.sample]) / 30).min(9);
        let t = by_time.entry(second).or_default();
        (t.0, t.1) = (t.0 + right, t.1 + 1);
    }
    let pct =
        |(right, all): (usize, usize)| format!("{:.2} %", 100.0 * right as f64 / all.max(1) as f64);
    Ok(Section {
        id: "by-robot",
        heading: "test sequences: accuracy by robot and by time since the start".into(),
        body: format!(
            "<p>Every frame `hoi infer` answers on the test sequences ({} answers; frames at 30 per second).</p>{}{}",
            predictions.len(),
            table(
                &["robot", "answers", "accuracy"].map(String::from),
                &by_robot
                    .iter()
                    .map(|(r, &v)| vec![escape(r), v.1.to_string(), pct(v)])
                    .collect::<Vec<_>>()
            ),
            table(
                &["seconds since the start", "answers", "accuracy"].map(String::from),
                &by_time
                    .iter()
                    .map(|(&s, &v)| {
                        let span = if s == 9 {
                            "9 or more".to_string()
                        } else {
                            format!("{s}–{}", s + 1)
                        };
                        vec![span, v.1.to_string(), pct(v)]
                    })
                    .collect::<Vec<_>>()
            )
        ),
    })
}

/// Up to `shown` indices of `probabilities`: those below `saturated` in
/// their order, then the least confident of the rest.
fn not_saturated_first(probabilities: &[f64], saturated: f64, shown: usize) -> Vec<usize> {
    let is_saturated = |i: usize| probabilities[i] >= saturated;
    let mut order: Vec<usize> = (0..probabilities.len()).collect();
    order.sort_by(|&a, &b| {
        is_saturated(a).cmp(&is_saturated(b)).then_with(|| {
            if is_saturated(a) {
                probabilities[a].total_cmp(&probabilities[b])
            } else {
                a.cmp(&b)
            }
        })
    });
    order.truncate(shown);
    order
}

#[cfg(test)]
mod tests {
    /// The report explains graphs the model is not certain of: at p ≈ 1
    /// every object's effect on p is nil.
    #[test]
    fn explained_graphs_are_not_saturated_ones_where_there_are_any() {
        let p = [1.0, 0.999_99, 0.62, 1.0, 0.98, 0.995];
        assert_eq!(super::not_saturated_first(&p, 0.99, 3), [2, 4, 5]);
        assert_eq!(
            super::not_saturated_first(&[1.0, 0.999, 0.9999], 0.99, 2),
            [1, 2]
        );
    }
}
