//! Prediction in batches, and the classification report: accuracy, per-class
//! precision / recall / F1 and the confusion matrix (table, CSV, JSON, SVG).

use std::path::Path;

use anyhow::Result;
use burn::tensor::Device;
use burn::tensor::activation::softmax;
use serde::Serialize;

use crate::graph::{EncodedGraph, Vocabulary};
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
    let mut out = vec![Vec::new(); graphs.len()];
    for (c, chunk) in graphs.chunks(batch_size.max(1)).enumerate() {
        let refs: Vec<&EncodedGraph> = chunk.iter().collect();
        let (logits, order) = net.forward_by_size(&refs, edge_distance, device);
        for (i, row) in order.into_iter().zip(probability_rows(logits)) {
            out[c * batch_size.max(1) + i] = row;
        }
    }
    out
}

/// Softmax of logits [B, C], one row of probabilities per example.
pub fn probability_rows(logits: burn::tensor::Tensor<2>) -> Vec<Vec<f32>> {
    let probs = softmax(logits, 1);
    let c = probs.dims()[1];
    let flat = probs
        .into_data()
        .try_to_vec::<f32>()
        .expect("f32 probabilities");
    flat.chunks(c).map(<[f32]>::to_vec).collect()
}

pub fn argmax(p: &[f32]) -> usize {
    p.iter()
        .enumerate()
        .fold((0, f32::NEG_INFINITY), |best, (i, &v)| {
            if v > best.1 { (i, v) } else { best }
        })
        .0
}

/// Scales probabilities by a softmax temperature: p^(1/T), renormalised, which is
/// softmax(logits / T).
pub fn apply_temperature(p: &mut [f32], temperature: f64) {
    if (temperature - 1.0).abs() < 1e-12 {
        return;
    }
    let logs: Vec<f64> = p
        .iter()
        .map(|&v| f64::from(v.max(1e-30)).ln() / temperature)
        .collect();
    let m = logs.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let z: f64 = logs.iter().map(|l| (l - m).exp()).sum();
    for (v, l) in p.iter_mut().zip(&logs) {
        *v = ((l - m).exp() / z) as f32;
    }
}

fn nll(probs: &[Vec<f32>], truth: &[usize], temperature: f64) -> f64 {
    probs
        .iter()
        .zip(truth)
        .map(|(p, &t)| {
            let mut q = p.clone();
            apply_temperature(&mut q, temperature);
            -f64::from(q[t].max(1e-12)).ln()
        })
        .sum::<f64>()
        / truth.len().max(1) as f64
}

/// The temperature that minimises the negative log-likelihood of `truth`
/// (temperature scaling, Guo et al. 2017): golden-section search on ln T in [−3, 3].
pub fn fit_temperature(probs: &[Vec<f32>], truth: &[usize]) -> f64 {
    let f = |x: f64| nll(probs, truth, x.exp());
    let g = (5f64.sqrt() - 1.0) / 2.0;
    let (mut a, mut b) = (-3.0f64, 3.0f64);
    let (mut c, mut d) = (b - g * (b - a), a + g * (b - a));
    let (mut fc, mut fd) = (f(c), f(d));
    for _ in 0..60 {
        if fc < fd {
            (b, d, fd) = (d, c, fc);
            c = b - g * (b - a);
            fc = f(c);
        } else {
            (a, c, fc) = (c, d, fd);
            d = a + g * (b - a);
            fd = f(d);
        }
    }
    ((a + b) / 2.0).exp()
}

/// Accuracy on the graphs answered, and the share answered, when graphs whose
/// top probability is below `threshold` are answered `unknown`.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct CoveragePoint {
    pub threshold: f64,
    pub coverage: f64,
    pub accuracy: f64,
}

pub const COVERAGE_THRESHOLDS: [f64; 10] = [0.0, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 0.95, 0.99, 0.999];

pub fn coverage(probs: &[Vec<f32>], truth: &[usize]) -> Vec<CoveragePoint> {
    COVERAGE_THRESHOLDS
        .iter()
        .map(|&threshold| {
            let answered: Vec<(usize, usize)> = probs
                .iter()
                .zip(truth)
                .filter(|(p, _)| f64::from(p[argmax(p)]) >= threshold)
                .map(|(p, &t)| (argmax(p), t))
                .collect();
            let hits = answered.iter().filter(|(a, t)| a == t).count();
            CoveragePoint {
                threshold,
                coverage: answered.len() as f64 / truth.len().max(1) as f64,
                accuracy: if answered.is_empty() {
                    1.0
                } else {
                    hits as f64 / answered.len() as f64
                },
            }
        })
        .collect()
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
    /// The accuracy / coverage trade-off of answering `unknown` below a threshold.
    pub coverage: Vec<CoveragePoint>,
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
            coverage: Vec::new(),
        }
    }

    /// The report of `probs` against `truth`, with the coverage trade-off.
    pub fn from_probabilities(labels: &Vocabulary, truth: &[usize], probs: &[Vec<f32>]) -> Self {
        let predicted: Vec<usize> = probs.iter().map(|p| argmax(p)).collect();
        let mut r = Self::new(labels, truth, &predicted);
        r.coverage = coverage(probs, truth);
        r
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
        if !self.coverage.is_empty() {
            s += "\nanswering `unknown` below a confidence threshold\nthreshold  coverage  accuracy\n";
            for c in &self.coverage {
                s += &format!(
                    "{:>9}  {:>7.2}%  {:>7.2}%\n",
                    c.threshold,
                    100.0 * c.coverage,
                    100.0 * c.accuracy
                );
            }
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
        crate::fsutil::write_atomic(&dir.join("confusion.svg"), svg.as_bytes())?;
        if self.coverage.is_empty() {
            return Ok(());
        }
        let mut w = csv::Writer::from_writer(Vec::new());
        w.write_record(["threshold", "coverage", "accuracy"])?;
        for c in &self.coverage {
            w.write_record([
                c.threshold.to_string(),
                format!("{:.6}", c.coverage),
                format!("{:.6}", c.accuracy),
            ])?;
        }
        crate::fsutil::write_atomic(&dir.join("coverage.csv"), &w.into_inner()?)?;
        let points = self
            .coverage
            .iter()
            .map(|c| (100.0 * c.coverage, 100.0 * c.accuracy))
            .collect();
        let svg = crate::plot::line_chart_svg(
            "accuracy of the answered graphs vs coverage (thresholds 0 … 0.999)",
            "accuracy %",
            "coverage %",
            &[crate::plot::Series {
                name: "answered",
                color: "#2ca02c",
                points,
            }],
        );
        crate::fsutil::write_atomic(&dir.join("coverage.svg"), svg.as_bytes())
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
    fn temperature_scaling_recovers_the_temperature() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        let softmax = |l: &[f64], t: f64| -> Vec<f32> {
            let z: f64 = l.iter().map(|v| (v / t).exp()).sum();
            l.iter().map(|v| ((v / t).exp() / z) as f32).collect()
        };
        let (mut probs, mut truth) = (Vec::new(), Vec::new());
        for _ in 0..4000 {
            let l: Vec<f64> = (0..3).map(|_| rng.random_range(-4.0..4.0)).collect();
            // Labels drawn as if the true temperature were 2: the model is overconfident.
            let p = softmax(&l, 2.0);
            let u: f32 = rng.random();
            truth.push(if u < p[0] {
                0
            } else if u < p[0] + p[1] {
                1
            } else {
                2
            });
            probs.push(softmax(&l, 1.0));
        }
        let t = fit_temperature(&probs, &truth);
        assert!((t - 2.0).abs() < 0.25, "fitted {t}");
        let mut p = probs[0].clone();
        apply_temperature(&mut p, t);
        assert!((p.iter().sum::<f32>() - 1.0).abs() < 1e-5);
    }

    #[test]
    fn coverage_falls_as_the_threshold_rises() {
        let probs = vec![
            vec![0.9, 0.1],
            vec![0.55, 0.45],
            vec![0.3, 0.7],
            vec![0.97, 0.03],
        ];
        let truth = [0, 1, 1, 1];
        let c = coverage(&probs, &truth);
        assert_eq!((c[0].coverage, c[0].accuracy), (1.0, 0.5));
        assert!(c.windows(2).all(|w| w[1].coverage <= w[0].coverage));
        let at = |t: f64| c.iter().find(|p| p.threshold == t).unwrap();
        // Above 0.6 only the 0.9, 0.7 and 0.97 answers remain: two right of three.
        assert_eq!(at(0.6).coverage, 0.75);
        assert!((at(0.6).accuracy - 2.0 / 3.0).abs() < 1e-12);
    }

    #[test]
    fn wide_labels_align() {
        assert_eq!(display_width("読書"), 4);
        assert_eq!(pad("読書", 6), "読書  ");
    }
}
