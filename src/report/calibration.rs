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

#[cfg(test)]
mod tests {
    use super::*;

    /// Overconfident softmax outputs (logits scaled by 4) of a 3-class model
    /// that is right 70 % of the time, from a fixed generator.
    fn overconfident() -> (Vec<Vec<f32>>, Vec<usize>) {
        let mut state = 7u64;
        let mut uniform = move || {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (state >> 11) as f64 / (1u64 << 53) as f64
        };
        let mut probs = Vec::new();
        let mut truth = Vec::new();
        for i in 0..300 {
            let t = i % 3;
            let predicted = if uniform() < 0.7 { t } else { (t + 1) % 3 };
            let logits: Vec<f64> = (0..3)
                .map(|c| 4.0 * (if c == predicted { 1.5 } else { 0.0 } + uniform()))
                .collect();
            let m = logits.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            let z: f64 = logits.iter().map(|l| (l - m).exp()).sum();
            probs.push(logits.iter().map(|l| ((l - m).exp() / z) as f32).collect());
            truth.push(t);
        }
        (probs, truth)
    }

    #[test]
    fn the_fitted_temperature_is_the_brute_force_minimum_and_beats_one() {
        let (probs, truth) = overconfident();
        let t = fit_temperature(&probs, &truth);
        // Brute force over ln T in [−3, 3], steps of 1e-3.
        let (mut best, mut best_nll) = (1.0, f64::INFINITY);
        for k in 0..=6000 {
            let candidate = (-3.0 + k as f64 * 1e-3).exp();
            let v = nll(&probs, &truth, candidate);
            if v < best_nll {
                (best, best_nll) = (candidate, v);
            }
        }
        assert!(
            (t.ln() - best.ln()).abs() < 1e-3,
            "fitted {t}, brute force {best}"
        );
        assert!(t > 1.0, "overconfident outputs are softened: {t}");
        assert!(nll(&probs, &truth, t) < nll(&probs, &truth, 1.0) - 1e-3);
        assert!(nll(&probs, &truth, t) <= best_nll + 1e-9);
    }
}
