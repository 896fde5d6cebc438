//! Calibration: temperature scaling fitted on validation examples, and the
//! coverage / accuracy trade-off of answering `unknown` below a threshold.

use serde::Serialize;

use super::argmax;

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
    /// `None` when no graph is answered (there is nothing to be right about).
    pub accuracy: Option<f64>,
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
                accuracy: (!answered.is_empty()).then(|| hits as f64 / answered.len() as f64),
            }
        })
        .collect()
}
