//! The GAT model's side of training: the shared scene graphs
//! ([`crate::models::scene::data`]) through burn's autodiff.

use crate::models::gat::config::GatConfig;
use anyhow::Result;
use burn::tensor::{Device, Tensor};
use rand_chacha::ChaCha8Rng;

use super::network::{GatArchitecture, GatNet};
use super::predict;
use crate::checkpoint::{Architecture, Checkpoint};
use crate::config::Config;
use crate::data::Vocabulary;
use crate::models::scene::data::{SceneGraphs, truth_of};
use crate::models::scene::encoding::{self, EncodedGraph};
use crate::train::{Learner, Part, SplitSamples, TaughtFrom};

/// The GATv2 network on scene graphs.
pub(crate) struct GatLearner {
    g: SceneGraphs,
    arch: GatArchitecture,
    architecture: Architecture,
}

impl GatLearner {
    pub(crate) fn new(config: Config, base: Option<&TaughtFrom>) -> Result<Self> {
        let g = SceneGraphs::new(config, base)?;
        let arch = GatArchitecture {
            vocabulary_size: g.objects().len(),
            classes: g.labels().len(),
            edge_dim: encoding::edge_dim(g.config().graph.edge_distance),
            gat: g.config().section::<GatConfig>().clone(),
        };
        Ok(Self {
            architecture: Architecture::of(&arch),
            arch,
            g,
        })
    }
}

impl Learner for GatLearner {
    type Net = GatNet;

    fn config(&self) -> &Config {
        self.g.config()
    }

    fn card_base(&self) -> (&Architecture, &Vocabulary, &Vocabulary) {
        (&self.architecture, self.g.objects(), self.g.labels())
    }

    fn summary(&self) -> String {
        self.g.summary(", autodiff")
    }

    fn samples(&self) -> &SplitSamples {
        self.g.samples()
    }

    fn train_len(&self) -> usize {
        self.g.train_len()
    }

    fn init(&self, device: &Device) -> Result<GatNet> {
        Ok(GatNet::init(&self.arch, self.g.config().seed, device))
    }

    fn logits(
        &self,
        net: &GatNet,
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

    fn logits_of(&self, net: &GatNet, part: Part, device: &Device) -> Vec<Vec<f32>> {
        let edge_distance = self.g.config().graph.edge_distance;
        predict::logits(net, self.g.part(part), edge_distance, device)
    }

    fn truth(&self, part: Part) -> Vec<usize> {
        self.g.truth(part)
    }

    fn train_truth(&self) -> Vec<usize> {
        self.g.train_truth()
    }

    fn load(&self, ck: &Checkpoint, device: &Device) -> Result<GatNet> {
        GatNet::from_checkpoint(ck, device)
    }
}
