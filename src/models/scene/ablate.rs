//! `hoi ablate --case skeleton`: what the body adds to a scene-graph model
//! (issue 32). One set of `synth homecare --skeleton` scenes (or `--data`),
//! four inputs, one split: objects only; objects + face; objects + skeleton
//! (the COCO-17 keypoints, [`crate::data::keypoints`]); all three. Each is
//! trained with the same config and seed and tested on the same scenes, and
//! the table gives overall accuracy and each confusable pair's
//! ([`crate::synth::skeleton::CONFUSABLE_PAIRS`]), as Markdown and CSV.
//!
//! Scenes are kept only where every input has `data.min_nodes` nodes (a
//! scene of one object has no objects-only graph), so the four runs see the
//! same scenes, and their splits are checked to be the same test scenes.

use std::path::PathBuf;

use anyhow::{Context, Result, bail};

use crate::config::Config;
use crate::config::families::{Answers, names_where};
use crate::data::{self, Graph, LabelPolicy, keypoints};
use crate::files;
use crate::report::plural;
use crate::synth::skeleton::{self, CONFUSABLE_PAIRS, SKELETON_ACTIVITIES};

/// What `hoi ablate --case skeleton` runs with (`cli/ablate.rs`).
#[derive(Debug, Clone)]
pub struct SkeletonOptions {
    /// A config of a scene-graph model (ECC or GATv2).
    pub config: PathBuf,
    /// Use these scenes instead of generating them.
    pub data: Option<PathBuf>,
    /// Where the runs, the data and the tables go.
    pub out: PathBuf,
    /// Generated scenes per scenario (without --data).
    pub per_scenario: usize,
    /// Epochs per run (default: the config's).
    pub epochs: Option<usize>,
    pub quiet: bool,
}

/// The four inputs, each as the nodes it keeps.
const INPUTS: [(&str, bool, bool); 4] = [
    ("objects", false, false),
    ("objects+face", true, false),
    ("objects+skeleton", false, true),
    ("objects+face+skeleton", true, true),
];

/// One row of the table.
#[derive(Debug, Clone)]
pub struct Row {
    pub input: &'static str,
    pub accuracy: f64,
    /// Each confusable pair the data has: its scenes labelled right.
    pub pairs: Vec<(String, f64)>,
    pub graphs: usize,
}

pub fn run(opts: &SkeletonOptions) -> Result<()> {
    let base = Config::load(&opts.config)?;
    if base.model.info().answers != Answers::Graphs {
        bail!(
            "{}: hoi ablate --case skeleton compares inputs of a scene-graph model ({}); the config's model is {:?}",
            opts.config.display(),
            names_where(|f| f.answers == Answers::Graphs).joined(", "),
            base.model
        );
    }
    let graphs = scenes(opts, base.seed)?;
    let anchor = base.data.anchor.as_str();
    let keep = |g: &Graph, face: bool, body: bool| -> Graph {
        let mut g = g.clone();
        g.nodes.retain(|n| {
            if n.object == anchor {
                face
            } else if keypoints::is_keypoint(&n.object) {
                body
            } else {
                true
            }
        });
        g
    };
    // The same scenes in every input.
    let min = base.data.min_nodes;
    let kept: Vec<&Graph> = graphs
        .iter()
        .filter(|g| {
            INPUTS
                .iter()
                .all(|&(_, face, body)| keep(g, face, body).nodes.len() >= min)
        })
        .collect();
    if !opts.quiet && kept.len() < graphs.len() {
        eprintln!(
            "{} of {} kept: the others have fewer than data.min_nodes = {min} nodes without the face and the body",
            plural(kept.len(), "scene"),
            graphs.len()
        );
    }
    let mut rows = Vec::new();
    let mut test_scenes: Option<serde_json::Value> = None;
    for (input, face, body) in INPUTS {
        let dir = opts.out.join(input);
        let file = opts.out.join(format!("{input}.csv"));
        let variant: Vec<Graph> = kept.iter().map(|g| keep(g, face, body)).collect();
        let mut bytes = Vec::new();
        data::write_canonical(&mut bytes, &variant)?;
        files::write_data(&file, &bytes)?;
        let mut c = base.clone();
        c.data.path = Some(file);
        c.data.test_path = None;
        if let Some(e) = opts.epochs {
            c.train.epochs = e;
        }
        crate::train::train_config(c, &dir, true, crate::models::DISPATCH)
            .with_context(|| format!("ablation run {input}"))?;
        let read = |name: &str| -> Result<serde_json::Value> {
            let path = dir.join(name);
            let bytes =
                std::fs::read(&path).with_context(|| format!("cannot read {}", path.display()))?;
            Ok(serde_json::from_slice(&bytes)?)
        };
        // One split for all four: a row that tested on other scenes would
        // not compare.
        let test = read("split.json")?["test"].clone();
        match &test_scenes {
            None => test_scenes = Some(test),
            Some(first) if *first != test => bail!(
                "ablation run {input} tested on other scenes than {}: the inputs would not compare",
                INPUTS[0].0
            ),
            Some(_) => {}
        }
        let row = row(input, &read("test/report.json")?)?;
        if !opts.quiet {
            eprintln!(
                "{input:<22} test accuracy {:>6.2} % on {}",
                100.0 * row.accuracy,
                plural(row.graphs, "graph")
            );
        }
        rows.push(row);
    }
    let (md, csv) = (markdown(&rows), csv(&rows));
    files::write_atomic(&opts.out.join("skeleton.md"), md.as_bytes())?;
    files::write_atomic(&opts.out.join("skeleton.csv"), csv.as_bytes())?;
    print!("{md}");
    if !opts.quiet {
        eprintln!(
            "\nwrote {} and {}",
            opts.out.join("skeleton.md").display(),
            opts.out.join("skeleton.csv").display()
        );
    }
    Ok(())
}

/// The scenes: `--data`, or `synth homecare --skeleton` of every activity
/// it knows, with the config's seed (written beside the runs).
fn scenes(opts: &SkeletonOptions, seed: u64) -> Result<Vec<Graph>> {
    if let Some(path) = &opts.data {
        return Ok(data::load(path, LabelPolicy::Required, None, data::Limits::default())?.graphs);
    }
    let graphs = skeleton::homecare_skeleton(&SKELETON_ACTIVITIES, opts.per_scenario, seed)?;
    let file = opts.out.join("scenes.csv");
    let mut bytes = Vec::new();
    data::write_canonical(&mut bytes, &graphs)?;
    files::write_data(&file, &bytes)?;
    if !opts.quiet {
        eprintln!(
            "generated {} with a body each in {}",
            plural(graphs.len(), "scene"),
            file.display()
        );
    }
    Ok(graphs)
}

/// A run's test report as a row: overall accuracy, and each confusable pair
/// the labels hold as the share of its scenes labelled right (the diagonal of
/// its rows of the confusion matrix, which has true labels as rows).
fn row(input: &'static str, report: &serde_json::Value) -> Result<Row> {
    let labels: Vec<String> = report["labels"]
        .as_array()
        .context("test report: no labels")?
        .iter()
        .filter_map(|l| l.as_str().map(str::to_string))
        .collect();
    let confusion: Vec<Vec<u64>> = serde_json::from_value(report["confusion"].clone())
        .context("test report: no confusion matrix")?;
    let at = |name: &str| labels.iter().position(|l| l == name);
    let mut pairs = Vec::new();
    for (a, b) in CONFUSABLE_PAIRS {
        let (Some(i), Some(j)) = (at(a), at(b)) else {
            continue;
        };
        let right = confusion[i][i] + confusion[j][j];
        let all: u64 = confusion[i].iter().chain(&confusion[j]).sum();
        if all > 0 {
            pairs.push((format!("{a} / {b}"), right as f64 / all as f64));
        }
    }
    Ok(Row {
        input,
        accuracy: report["accuracy"].as_f64().unwrap_or(f64::NAN),
        pairs,
        graphs: report["graphs"].as_u64().unwrap_or(0) as usize,
    })
}

pub fn markdown(rows: &[Row]) -> String {
    let pairs: Vec<&str> = rows
        .first()
        .map(|r| r.pairs.iter().map(|(p, _)| p.as_str()).collect())
        .unwrap_or_default();
    let mut s = format!(
        "Test accuracy (%) by input, one split ({} test scenes)\n\n| input | overall |",
        rows.first().map_or(0, |r| r.graphs)
    );
    for p in &pairs {
        s.push_str(&format!(" {p} |"));
    }
    s.push_str("\n|---|---:|");
    s.push_str(&"---:|".repeat(pairs.len()));
    s.push('\n');
    for r in rows {
        s.push_str(&format!("| {} | {:.2} |", r.input, 100.0 * r.accuracy));
        for (_, a) in &r.pairs {
            s.push_str(&format!(" {:.2} |", 100.0 * a));
        }
        s.push('\n');
    }
    s
}

fn csv(rows: &[Row]) -> String {
    let mut s = String::from("input,pair,accuracy,test_graphs\n");
    for r in rows {
        s.push_str(&format!(
            "{},overall,{:.4},{}\n",
            r.input, r.accuracy, r.graphs
        ));
        for (p, a) in &r.pairs {
            s.push_str(&format!("{},{p},{a:.4},{}\n", r.input, r.graphs));
        }
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_pair_counts_its_rows_of_the_confusion_matrix() {
        let report = serde_json::json!({
            "graphs": 10,
            "accuracy": 0.7,
            "labels": ["arranging_books", "reading", "working"],
            "confusion": [[3, 1, 0], [1, 2, 0], [1, 0, 2]],
        });
        let r = row("objects", &report).unwrap();
        assert_eq!(r.pairs.len(), 1, "only the books pair is in the labels");
        assert_eq!(r.pairs[0].0, "reading / arranging_books");
        assert!((r.pairs[0].1 - 5.0 / 7.0).abs() < 1e-12);
        let md = markdown(&[r]);
        assert!(md.contains("| objects | 70.00 | 71.43 |"), "{md}");
    }
}
