//! The `[smoothing]` section: which filter smooths a stream's answers per
//! track ([`crate::serve::smooth`] runs it), here with the rest of the config.

use anyhow::{Result, bail};
use serde::{Deserialize, Serialize};

/// Which filter smooths the answers.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Method {
    #[default]
    None,
    Hmm,
    Ema,
}

/// The `[smoothing]` section.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SmoothingConfig {
    pub method: Method,
    /// `hmm`: the probability p that the activity changes between two answers.
    pub switch_probability: f64,
    /// `ema`: the weight α of the newest answer.
    pub alpha: f64,
}

impl Default for SmoothingConfig {
    fn default() -> Self {
        Self {
            method: Method::None,
            switch_probability: 0.01,
            alpha: 0.2,
        }
    }
}

impl SmoothingConfig {
    /// Whether the section is as a config without it reads (it is then left
    /// out of a run's card, so that runs without smoothing are unchanged).
    pub fn is_default(&self) -> bool {
        *self == Self::default()
    }

    /// Rejects values no filter could use, naming the key.
    pub fn validate(&self) -> Result<()> {
        let p = self.switch_probability;
        if !(p > 0.0 && p < 1.0) {
            bail!(
                "smoothing.switch_probability = {p} is out of range: expected 0 < value < 1 (the chance the activity changes between two answers)"
            );
        }
        let a = self.alpha;
        if !(a > 0.0 && a <= 1.0) {
            bail!(
                "smoothing.alpha = {a} is out of range: expected 0 < value <= 1 (the weight of the newest answer; 1 = no smoothing)"
            );
        }
        Ok(())
    }
}
