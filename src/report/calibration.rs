//! Calibration: temperature scaling fitted on validation examples, and the
//! coverage / accuracy trade-off of answering `unknown` below a threshold.

use serde::Serialize;

/// Class probabilities from logits at a softmax temperature, softmax(logits / T):
/// the one place where a model's outputs become probabilities. In f64, so that
/// neither a wide logit gap nor a large T rounds a class away before it is
/// normalised (scaling f32 probabilities instead, as p^(1/T), loses every class
/// that f32 had already rounded to 0).
pub fn softmax(logits: &[f32], temperature: f64) -> Vec<f32> {
    let (m, z) = max_and_partition(logits, temperature);
    logits
        .iter()
        .map(|&l| ((f64::from(l) / temperature - m).exp() / z) as f32)
        .collect()
}

/// max(logits / T) and Σ exp(logits / T − max): the stable log-sum-exp parts.
fn max_and_partition(logits: &[f32], temperature: f64) -> (f64, f64) {
    let m = logits
        .iter()
        .map(|&l| f64::from(l) / temperature)
        .fold(f64::NEG_INFINITY, f64::max);
    let z = logits
        .iter()
        .map(|&l| (f64::from(l) / temperature - m).exp())
        .sum();
    (m, z)
}

/// ln softmax(logits / T)[class], exact for any logits (no clamped probability).
pub fn log_probability(logits: &[f32], class: usize, temperature: f64) -> f64 {
    let (m, z) = max_and_partition(logits, temperature);
    f64::from(logits[class]) / temperature - m - z.ln()
}

/// The log-odds of `class` under softmax(logits / T), ln p / (1 − p), from the
/// logits: z_c − ln Σ_{j≠c} exp z_j with z = logits / T. Unlike ln(p / (1 − p))
/// of a probability it does not saturate where f32 rounds p to 1, so an
/// explanation of a confident answer still measures its objects (`hoi explain`).
/// +∞ for a model of one class.
pub fn log_odds(logits: &[f32], class: usize, temperature: f64) -> f64 {
    let z = |l: f32| f64::from(l) / temperature;
    let others = logits
        .iter()
        .enumerate()
        .filter(|&(j, _)| j != class)
        .map(|(_, &l)| z(l));
    let m = others.clone().fold(f64::NEG_INFINITY, f64::max);
    if m == f64::NEG_INFINITY {
        return f64::INFINITY;
    }
    let rest: f64 = others.map(|v| (v - m).exp()).sum();
    z(logits[class]) - m - rest.ln()
}

/// Mean negative log-likelihood of `truth` under softmax(logits / T).
pub fn nll(logits: &[Vec<f32>], truth: &[usize], temperature: f64) -> f64 {
    logits
        .iter()
        .zip(truth)
        .map(|(l, &t)| -log_probability(l, t, temperature))
        .sum::<f64>()
        / truth.len().max(1) as f64
}

/// The temperature that minimises the negative log-likelihood of `truth`
/// under softmax(logits / T) (temperature scaling, Guo et al. 2017):
/// golden-section search on ln T in [−3, 3].
pub fn fit_temperature(logits: &[Vec<f32>], truth: &[usize]) -> f64 {
    let f = |x: f64| nll(logits, truth, x.exp());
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
#[derive(Debug, Clone, Serialize, serde::Deserialize, PartialEq)]
pub struct CoveragePoint {
    pub threshold: f64,
    pub coverage: f64,
    /// `None` when no graph is answered (there is nothing to be right about).
    pub accuracy: Option<f64>,
}

pub const COVERAGE_THRESHOLDS: [f64; 10] = [0.0, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 0.95, 0.99, 0.999];

/// The trade-off at [`COVERAGE_THRESHOLDS`] and at `extra` (a model's own
/// threshold; 0 adds nothing), by the rule of [`super::answered`].
pub fn coverage(probs: &[Vec<f32>], truth: &[usize], extra: f64) -> Vec<CoveragePoint> {
    let mut thresholds = COVERAGE_THRESHOLDS.to_vec();
    if extra > 0.0 && !thresholds.contains(&extra) {
        thresholds.push(extra);
        thresholds.sort_by(f64::total_cmp);
    }
    thresholds
        .into_iter()
        .map(|threshold| {
            let answered: Vec<(usize, usize)> = probs
                .iter()
                .zip(truth)
                .filter_map(|(p, &t)| super::answered(p, threshold).map(|a| (a, t)))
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

    /// Overconfident logits (scaled by 4) of a 3-class model that is right 70 %
    /// of the time, from a fixed generator.
    fn overconfident() -> (Vec<Vec<f32>>, Vec<usize>) {
        let mut state = 7u64;
        let mut uniform = move || {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (state >> 11) as f64 / (1u64 << 53) as f64
        };
        let mut logits = Vec::new();
        let mut truth = Vec::new();
        for i in 0..300 {
            let t = i % 3;
            let predicted = if uniform() < 0.7 { t } else { (t + 1) % 3 };
            logits.push(
                (0..3)
                    .map(|c| (4.0 * (if c == predicted { 1.5 } else { 0.0 } + uniform())) as f32)
                    .collect(),
            );
            truth.push(t);
        }
        (logits, truth)
    }

    #[test]
    fn the_fitted_temperature_is_the_brute_force_minimum_and_beats_one() {
        let (logits, truth) = overconfident();
        let t = fit_temperature(&logits, &truth);
        // Brute force over ln T in [−3, 3], steps of 1e-3.
        let (mut best, mut best_nll) = (1.0, f64::INFINITY);
        for k in 0..=6000 {
            let candidate = (-3.0 + k as f64 * 1e-3).exp();
            let v = nll(&logits, &truth, candidate);
            if v < best_nll {
                (best, best_nll) = (candidate, v);
            }
        }
        assert!(
            (t.ln() - best.ln()).abs() < 1e-3,
            "fitted {t}, brute force {best}"
        );
        assert!(t > 1.0, "overconfident outputs are softened: {t}");
        assert!(nll(&logits, &truth, t) < nll(&logits, &truth, 1.0) - 1e-3);
        assert!(nll(&logits, &truth, t) <= best_nll + 1e-9);
    }

    #[test]
    fn the_temperature_divides_logits_not_rounded_probabilities() {
        // e^−120 is 0 in f32: scaling probabilities would have lost class 1
        // (its p^(1/T) comes from a clamp); softmax(l / T) keeps it exactly.
        let p = softmax(&[0.0, -120.0], 10.0);
        let want = 1.0 / (1.0 + 12f64.exp());
        assert!(((f64::from(p[1]) - want) / want).abs() < 1e-6, "{p:?}");
        assert!((p.iter().sum::<f32>() - 1.0).abs() < 1e-6);
        // At T = 1 it is the ordinary softmax, and ln p is exact where p is 0.
        let q = softmax(&[2.0, 1.0, 0.0], 1.0);
        let z = 1.0 + 1f64.exp() + 2f64.exp();
        assert!((f64::from(q[0]) - 2f64.exp() / z).abs() < 1e-7);
        assert!((log_probability(&[0.0, -120.0], 1, 1.0) + 120.0).abs() < 1e-9);
    }

    #[test]
    fn log_odds_match_the_probabilities_and_do_not_saturate() {
        let l = [2.0f32, 0.5, -1.0];
        for (c, t) in [(0, 1.0), (1, 2.0), (2, 0.5)] {
            let p = f64::from(softmax(&l, t)[c]);
            // f32 probabilities: ln(p / (1 − p)) agrees to their rounding.
            assert!((log_odds(&l, c, t) - (p / (1.0 - p)).ln()).abs() < 1e-5);
        }
        // p rounds to 1 in f32 (and in f64), the log-odds still tell 40 from 60.
        let (a, b) = (
            log_odds(&[40.0, 0.0], 0, 1.0),
            log_odds(&[60.0, 0.0], 0, 1.0),
        );
        assert_eq!(softmax(&[60.0, 0.0], 1.0)[0], 1.0);
        assert!(
            (a - 40.0).abs() < 1e-9 && (b - 60.0).abs() < 1e-9,
            "{a} {b}"
        );
    }
}
