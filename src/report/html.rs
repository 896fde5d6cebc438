//! One self-contained HTML page to look at (`hoi report`, `hoi eval --html`):
//! no network, no external script or style; the charts are the same inline
//! SVG as the run's files. A few lines of inline script build the table of
//! contents from the sections, so a browser test can tell that the page ran.
//!
//! A run's page: its config and data, the training curves (loss, accuracy,
//! learning rate), the test report (confusion matrix as counts and per row,
//! per-class precision / recall / F1, the coverage curve), a few explained
//! graphs (ECC) or accuracy by robot and by time since a sequence started
//! (GCN-GRU).

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::Path;

use anyhow::{Context, Result};

use super::Report;
use super::plot::{Series, confusion_table_html, escape, line_chart_svg};
use crate::config::{Backend, Config};
use crate::data::LabelPolicy;
use crate::models::{self, Trained};

/// One part of the page.
pub struct Section {
    pub id: &'static str,
    pub heading: String,
    pub body: String,
}

/// The page: a title and its sections, in order.
pub fn page(title: &str, sections: &[Section]) -> String {
    let mut s = format!(
        "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\"><title>{}</title>\n<style>{STYLE}</style></head>\n<body><h1>{}</h1>\n<nav id=\"contents\"></nav>\n",
        escape(title),
        escape(title)
    );
    for sec in sections {
        let _ = writeln!(
            s,
            "<section id=\"{}\"><h2>{}</h2>\n{}\n</section>",
            sec.id,
            code_spans(&escape(&sec.heading)),
            sec.body
        );
    }
    s += "<script>\n";
    s += SCRIPT;
    s += "</script>\n</body></html>\n";
    s
}

const STYLE: &str = "body{font-family:'Noto Sans','Noto Sans CJK JP',sans-serif;margin:2em;max-width:72em;color:#222}\
table{border-collapse:collapse;margin:.5em 0}td,th{border:1px solid #bbb;padding:.2em .6em;text-align:right}\
th:first-child,td:first-child{text-align:left}pre{background:#f6f6f6;padding:1em;overflow:auto}\
nav a{margin-right:1em}section{margin-top:2em}svg{max-width:100%;height:auto}";

/// Builds the table of contents from the sections and records how many there
/// are (`data-sections`): what a browser test reads back.
const SCRIPT: &str = "const nav = document.getElementById('contents');\n\
for (const s of document.querySelectorAll('section')) {\n\
  const a = document.createElement('a');\n\
  a.href = '#' + s.id;\n\
  a.textContent = s.querySelector('h2').textContent;\n\
  nav.appendChild(a);\n\
}\n\
document.body.dataset.sections = document.querySelectorAll('section').length;\n";

/// A table: a header row and body rows, cells already escaped.
fn table(header: &[String], rows: &[Vec<String>]) -> String {
    let mut s = String::from("<table><tr>");
    for h in header {
        let _ = write!(s, "<th>{h}</th>");
    }
    s += "</tr>";
    for r in rows {
        s += "<tr>";
        for c in r {
            let _ = write!(s, "<td>{c}</td>");
        }
        s += "</tr>";
    }
    s + "</table>"
}

/// An SVG file's text without its XML prologue, to inline it.
fn inline_svg(svg: &str) -> String {
    svg.find("<svg")
        .map_or_else(String::new, |i| svg[i..].to_string())
}

/// The sections of a classification report: the confusion matrix as counts and
/// row-normalised, per-class scores and the coverage curve.
pub fn report_sections(report: &Report, what: &str) -> Vec<Section> {
    let mut out = confusion_and_scores(report, what);
    out.extend(coverage_section(report));
    out
}

/// The confusion matrix (counts, and the share of each true class) and the
/// per-class scores.
fn confusion_and_scores(report: &Report, what: &str) -> Vec<Section> {
    let (labels, confusion) = (&report.labels, &report.confusion);
    let scores: Vec<Vec<String>> = report
        .labels
        .iter()
        .map(|l| {
            let c = &report.per_class[l];
            vec![
                escape(l),
                format!("{:.3}", c.precision),
                format!("{:.3}", c.recall),
                format!("{:.3}", c.f1),
                c.support.to_string(),
            ]
        })
        .collect();
    vec![
        Section {
            id: "confusion",
            heading: format!(
                "{what}: accuracy {:.2} % on {}",
                100.0 * report.accuracy,
                report.examples()
            ),
            body: format!(
                "<h3>counts (rows: true, columns: predicted)</h3>{}<h3>share of each true class</h3>{}",
                confusion_table_html(labels, confusion, false),
                confusion_table_html(labels, confusion, true)
            ),
        },
        Section {
            id: "per-class",
            heading: format!("per class (macro-F1 {:.3})", report.macro_f1()),
            body: table(
                &["class", "precision", "recall", "F1", "support"].map(String::from),
                &scores,
            ),
        },
    ]
}

/// The coverage curve and its table, where the report has one.
fn coverage_section(report: &Report) -> Option<Section> {
    if report.coverage.is_empty() {
        return None;
    }
    let points: Vec<(f64, f64)> = report
        .coverage
        .iter()
        .filter_map(|c| Some((100.0 * c.coverage, 100.0 * c.accuracy?)))
        .collect();
    let rows: Vec<Vec<String>> = report
        .coverage
        .iter()
        .map(|c| {
            vec![
                c.threshold.to_string(),
                format!("{:.2} %", 100.0 * c.coverage),
                c.accuracy
                    .map_or("–".into(), |a| format!("{:.2} %", 100.0 * a)),
            ]
        })
        .collect();
    Some(Section {
        id: "coverage",
        heading: "answering `unknown` below a confidence threshold".into(),
        body: line_chart_svg(
            "accuracy of the answered graphs vs coverage",
            "accuracy %",
            "coverage %",
            &[Series {
                name: "answered",
                color: "#2ca02c",
                points,
            }],
        ) + &table(
            &["threshold", "coverage", "accuracy"].map(String::from),
            &rows,
        ),
    })
}

/// The page of a run directory (`hoi report`).
pub fn run_page(run: &Path, backend: Backend) -> Result<String> {
    let config_text = std::fs::read_to_string(run.join("config.toml"))
        .with_context(|| format!("{}: not a run directory (no config.toml)", run.display()))?;
    let config = Config::parse(&config_text)?;
    let mut sections = vec![Section {
        id: "config",
        heading: "config".into(),
        body: format!(
            "<details><summary>config.toml (the resolved config the run trained with)</summary><pre>{}</pre></details>",
            escape(&config_text)
        ),
    }];
    sections.push(data_section(run, &config)?);
    sections.extend(curves(run)?);
    let report_file = run.join("test/report.json");
    if let Ok(text) = std::fs::read_to_string(&report_file) {
        let report: Report = serde_json::from_str(&text)
            .with_context(|| format!("{}: unreadable", report_file.display()))?;
        sections.extend(report_sections(&report, "test split"));
    }
    if let Some(s) = model_section(run, &config, backend)? {
        sections.push(s);
    }
    let name = run
        .file_name()
        .map_or(String::new(), |n| n.to_string_lossy().into_owned());
    Ok(page(&format!("hoi run {name}"), &sections))
}

/// The split (from `split.json`) and, where the data file is still there,
/// graphs per label and nodes per graph.
fn data_section(run: &Path, config: &Config) -> Result<Section> {
    let mut body = String::new();
    if let Ok(text) = std::fs::read_to_string(run.join("split.json")) {
        let split: serde_json::Value = serde_json::from_str(&text)?;
        let count = |k: &str| split[k].as_array().map_or(0, Vec::len);
        let _ = write!(
            body,
            "<p>split: {} — {} train / {} val / {} test samples</p>",
            escape(split["rule"].as_str().unwrap_or("?")),
            count("train"),
            count("val"),
            count("test")
        );
    }
    match config.data.path.as_deref().filter(|p| p.exists()) {
        Some(path) => {
            let data = config.load_data(path, LabelPolicy::Optional)?;
            let mut per_label: BTreeMap<String, usize> = BTreeMap::new();
            for g in &data.graphs {
                *per_label
                    .entry(g.label.clone().unwrap_or_else(|| "(none)".into()))
                    .or_default() += 1;
            }
            let nodes: Vec<usize> = data.graphs.iter().map(|g| g.nodes.len()).collect();
            let mean = nodes.iter().sum::<usize>() as f64 / nodes.len().max(1) as f64;
            let _ = write!(
                body,
                "<p>{}: {} graphs, {:.2} nodes per graph (min {}, max {})</p>{}",
                escape(&path.display().to_string()),
                data.graphs.len(),
                mean,
                nodes.iter().min().unwrap_or(&0),
                nodes.iter().max().unwrap_or(&0),
                table(
                    &["label", "graphs"].map(String::from),
                    &per_label
                        .iter()
                        .map(|(l, n)| vec![escape(l), n.to_string()])
                        .collect::<Vec<_>>()
                )
            );
        }
        None => body += "<p>the training data file is not there any more: no data summary</p>",
    }
    Ok(Section {
        id: "data",
        heading: "data".into(),
        body,
    })
}

/// Loss, accuracy and learning rate over epochs, from `metrics.csv`.
fn curves(run: &Path) -> Result<Vec<Section>> {
    let Ok(mut r) = csv::Reader::from_path(run.join("metrics.csv")) else {
        return Ok(Vec::new());
    };
    let header: Vec<String> = r.headers()?.iter().map(String::from).collect();
    let col = |name: &str| header.iter().position(|h| h == name);
    let rows: Vec<csv::StringRecord> = r.records().collect::<Result<_, _>>()?;
    let series = |name: &str| -> Vec<(f64, f64)> {
        let Some(c) = col(name) else {
            return Vec::new();
        };
        rows.iter()
            .filter_map(|row| Some((row.get(0)?.parse().ok()?, row.get(c)?.parse().ok()?)))
            .collect()
    };
    let chart = |title: &str, y: &str, names: &[(&'static str, &'static str)]| {
        let s: Vec<Series> = names
            .iter()
            .map(|(n, color)| Series {
                name: n,
                color,
                points: series(n),
            })
            .filter(|s| !s.points.is_empty())
            .collect();
        line_chart_svg(title, y, "epoch", &s)
    };
    Ok(vec![Section {
        id: "curves",
        heading: format!("training curves ({} epochs)", rows.len()),
        body: chart(
            "loss",
            "cross-entropy",
            &[("train_loss", "#1f77b4"), ("val_loss", "#ff7f0e")],
        ) + &chart(
            "accuracy",
            "accuracy",
            &[
                ("train_acc", "#1f77b4"),
                ("val_acc", "#ff7f0e"),
                ("val_macro_f1", "#2ca02c"),
            ],
        ) + &chart("learning rate", "rate", &[("learning_rate", "#9467bd")]),
    }])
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

/// `text` with each pair of backticks turned into a `<code>` element (the
/// headings are written as Markdown would write them); an unpaired backtick
/// stays as it is.
fn code_spans(text: &str) -> String {
    let parts: Vec<&str> = text.split('`').collect();
    if parts.len().is_multiple_of(2) {
        return text.to_string();
    }
    parts
        .iter()
        .enumerate()
        .map(|(i, p)| {
            if i % 2 == 1 {
                format!("<code>{p}</code>")
            } else {
                p.to_string()
            }
        })
        .collect()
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
        Trained::Windows(model) => by_robot_section(&model, graphs, path)?,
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
    model: &crate::models::gcn_gru::predict::GcnGruModel,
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
    let mut tracker = crate::models::gcn_gru::predict::Tracker::new(model);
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
        let right = usize::from(super::argmax(&p.probabilities) == *truth);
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

#[cfg(test)]
mod tests {
    #[test]
    fn backticks_in_a_heading_become_code() {
        assert_eq!(
            super::code_spans("answering `unknown` below a threshold"),
            "answering <code>unknown</code> below a threshold"
        );
        assert_eq!(super::code_spans("one ` alone"), "one ` alone");
    }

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
