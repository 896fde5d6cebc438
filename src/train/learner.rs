//! The seam between the loop and a model: the [`Learner`] each family
//! brings (`models/*/learner.rs`) and the held-out [`Part`]s it predicts.

use anyhow::Result;
use burn::module::Module;
use burn::tensor::{Device, Tensor};
use rand_chacha::ChaCha8Rng;

use super::{FusedStep, SplitSamples};
use crate::checkpoint::{self, Architecture};
use crate::config::Config;
use crate::data::Vocabulary;

/// Which held-out part of the data a prediction is for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Part {
    Val,
    Test,
}

/// A model family as the training loop sees it (each family's `learner.rs`:
/// the ECC and GAT networks on scene graphs, the GCN-GRU network on windows
/// of sequences), built by [`crate::models::Family::train`].
pub(crate) trait Learner {
    type Net: Module;
    fn config(&self) -> &Config;
    fn card_base(&self) -> (&Architecture, &Vocabulary, &Vocabulary);
    /// One line for the start of the run: what was loaded and how it was split.
    fn summary(&self) -> String;
    /// Where each sample went (`split.json`).
    fn samples(&self) -> &SplitSamples;
    fn train_len(&self) -> usize;
    /// A fresh network, weights drawn from the config's seed.
    fn init(&self, device: &Device) -> Result<Self::Net>;
    /// Applied after `init` and after loading weights (fixed embeddings).
    fn finish(&self, net: Self::Net) -> Self::Net {
        net
    }
    /// Logits [B, classes] and targets of the training examples at `positions`
    /// (indices into the training split). `rng` is the epoch's augmentation RNG.
    fn logits(
        &self,
        net: &Self::Net,
        positions: &[usize],
        rng: &mut ChaCha8Rng,
        device: &Device,
    ) -> (Tensor<2>, Vec<usize>);
    /// The step of [`Learner::logits`] with its loss and gradients computed
    /// by a hand-written backward pass, where the model has one for this
    /// configuration and device (`class_weights` by class); `None`: the
    /// loop uses burn's autodiff. It must draw from `rng` as `logits` does.
    fn fused_step(
        &self,
        _net: &Self::Net,
        _positions: &[usize],
        _rng: &mut ChaCha8Rng,
        _class_weights: Option<&[f32]>,
    ) -> Option<FusedStep> {
        None
    }
    /// Class logits of every example of `part`, in order.
    fn logits_of(&self, net: &Self::Net, part: Part, device: &Device) -> Vec<Vec<f32>>;
    /// The label of every example of `part`.
    fn truth(&self, part: Part) -> Vec<usize>;
    /// The label of every training example (class weights).
    fn train_truth(&self) -> Vec<usize>;
    /// The network of a checkpoint of this run.
    fn load(&self, ck: &checkpoint::Checkpoint, device: &Device) -> Result<Self::Net>;
    /// What one example is called in reports (`graph`, `window`).
    fn example_unit(&self) -> &'static str {
        "graph"
    }
    /// The largest magnitude `net`'s shared features (what a robot sends its
    /// fleet) reach on the training split, for models that share any: the
    /// card keeps it, so a robot can refuse a peer's values far beyond it.
    fn feature_bound(&self, _net: &Self::Net, _device: &Device) -> Option<f64> {
        None
    }
}
