//! Prediction in batches, and the classification report: accuracy, per-class
//! precision / recall / F1 and the confusion matrix (table, CSV, JSON, SVG).

use std::path::Path;

use anyhow::Result;
use burn::tensor::Device;
use burn::tensor::activation::softmax;
use serde::Serialize;

use crate::graph::{Batch, EncodedGraph, Vocabulary};
use crate::model::EccNet;

/// Graphs per forward pass at evaluation time (no gradients, so memory is small).
pub const EVAL_BATCH: usize = 2048;

/// Class probabilities for each graph, in order.
pub fn predict(
    net: &EccNet,
    graphs: &[EncodedGraph],
    edge_distance: bool,
    device: &Device,
) -> Vec<Vec<f32>> {
    predict_batched(net, graphs, edge_distance, device, EVAL_BATCH)
}

/// [`predict`] with a chosen number of graphs per forward pass.
pub fn predict_batched(
    net: &EccNet,
    graphs: &[EncodedGraph],
    edge_distance: bool,
    device: &Device,
    batch_size: usize,
) -> Vec<Vec<f32>> {
    let mut out = Vec::with_capacity(graphs.len());
    for chunk in graphs.chunks(batch_size.max(1)) {
        let refs: Vec<&EncodedGraph> = chunk.iter().collect();
        let batch = Batch::new(&refs, edge_distance, device);
        let probs = softmax(net.forward(&batch), 1);
        let c = probs.dims()[1];
        let flat = probs
            .into_data()
            .try_to_vec::<f32>()
            .expect("f32 probabilities");
        out.extend(flat.chunks(c).map(<[f32]>::to_vec));
    }
    out
}

pub fn argmax(p: &[f32]) -> usize {
    p.iter()
        .enumerate()
        .fold((0, f32::NEG_INFINITY), |best, (i, &v)| {
            if v > best.1 { (i, v) } else { best }
        })
        .0
}

#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct ClassScores {
    pub precision: f64,
    pub recall: f64,
    pub f1: f64,
    pub support: usize,
}

#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct Report {
    pub graphs: usize,
    pub accuracy: f64,
    pub labels: Vec<String>,
    pub per_class: std::collections::BTreeMap<String, ClassScores>,
    /// `confusion[true][predicted]`, rows and columns in `labels` order.
    pub confusion: Vec<Vec<usize>>,
}

impl Report {
    pub fn new(labels: &Vocabulary, truth: &[usize], predicted: &[usize]) -> Self {
        let c = labels.len();
        let mut confusion = vec![vec![0usize; c]; c];
        for (&t, &p) in truth.iter().zip(predicted) {
            confusion[t][p] += 1;
        }
        let correct: usize = (0..c).map(|i| confusion[i][i]).sum();
        let ratio = |a: usize, b: usize| if b == 0 { 0.0 } else { a as f64 / b as f64 };
        let per_class = (0..c)
            .map(|i| {
                let tp = confusion[i][i];
                let support: usize = confusion[i].iter().sum();
                let predicted: usize = confusion.iter().map(|row| row[i]).sum();
                let precision = ratio(tp, predicted);
                let recall = ratio(tp, support);
                let f1 = if precision + recall == 0.0 {
                    0.0
                } else {
                    2.0 * precision * recall / (precision + recall)
                };
                (
                    labels.name(i).to_string(),
                    ClassScores {
                        precision,
                        recall,
                        f1,
                        support,
                    },
                )
            })
            .collect();
        Self {
            graphs: truth.len(),
            accuracy: ratio(correct, truth.len()),
            labels: labels.names().to_vec(),
            per_class,
            confusion,
        }
    }

    /// A human-readable summary for the terminal.
    pub fn table(&self) -> String {
        let w = self
            .labels
            .iter()
            .map(|l| display_width(l))
            .max()
            .unwrap_or(5)
            .max(9);
        let mut s = format!(
            "accuracy {:.2} % on {} graphs\n\n",
            100.0 * self.accuracy,
            self.graphs
        );
        s += &format!("{}  precision  recall     f1  support\n", pad("class", w));
        for l in &self.labels {
            let c = &self.per_class[l];
            s += &format!(
                "{}  {:9.3}  {:6.3}  {:5.3}  {:7}\n",
                pad(l, w),
                c.precision,
                c.recall,
                c.f1,
                c.support
            );
        }
        s += &format!(
            "\nconfusion (rows: true, columns: predicted)\n{}",
            pad("", w)
        );
        for l in &self.labels {
            s += &format!("  {}", pad_left(l, w));
        }
        s += "\n";
        for (i, l) in self.labels.iter().enumerate() {
            s += &pad(l, w);
            for v in &self.confusion[i] {
                s += &format!("  {:>w$}", v, w = w);
            }
            s += "\n";
        }
        s
    }

    pub fn confusion_csv(&self) -> Result<Vec<u8>> {
        let mut w = csv::Writer::from_writer(Vec::new());
        let mut header = vec!["true\\predicted".to_string()];
        header.extend(self.labels.iter().cloned());
        w.write_record(&header)?;
        for (i, l) in self.labels.iter().enumerate() {
            let mut row = vec![l.clone()];
            row.extend(self.confusion[i].iter().map(|v| v.to_string()));
            w.write_record(&row)?;
        }
        Ok(w.into_inner()?)
    }

    /// Writes `confusion.csv`, `report.json` and `confusion.svg` into `dir`.
    pub fn write(&self, dir: &Path, title: &str) -> Result<()> {
        crate::fsutil::write_atomic(&dir.join("confusion.csv"), &self.confusion_csv()?)?;
        crate::fsutil::write_atomic(
            &dir.join("report.json"),
            serde_json::to_string_pretty(self)?.as_bytes(),
        )?;
        let svg = crate::plot::confusion_svg(&self.labels, &self.confusion, title);
        crate::fsutil::write_atomic(&dir.join("confusion.svg"), svg.as_bytes())
    }
}

/// Terminal columns a string takes: East Asian wide characters take two.
fn display_width(s: &str) -> usize {
    s.chars().map(|c| if is_wide(c) { 2 } else { 1 }).sum()
}

fn is_wide(c: char) -> bool {
    matches!(c as u32, 0x1100..=0x115F | 0x2E80..=0xA4CF | 0xAC00..=0xD7A3 | 0xF900..=0xFAFF | 0xFE30..=0xFE4F | 0xFF00..=0xFF60 | 0xFFE0..=0xFFE6 | 0x20000..=0x3FFFD)
}

fn pad(s: &str, w: usize) -> String {
    format!("{s}{}", " ".repeat(w.saturating_sub(display_width(s))))
}

/// Right-aligned, so that column headings sit over right-aligned counts.
fn pad_left(s: &str, w: usize) -> String {
    format!("{}{s}", " ".repeat(w.saturating_sub(display_width(s))))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn report_counts_and_scores() {
        let labels = Vocabulary::from_names(["a", "b"]);
        let r = Report::new(&labels, &[0, 0, 1, 1, 1], &[0, 1, 1, 1, 0]);
        assert_eq!(r.confusion, vec![vec![1, 1], vec![1, 2]]);
        assert!((r.accuracy - 0.6).abs() < 1e-12);
        let b = &r.per_class["b"];
        assert!((b.precision - 2.0 / 3.0).abs() < 1e-12);
        assert!((b.recall - 2.0 / 3.0).abs() < 1e-12);
        assert_eq!(b.support, 3);
    }

    #[test]
    fn wide_labels_align() {
        assert_eq!(display_width("読書"), 4);
        assert_eq!(pad("読書", 6), "読書  ");
    }
}
