//! The ECC model's side of training: the shared scene graphs
//! ([`crate::models::scene::data`]), fixed word vectors, and the fused step.

use crate::models::ecc::config::EccConfig;
use anyhow::Result;
use burn::tensor::{Device, Tensor};
use rand_chacha::ChaCha8Rng;

use crate::checkpoint::weights;
use crate::checkpoint::{Architecture, Checkpoint};
use crate::config::{Backend, Config};
use crate::data::Vocabulary;
use crate::models::ecc::fused::{self, FusedEcc};
use crate::models::ecc::network::{EccArchitecture, EccNet};
use crate::models::ecc::predict;
use crate::models::fused_ops;
use crate::models::scene::data::{SceneGraphs, truth_of};
use crate::models::scene::encoding::{self, EncodedGraph};
use crate::train::{FusedStep, Learner, Part, SplitSamples, TaughtFrom};

/// The ECC network on scene graphs.
pub(crate) struct EccLearner {
    g: SceneGraphs,
    arch: EccArchitecture,
    architecture: Architecture,
    /// Fixed node inputs from `ecc.word_vectors`, one row per object class.
    embedding_rows: Option<Vec<f32>>,
}

impl EccLearner {
    pub(crate) fn new(config: Config, base: Option<&TaughtFrom>) -> Result<Self> {
        let g = SceneGraphs::new(config, base)?;
        let config = g.config();
        let embedding_rows = match &config.section::<EccConfig>().word_vectors {
            Some(path) => {
                let names: Vec<&str> = g.objects().names().iter().map(String::as_str).collect();
                Some(crate::data::wordvec::table(
                    path,
                    &names,
                    config.section::<EccConfig>().embedding_dim,
                )?)
            }
            None => None,
        };
        let arch = EccArchitecture {
            vocabulary_size: g.objects().len(),
            classes: g.labels().len(),
            edge_dim: encoding::edge_dim(config.graph.edge_distance),
            ecc: config.section::<EccConfig>().clone(),
        };
        Ok(Self {
            architecture: Architecture::of(&arch),
            arch,
            g,
            embedding_rows,
        })
    }

    /// The encoded graphs of the test split (or test file).
    pub(crate) fn test_graphs(&self) -> &[EncodedGraph] {
        self.g.test_graphs()
    }

    /// The network's architecture.
    pub(crate) fn arch(&self) -> &EccArchitecture {
        &self.arch
    }

    /// Why the fused pass (`models::ecc::fused`) cannot run this network on
    /// this device (`training`: the step, not only the forward pass).
    fn not_fused(&self, training: bool) -> Option<&'static str> {
        let cfg = self.g.config();
        if cfg.train.device == Backend::Wgpu {
            return Some("the GPU");
        }
        fused::unsupported(&self.arch, cfg.graph.edge_distance, training)
    }

    /// Whether training takes the fused step (else burn's autodiff), as
    /// [`Learner::summary`] says: what `hoi bench` timed.
    pub(crate) fn trains_fused(&self) -> bool {
        self.g.config().train.fused && self.not_fused(true).is_none()
    }

    /// `net`'s weights laid out for the fused pass, where `train.fused` asks
    /// for it and it covers the network.
    fn fused(&self, net: &EccNet, training: bool) -> Option<FusedEcc> {
        if !self.g.config().train.fused || self.not_fused(training).is_some() {
            return None;
        }
        let trained_embedding = training && self.embedding_rows.is_none();
        Some(
            FusedEcc::new(&self.arch, &weights::collect(net), trained_embedding)
                .expect("the network's own tensors"),
        )
    }
}

impl Learner for EccLearner {
    type Net = EccNet;

    fn config(&self) -> &Config {
        self.g.config()
    }

    fn card_base(&self) -> (&Architecture, &Vocabulary, &Vocabulary) {
        (&self.architecture, self.g.objects(), self.g.labels())
    }

    fn summary(&self) -> String {
        let cfg = self.g.config();
        self.g
            .summary(&match (cfg.train.fused, self.not_fused(true)) {
                (false, _) => ", autodiff".to_string(),
                (true, None) => ", fused training step".to_string(),
                (true, Some(why)) => format!(", autodiff (train.fused does not cover {why})"),
            })
    }

    fn samples(&self) -> &SplitSamples {
        self.g.samples()
    }

    fn train_len(&self) -> usize {
        self.g.train_len()
    }

    fn init(&self, device: &Device) -> Result<EccNet> {
        Ok(EccNet::init(&self.arch, self.g.config().seed, device))
    }

    fn finish(&self, net: EccNet) -> EccNet {
        match &self.embedding_rows {
            Some(rows) => net.with_fixed_embedding(rows.clone()),
            None => net,
        }
    }

    fn logits(
        &self,
        net: &EccNet,
        positions: &[usize],
        rng: &mut ChaCha8Rng,
        device: &Device,
    ) -> (Tensor<2>, Vec<usize>) {
        let graphs = self.g.batch(positions, rng);
        let refs: Vec<&EncodedGraph> = graphs.iter().map(|g| g.as_ref()).collect();
        let edge_distance = self.g.config().graph.edge_distance;
        let (logits, order) = net.forward_by_size(&refs, edge_distance, device);
        (logits, truth_of(&refs, &order))
    }

    fn fused_step(
        &self,
        net: &EccNet,
        positions: &[usize],
        rng: &mut ChaCha8Rng,
        class_weights: Option<&[f32]>,
    ) -> Option<FusedStep> {
        let weights = self.fused(net, true)?;
        let graphs = self.g.batch(positions, rng);
        let refs: Vec<&EncodedGraph> = graphs.iter().map(|g| g.as_ref()).collect();
        let step = weights.step(&refs, class_weights, fused_ops::cores());
        Some(FusedStep {
            loss: step.loss,
            truth: truth_of(&refs, &step.order),
            logits: step.logits,
            gradients: step.gradients,
        })
    }

    fn logits_of(&self, net: &EccNet, part: Part, device: &Device) -> Vec<Vec<f32>> {
        let graphs = self.g.part(part);
        match self.fused(net, false) {
            Some(weights) => predict::fused_logits(&weights, graphs),
            None => predict::logits(net, graphs, self.g.config().graph.edge_distance, device),
        }
    }

    fn truth(&self, part: Part) -> Vec<usize> {
        self.g.truth(part)
    }

    fn train_truth(&self) -> Vec<usize> {
        self.g.train_truth()
    }

    fn load(&self, ck: &Checkpoint, device: &Device) -> Result<EccNet> {
        EccNet::from_checkpoint(ck, device)
    }
}

#[cfg(test)]
mod tests {
    use crate::checkpoint::weights;
    use crate::models::ecc::network::{EccArchitecture, EccNet};
    use burn::tensor::Device;

    #[test]
    fn grow_keeps_old_weights_rows_and_columns() {
        use crate::models::ecc::config::EccConfig;
        let arch = |vocabulary_size, classes| EccArchitecture {
            vocabulary_size,
            classes,
            edge_dim: 3,
            ecc: EccConfig {
                embedding_dim: 4,
                widths: vec![3, 5],
                fc: vec![6],
                ..EccConfig::default()
            },
        };
        let device = Device::flex();
        let old = weights::collect(&EccNet::init(&arch(3, 2), 1, &device));
        let grown =
            weights::collect(&weights::grow(EccNet::init(&arch(4, 3), 2, &device), &old).unwrap());
        let get =
            |ts: &[weights::NamedTensor], n: &str| ts.iter().find(|t| t.name == n).unwrap().clone();
        assert_eq!(get(&grown, "layers.1.root"), get(&old, "layers.1.root"));
        assert_eq!(
            get(&grown, "embedding").values[..12],
            get(&old, "embedding").values[..]
        );
        let (g, o) = (get(&grown, "head.1.weight"), get(&old, "head.1.weight"));
        assert_eq!((g.shape.clone(), o.shape.clone()), (vec![6, 3], vec![6, 2]));
        for r in 0..6 {
            assert_eq!(g.values[r * 3..r * 3 + 2], o.values[r * 2..r * 2 + 2]);
        }
    }
}
