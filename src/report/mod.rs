//! What hoi reports about a model's answers: the classification report
//! (accuracy, per-class precision / recall / F1, the confusion matrix as table,
//! CSV, JSON and SVG), calibration ([`calibration`]) and the SVG charts
//! ([`plot`]). Works on probabilities and labels only: no model, no tensors.

use std::path::Path;

use anyhow::Result;
use serde::Serialize;

use crate::data::Vocabulary;

pub mod calibration;
pub mod html;
pub mod plot;

pub use calibration::{
    COVERAGE_THRESHOLDS, CoveragePoint, coverage, fit_temperature, log_odds, log_probability,
    softmax,
};

/// `1 robot`, `3 robots`: counts in messages read as English.
pub fn plural(n: usize, noun: &str) -> String {
    if n == 1 {
        format!("1 {noun}")
    } else {
        format!("{n} {noun}s")
    }
}

/// `an ecc`, `a gat`: a word with its article, for messages.
pub fn with_article(word: &str) -> String {
    let vowel = word.starts_with(['a', 'e', 'i', 'o', 'u']);
    format!("{} {word}", if vowel { "an" } else { "a" })
}

/// The class answered for probabilities `p`: the top one, or `None` (the
/// answer `unknown`) when its probability is below `threshold`
/// (`confidence.threshold`, 0 = always the top class). The one rule of
/// `hoi infer`, `hoi robot`, `hoi explain` and the coverage of `hoi eval`.
pub fn answered(p: &[f32], threshold: f64) -> Option<usize> {
    let best = argmax(p);
    (f64::from(p[best]) >= threshold).then_some(best)
}

/// The answer's label for probabilities `p` (see [`answered`]).
pub fn answer<'a>(labels: &'a [String], p: &[f32], threshold: f64) -> &'a str {
    answered(p, threshold).map_or("unknown", |best| &labels[best])
}

/// The index of the largest probability (the first, on a tie).
pub fn argmax(p: &[f32]) -> usize {
    p.iter()
        .enumerate()
        .fold((0, f32::NEG_INFINITY), |best, (i, &v)| {
            if v > best.1 { (i, v) } else { best }
        })
        .0
}

#[derive(Debug, Clone, Serialize, serde::Deserialize, PartialEq)]
pub struct ClassScores {
    pub precision: f64,
    pub recall: f64,
    pub f1: f64,
    pub support: usize,
}

#[derive(Debug, Clone, Serialize, serde::Deserialize, PartialEq)]
pub struct Report {
    pub graphs: usize,
    pub accuracy: f64,
    pub labels: Vec<String>,
    pub per_class: std::collections::BTreeMap<String, ClassScores>,
    /// `confusion[true][predicted]`, rows and columns in `labels` order.
    pub confusion: Vec<Vec<usize>>,
    /// The accuracy / coverage trade-off of answering `unknown` below a threshold.
    pub coverage: Vec<CoveragePoint>,
    /// The model's own `confidence.threshold` (0 = none): one of the coverage
    /// rows, so that the report shows what `hoi infer` would answer.
    #[serde(default)]
    pub threshold: f64,
    /// What one example is: `graph` (ecc) or `window` (gcn-gru, a robot's
    /// view at a frame with its history).
    #[serde(default = "graph_word")]
    pub unit: String,
}

fn graph_word() -> String {
    "graph".into()
}

impl Report {
    /// `n` examples in words: `1 graph`, `300 windows`.
    pub fn count(&self, n: usize) -> String {
        format!("{n} {}{}", self.unit, if n == 1 { "" } else { "s" })
    }

    /// This report's examples counted in [`Report::unit`]s.
    pub fn examples(&self) -> String {
        self.count(self.graphs)
    }

    /// The report of windows (a gcn-gru model's examples).
    pub fn of_windows(mut self) -> Self {
        self.unit = "window".into();
        self
    }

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
            threshold: 0.0,
            unit: graph_word(),
        }
    }

    /// The report of `probs` against `truth`, with the coverage trade-off at
    /// the usual thresholds and at the model's own `threshold`.
    pub fn from_probabilities(
        labels: &Vocabulary,
        truth: &[usize],
        probs: &[Vec<f32>],
        threshold: f64,
    ) -> Self {
        let predicted: Vec<usize> = probs.iter().map(|p| argmax(p)).collect();
        let mut r = Self::new(labels, truth, &predicted);
        r.coverage = coverage(probs, truth, threshold);
        r.threshold = threshold;
        r
    }

    /// The mean of the classes' F1 (every class of `labels` counts).
    pub fn macro_f1(&self) -> f64 {
        self.per_class.values().map(|c| c.f1).sum::<f64>() / self.per_class.len().max(1) as f64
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
            "accuracy {:.2} % on {}\n\n",
            100.0 * self.accuracy,
            self.examples()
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
                let accuracy = c
                    .accuracy
                    .map_or("–".to_string(), |a| format!("{:.2}%", 100.0 * a));
                let own = if self.threshold > 0.0 && c.threshold == self.threshold {
                    "  <- confidence.threshold: what `hoi infer` answers"
                } else {
                    ""
                };
                s += &format!(
                    "{:>9}  {:>7.2}%  {:>8}{own}\n",
                    c.threshold,
                    100.0 * c.coverage,
                    accuracy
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
    /// Writes the report's files into `dir`; returns their names, in the
    /// order written.
    pub fn write(&self, dir: &Path, title: &str) -> Result<Vec<&'static str>> {
        crate::files::write_atomic(&dir.join("confusion.csv"), &self.confusion_csv()?)?;
        crate::files::write_atomic(
            &dir.join("report.json"),
            serde_json::to_string_pretty(self)?.as_bytes(),
        )?;
        let svg = crate::report::plot::confusion_svg(&self.labels, &self.confusion, title);
        crate::files::write_atomic(&dir.join("confusion.svg"), svg.as_bytes())?;
        let mut written = vec!["confusion.csv", "report.json", "confusion.svg"];
        if self.coverage.is_empty() {
            return Ok(written);
        }
        let mut w = csv::Writer::from_writer(Vec::new());
        w.write_record(["threshold", "coverage", "accuracy"])?;
        for c in &self.coverage {
            w.write_record([
                c.threshold.to_string(),
                format!("{:.6}", c.coverage),
                c.accuracy.map_or(String::new(), |a| format!("{a:.6}")),
            ])?;
        }
        crate::files::write_atomic(&dir.join("coverage.csv"), &w.into_inner()?)?;
        let points = self
            .coverage
            .iter()
            .filter_map(|c| Some((100.0 * c.coverage, 100.0 * c.accuracy?)))
            .collect();
        let svg = crate::report::plot::line_chart_svg(
            &format!(
                "accuracy of the answered {}s vs coverage (thresholds 0 … 0.999)",
                self.unit
            ),
            "accuracy %",
            "coverage %",
            &[crate::report::plot::Series {
                name: "answered",
                color: "#2ca02c",
                points,
            }],
        );
        crate::files::write_atomic(&dir.join("coverage.svg"), svg.as_bytes())?;
        written.extend(["coverage.csv", "coverage.svg"]);
        Ok(written)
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
        let (mut logits, mut truth) = (Vec::new(), Vec::new());
        for _ in 0..4000 {
            let l: Vec<f32> = (0..3).map(|_| rng.random_range(-4.0..4.0)).collect();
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
            logits.push(l);
        }
        let t = fit_temperature(&logits, &truth);
        assert!((t - 2.0).abs() < 0.25, "fitted {t}");
        let p = softmax(&logits[0], t);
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
        let c = coverage(&probs, &truth, 0.0);
        assert_eq!(c.len(), COVERAGE_THRESHOLDS.len());
        assert_eq!((c[0].coverage, c[0].accuracy), (1.0, Some(0.5)));
        assert!(c.windows(2).all(|w| w[1].coverage <= w[0].coverage));
        let at = |t: f64| c.iter().find(|p| p.threshold == t).unwrap();
        // Above 0.6 only the 0.9, 0.7 and 0.97 answers remain: two right of three.
        assert_eq!(at(0.6).coverage, 0.75);
        assert!((at(0.6).accuracy.unwrap() - 2.0 / 3.0).abs() < 1e-12);
        // Nothing answered above 0.999: no accuracy, and the table says "–".
        assert_eq!(at(0.999).coverage, 0.0);
        assert_eq!(at(0.999).accuracy, None);
        let labels = Vocabulary::from_names(["a", "b"]);
        let table = Report::from_probabilities(&labels, &truth, &probs, 0.0).table();
        assert!(
            table
                .lines()
                .any(|l| l.trim_start().starts_with("0.999") && l.ends_with('–')),
            "{table}"
        );
        // A model's own threshold is a row of its own, by infer's rule: the
        // answers `answer` gives are exactly the ones counted as covered.
        let r = Report::from_probabilities(&labels, &truth, &probs, 0.56);
        let own = r.coverage.iter().find(|p| p.threshold == 0.56).unwrap();
        let names = labels.names();
        let known = probs
            .iter()
            .filter(|p| answer(names, p, 0.56) != "unknown")
            .count();
        assert_eq!(own.coverage, known as f64 / 4.0);
        assert_eq!(own.coverage, 0.75);
        assert!(
            r.coverage
                .windows(2)
                .all(|w| w[0].threshold < w[1].threshold)
        );
        assert!(
            r.table()
                .lines()
                .any(|l| l.contains("0.56") && l.contains("confidence.threshold"))
        );
    }

    #[test]
    fn wide_labels_align() {
        assert_eq!(display_width("読書"), 4);
        assert_eq!(pad("読書", 6), "読書  ");
    }
}
