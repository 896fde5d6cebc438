//! One self-contained HTML page to look at (`hoi report`, `hoi eval --html`):
//! no network, no external script or style; the charts are the same inline
//! SVG as the run's files. A few lines of inline script build the table of
//! contents from the sections, so a browser test can tell that the page ran.
//!
//! A run's page: its config and data, the training curves (loss, accuracy,
//! learning rate), the test report (confusion matrix as counts and per row,
//! per-class precision / recall / F1, the coverage curve), and the model's
//! own section, which the caller gives ([`crate::models::report`]: a few
//! explained graphs for ECC and GAT, accuracy by robot and by time since a
//! sequence started for GCN-GRU), so that the report names no model.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::Path;

use anyhow::{Context, Result};

use super::Report;
use super::plot::{Series, confusion_table_html, escape, line_chart_svg};
use crate::config::Config;
use crate::data::LabelPolicy;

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
pub fn table(header: &[String], rows: &[Vec<String>]) -> String {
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
pub fn inline_svg(svg: &str) -> String {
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

/// The page of a run directory (`hoi report`); `model_section` gives what
/// the run's model says of its test split (the model family's part, from the
/// layer above: [`crate::models::report`]), after the sections this module
/// builds from the run's files.
pub fn run_page(
    run: &Path,
    model_section: impl FnOnce(&Config) -> Result<Option<Section>>,
) -> Result<String> {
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
    if let Some(s) = model_section(&config)? {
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
}
