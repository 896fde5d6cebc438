//! Answers that do not flicker: temporal smoothing of a stream's class
//! probabilities, one state per track (a sample, and its robot where there is
//! one; a camera frame on ROS 2), `[smoothing]` in the config.
//!
//! `method = "hmm"` is the forward filter of a hidden Markov model whose
//! activity stays with probability 1 − p from one answer to the next and
//! otherwise switches to any one of the other K − 1 classes alike:
//!
//! ```text
//! prior_t     = (1 − p) · posterior_{t−1} + p / (K − 1) · (1 − posterior_{t−1})
//! posterior_t = model_t ⊙ prior_t / Σ_k (model_t ⊙ prior_t)_k
//! ```
//!
//! with p = `switch_probability`, `model_t` the model's probabilities of
//! answer t (read as likelihoods under a uniform class prior) and ⊙ the
//! element-wise product; `posterior_0 = model_0`. Every class keeps at least
//! p / (K − 1) of prior mass, so a real change is followed within a bounded
//! number of answers however long the activity before it lasted.
//!
//! `method = "ema"` is an exponential moving average:
//! `s_t = α · model_t + (1 − α) · s_{t−1}`, `s_0 = model_0`, α = `alpha`.
//!
//! `method = "none"` (the default) leaves every answer as the model gave it.
//! The smoothed probabilities are the answer's: its label, its printed
//! probabilities and the `confidence.threshold` rule (`unknown`) all use them.
//! Both filters run per answer, so their settings are tuned for a stream's
//! rate. Measured at 5 Hz (`scripts/smoothing.sh`, README "Answers that do
//! not flicker"), `ema` with α = 0.2 cuts label changes on steady activity
//! 16-22× and follows a change within 0.8 s; `hmm` only 2-3×, because a
//! model that is confidently wrong on one frame outweighs its prior.

use std::collections::HashMap;

/// Tracks followed at once: a stream that names more forgets the one heard
/// least recently (as a windows model's tracker forgets the samples it
/// heard least recently), so memory stays bounded.
pub const MAX_TRACKS: usize = 4096;

pub use crate::config::smoothing::{Method, SmoothingConfig};

/// One state vector per live track, at most [`MAX_TRACKS`] of them.
pub struct Smoother {
    config: SmoothingConfig,
    /// Per track: the smoothed probabilities and when it was last heard.
    tracks: HashMap<String, (Vec<f64>, u64)>,
    heard: u64,
}

impl Smoother {
    pub fn new(config: &SmoothingConfig) -> Self {
        Self {
            config: config.clone(),
            tracks: HashMap::new(),
            heard: 0,
        }
    }

    /// The track of a sample seen by a robot (`robot` is empty without one).
    fn track(sample: &str, robot: &str) -> String {
        // A unit separator cannot come from a CSV cell that splits on commas
        // only by accident; it keeps ("a", "b,c") and ("a,b", "c") apart.
        format!("{sample}\u{1f}{robot}")
    }

    /// The answer to `model` (the model's probabilities) on the track of
    /// `sample` seen by `robot`, smoothed with what came before on it. The
    /// track's key is built only when a filter runs: `none`, the default,
    /// costs an answer nothing more.
    pub fn smooth(&mut self, sample: &str, robot: &str, model: &[f32]) -> Vec<f32> {
        if self.config.method == Method::None {
            return model.to_vec();
        }
        let track = &Self::track(sample, robot);
        // An answer with no usable mass (NaN, all 0) is passed on as it came
        // and leaves the track's state as it was.
        let Some(fresh) = normalised(model.iter().map(|&v| f64::from(v)).collect()) else {
            return model.to_vec();
        };
        self.heard += 1;
        let heard = self.heard;
        if !self.tracks.contains_key(track) && self.tracks.len() >= MAX_TRACKS {
            self.forget_oldest();
        }
        let state = match self.tracks.get_mut(track) {
            Some((state, when)) if state.len() == fresh.len() => {
                *when = heard;
                let next = match self.config.method {
                    Method::Hmm => hmm_step(state, &fresh, self.config.switch_probability),
                    Method::Ema => ema_step(state, &fresh, self.config.alpha),
                    Method::None => unreachable!("returned above"),
                };
                *state = next;
                state.clone()
            }
            // A new track (or one whose class count changed) starts from the
            // model's answer.
            _ => {
                self.tracks
                    .insert(track.to_string(), (fresh.clone(), heard));
                fresh
            }
        };
        state.iter().map(|&v| v as f32).collect()
    }

    /// How many tracks are held.
    pub fn held(&self) -> usize {
        self.tracks.len()
    }

    fn forget_oldest(&mut self) {
        if let Some(oldest) = self
            .tracks
            .iter()
            .min_by_key(|(_, (_, when))| *when)
            .map(|(t, _)| t.clone())
        {
            self.tracks.remove(&oldest);
        }
    }
}

/// One step of the forward filter (the module docs' formula).
fn hmm_step(posterior: &[f64], model: &[f64], p: f64) -> Vec<f64> {
    let k = posterior.len();
    if k < 2 {
        return model.to_vec();
    }
    let spread = p / (k - 1) as f64;
    let joint: Vec<f64> = posterior
        .iter()
        .zip(model)
        .map(|(&post, &m)| m * ((1.0 - p) * post + spread * (1.0 - post)))
        .collect();
    // Every prior is at least min(1 − p, p / (K − 1)) > 0 and `model` has
    // mass, so the sum is positive but for underflow; then the model's own
    // answer is kept.
    normalised(joint).unwrap_or_else(|| model.to_vec())
}

/// One step of the moving average.
fn ema_step(state: &[f64], model: &[f64], alpha: f64) -> Vec<f64> {
    let mixed: Vec<f64> = state
        .iter()
        .zip(model)
        .map(|(&s, &m)| alpha * m + (1.0 - alpha) * s)
        .collect();
    normalised(mixed).unwrap_or_else(|| model.to_vec())
}

/// `v` scaled to sum to 1, or `None` when it has no finite positive mass.
fn normalised(v: Vec<f64>) -> Option<Vec<f64>> {
    let sum: f64 = v.iter().sum();
    if !(sum.is_finite() && sum > 0.0) || v.iter().any(|x| !x.is_finite() || *x < 0.0) {
        return None;
    }
    Some(v.into_iter().map(|x| x / sum).collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn config(method: Method) -> SmoothingConfig {
        SmoothingConfig {
            method,
            ..SmoothingConfig::default()
        }
    }

    fn argmax(p: &[f32]) -> usize {
        (0..p.len()).max_by(|&a, &b| p[a].total_cmp(&p[b])).unwrap()
    }

    /// A noisy input whose true class is `class` of 3, wrong one answer in
    /// `every` (confidently so).
    fn noisy(class: usize, t: usize, every: usize) -> [f32; 3] {
        let shown = if t % every == every - 1 {
            (class + 1) % 3
        } else {
            class
        };
        let mut p = [0.1f32; 3];
        p[shown] = 0.8;
        p
    }

    #[test]
    fn none_leaves_every_answer_as_it_is() {
        let mut s = Smoother::new(&config(Method::None));
        for t in 0..20 {
            let p = noisy(0, t, 4);
            assert_eq!(s.smooth("a", "", &p), p.to_vec());
        }
        assert_eq!(s.held(), 0, "no state without smoothing");
    }

    #[test]
    fn a_steady_input_stays_and_one_wrong_answer_in_five_is_not_followed() {
        for method in [Method::Hmm, Method::Ema] {
            let mut s = Smoother::new(&config(method));
            for t in 0..100 {
                let out = s.smooth("a", "", &noisy(1, t, 5));
                assert_eq!(argmax(&out), 1, "{method:?} at {t}: {out:?}");
            }
        }
    }

    #[test]
    fn a_real_switch_is_followed_within_ten_answers() {
        for method in [Method::Hmm, Method::Ema] {
            let mut s = Smoother::new(&config(method));
            // A long, certain activity: the bound must not grow with it.
            for _ in 0..1000 {
                s.smooth("a", "", &[0.98, 0.01, 0.01]);
            }
            let followed = (1..=10).find(|_| argmax(&s.smooth("a", "", &[0.1, 0.8, 0.1])) == 1);
            assert!(
                followed.is_some(),
                "{method:?} did not follow in 10 answers"
            );
        }
    }

    #[test]
    fn probabilities_stay_normalised_and_finite() {
        let inputs: [&[f32]; 5] = [
            &[1.0, 0.0, 0.0],
            &[0.0, 1.0, 0.0],
            &[0.0, 0.0, 0.0],
            &[f32::NAN, 0.5, 0.5],
            &[1e-30, 1e-30, 1.0],
        ];
        for method in [Method::Hmm, Method::Ema] {
            let mut s = Smoother::new(&config(method));
            for _ in 0..50 {
                for p in inputs {
                    let out = s.smooth("a", "", p);
                    // Input with no usable mass is passed on as it came.
                    if p.iter().any(|v| v.is_nan()) || p.iter().sum::<f32>() == 0.0 {
                        continue;
                    }
                    assert!(out.iter().all(|v| v.is_finite() && *v >= 0.0), "{out:?}");
                    let sum: f32 = out.iter().sum();
                    assert!((sum - 1.0).abs() < 1e-5, "{method:?}: {out:?}");
                }
            }
        }
    }

    #[test]
    fn tracks_are_apart_and_bounded() {
        let mut s = Smoother::new(&config(Method::Hmm));
        for _ in 0..20 {
            s.smooth("a", "r0", &[0.9, 0.1]);
        }
        // Another track starts from its own first answer.
        let b = s.smooth("a", "r1", &[0.2, 0.8]);
        assert_eq!(argmax(&b), 1);
        for i in 0..MAX_TRACKS + 10 {
            s.smooth(&format!("t{i}"), "", &[0.5, 0.5]);
        }
        assert_eq!(s.held(), MAX_TRACKS);
    }

    #[test]
    fn a_bad_value_is_refused_naming_its_key() {
        for (c, key) in [
            (
                SmoothingConfig {
                    switch_probability: 0.0,
                    ..SmoothingConfig::default()
                },
                "smoothing.switch_probability",
            ),
            (
                SmoothingConfig {
                    switch_probability: f64::NAN,
                    ..SmoothingConfig::default()
                },
                "smoothing.switch_probability",
            ),
            (
                SmoothingConfig {
                    alpha: 1.5,
                    ..SmoothingConfig::default()
                },
                "smoothing.alpha",
            ),
        ] {
            let e = c.validate().unwrap_err().to_string();
            assert!(e.starts_with(key), "{e}");
        }
        let e = crate::config::Config::parse("[smoothing]\nmethod = \"kalman\"\n")
            .unwrap_err()
            .to_string();
        assert!(e.contains("smoothing.method"), "{e}");
        let e = crate::config::Config::parse("[smoothing]\nalpha = 0\n")
            .unwrap_err()
            .to_string();
        assert!(e.contains("smoothing.alpha"), "{e}");
    }
}
