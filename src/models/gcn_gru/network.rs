//! The GCN-GRU network of the industrial seed: a graph convolution network
//! (Kipf & Welling) embeds each robot's star graph of a frame,
//!
//! ```text
//! H' = ReLU( D'^−1/2 (A + I) D'^−1/2 · H · W + b )
//! ```
//!
//! and a GRU reads, for each of the window's T + 1 steps, the own robot's
//! embedding ⊕ its pose vector ⊕ the other robots' embeddings, each with a 0/1
//! flag saying whether it is there, fused one of two ways:
//!
//! ```text
//! concat: ⊕_r∈robots (e_r ⊕ seen_r) ⊕ onehot(own)   robot r in slot r, own slot zeros
//! mean:   mean_{r≠own, seen} e_r ⊕ |seen others| / (R − 1)
//! ```
//!
//! `concat` keeps each robot in one place whoever is looking, and the one-hot
//! says who is, so the network can learn what each robot's view is worth from
//! where it stands; `mean` is the same for every point of view by design.
//! The last hidden state goes through an FC head to the goal classes.
//!
//! Backend-agnostic like the ECC network: the `Device` decides. Weights are drawn on
//! the host from the seed so that every backend starts from the same ones.

use anyhow::Result;
use burn::module::{Module, Param};
use burn::nn::gru::{Gru, GruConfig};
use burn::nn::{Dropout, DropoutConfig, Linear};
use burn::tensor::activation::relu;
use burn::tensor::{Device, Tensor};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::models::gcn_gru::config::{Fusion, GcnConfig, GcnReadout, TemporalConfig};
use crate::models::gcn_gru::encoding::{
    SequenceSet, StarBatch, StepLayout, Steps, Window, WindowBatch,
};
use crate::models::init::{linear, linear_bounded, normal, param};

/// Everything needed to rebuild the network's shape (saved with every checkpoint).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GcnGruArchitecture {
    pub vocabulary_size: usize,
    pub classes: usize,
    /// Robot ids in slot order: the fixed order of `concat` fusion.
    pub robots: Vec<String>,
    /// T + 1.
    pub steps: usize,
    /// Frames between steps.
    pub stride: u64,
    /// Length of the pose vector fed to the GRU (0 = no pose).
    pub pose_dim: usize,
    /// Length of each node's `feat_*` input (0 = none).
    pub feat_dim: usize,
    pub gcn: GcnConfig,
    pub temporal: TemporalConfig,
    /// How `concat` fusion places the robots; a card without the field is
    /// from before fixed slots.
    #[serde(default = "RobotSlots::relative")]
    pub robot_slots: RobotSlots,
}

/// Where a robot's view sits in the step input of `concat` fusion.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RobotSlots {
    /// Robot r in slot r for every point of view, with a one-hot of the own robot.
    Fixed,
    /// The other robots in order after the own one (hoi before December 2026):
    /// slot k was "the k-th other robot". Read only to refuse it clearly.
    Relative,
}

impl GcnGruArchitecture {
    /// The architecture a checkpoint's card holds, checked against itself.
    pub fn of_card(card: &crate::checkpoint::Card) -> Result<Self> {
        let a: Self = card.architecture.parse("gcn-gru")?;
        if a.steps == 0 {
            anyhow::bail!("architecture.steps = 0: a window needs at least 1 step");
        }
        if a.stride == 0 {
            anyhow::bail!("architecture.stride = 0: steps are at least 1 frame apart");
        }
        if a.robots.is_empty() {
            anyhow::bail!("architecture.robots is empty: the model needs at least one robot");
        }
        let unique: std::collections::HashSet<&String> = a.robots.iter().collect();
        if unique.len() != a.robots.len() {
            anyhow::bail!("architecture.robots names a robot twice: {:?}", a.robots);
        }
        a.check_robot_slots()?;
        Ok(a)
    }
}

impl RobotSlots {
    fn relative() -> Self {
        Self::Relative
    }
}

impl GcnGruArchitecture {
    /// Why this hoi cannot run the architecture as its card describes it, if
    /// it cannot (a card from before fixed robot slots, with `concat` fusion).
    pub fn check_robot_slots(&self) -> Result<()> {
        if self.robot_slots == RobotSlots::Relative
            && self.temporal.fusion == Fusion::Concat
            && self.robots.len() > 1
        {
            anyhow::bail!(
                "robot_slots = relative: this checkpoint was trained by an older hoi whose concat fusion placed the other robots relative to the own one; this hoi gives every robot a fixed slot, so the weights do not fit. Train it again with this hoi (hoi train --config …)"
            );
        }
        Ok(())
    }

    /// The number of parameters [`GcnGru::init`] allocates, counted without
    /// allocating, or why `init` could not build this architecture (see
    /// `network::GcnGruArchitecture::parameter_count`).
    pub fn parameter_count(&self) -> Result<u128> {
        use crate::models::init::{check_dims, check_dropout, linear_parameters};
        let (g, t) = (&self.gcn, &self.temporal);
        if g.widths.is_empty() {
            anyhow::bail!("gcn.widths is empty: expected at least one layer");
        }
        let sizes = [
            ("vocabulary size", self.vocabulary_size),
            ("classes", self.classes),
            ("robots", self.robots.len()),
            ("gcn.embedding_dim", g.embedding_dim),
            ("temporal.hidden", t.hidden),
            ("pose_dim + 1", self.pose_dim.saturating_add(1)),
            ("feat_dim + 1", self.feat_dim.saturating_add(1)),
        ];
        let lists: [(&str, &[usize]); 2] = [("gcn.widths", &g.widths), ("temporal.fc", &t.fc)];
        check_dims(&sizes, &lists)?;
        check_dropout("temporal.dropout", t.dropout)?;
        let (positions, feat) = self.extra_inputs();
        let mut n = (self.vocabulary_size as u128) * (g.embedding_dim as u128);
        let mut din = g.embedding_dim + if positions { 3 } else { 0 } + feat;
        for &dout in &g.widths {
            n += linear_parameters(din, dout);
            din = dout;
        }
        // Three gates, each an input and a hidden transform (PyTorch's layout).
        let h = t.hidden;
        n += 3 * (linear_parameters(self.step_width(), h) + linear_parameters(h, h));
        let mut din = h;
        for &d in t.fc.iter().chain(std::iter::once(&self.classes)) {
            n += linear_parameters(din, d);
            din = d;
        }
        Ok(n)
    }

    /// Extra node inputs besides the class embedding: (positions, features).
    pub fn extra_inputs(&self) -> (bool, usize) {
        (self.gcn.node_position, self.feat_dim)
    }

    pub fn layout(&self) -> StepLayout {
        StepLayout {
            steps: self.steps,
            robots: self.robots.len(),
            pose_dim: self.pose_dim,
            stride: self.stride,
        }
    }

    fn embedding_width(&self) -> usize {
        *self.gcn.widths.last().expect("at least one GCN layer")
    }

    /// Width of one GRU input step.
    pub fn step_width(&self) -> usize {
        let e = self.embedding_width();
        let pose = if self.pose_dim > 0 {
            self.pose_dim + 1
        } else {
            0
        };
        let fused = match (self.robots.len(), self.temporal.fusion) {
            (0 | 1, _) => 0,
            // Every robot's slot and flag, then the one-hot of the own robot.
            (r, Fusion::Concat) => r * (e + 1) + r,
            (_, Fusion::Mean) => e + 1,
        };
        e + 1 + pose + fused
    }
}

#[derive(Module, Debug)]
pub struct GcnGru {
    /// [vocabulary, embedding_dim]
    pub embedding: Param<Tensor<2>>,
    /// One Linear (H·W + b) per GCN layer; the adjacency product is in `forward`.
    pub gcn: Vec<Linear>,
    pub gru: Gru,
    /// Hidden FC layers then the classifier.
    pub head: Vec<Linear>,
    pub dropout: Dropout,
    #[module(skip)]
    pub readout: GcnReadout,
    #[module(skip)]
    pub fusion: Fusion,
}

impl GcnGru {
    /// The network of a checkpoint, with its weights, on `device`.
    pub fn from_checkpoint(ck: &crate::checkpoint::Checkpoint, device: &Device) -> Result<Self> {
        let arch = GcnGruArchitecture::of_card(&ck.card)?;
        ck.network(arch.parameter_count(), || Self::init(&arch, 0, device))
    }

    pub fn init(arch: &GcnGruArchitecture, seed: u64, device: &Device) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let g = &arch.gcn;
        let embedding = param(
            normal(&mut rng, arch.vocabulary_size * g.embedding_dim),
            [arch.vocabulary_size, g.embedding_dim],
            device,
        );
        let (positions, feat) = arch.extra_inputs();
        let mut din = g.embedding_dim + if positions { 3 } else { 0 } + feat;
        let mut gcn = Vec::new();
        for &dout in &g.widths {
            gcn.push(linear(&mut rng, din, dout, device));
            din = dout;
        }
        let t = &arch.temporal;
        let input = arch.step_width();
        let mut gru = GruConfig::new(input, t.hidden, true).init(device);
        // PyTorch's GRU default: every weight and bias uniform in ±1/√hidden, drawn
        // on the host (burn's initialiser would use the device's RNG).
        let bound = 1.0 / (t.hidden as f32).sqrt();
        for gate in [&mut gru.update_gate, &mut gru.reset_gate, &mut gru.new_gate] {
            gate.input_transform = linear_bounded(&mut rng, input, t.hidden, bound, device);
            gate.hidden_transform = linear_bounded(&mut rng, t.hidden, t.hidden, bound, device);
        }
        let mut head = Vec::new();
        let mut din = t.hidden;
        for &h in t.fc.iter().chain(std::iter::once(&arch.classes)) {
            head.push(linear(&mut rng, din, h, device));
            din = h;
        }
        Self {
            embedding,
            gcn,
            gru,
            head,
            dropout: DropoutConfig::new(t.dropout).init(),
            readout: g.readout,
            fusion: t.fusion,
        }
    }

    /// One embedding per star graph of the batch, [G, width].
    pub fn embed(&self, batch: &StarBatch) -> Tensor<2> {
        let gs = batch.adjacency.dims()[0];
        let n = batch.nodes;
        let mut h = self.embedding.val().select(0, batch.classes.clone());
        let d = h.dims()[1];
        let mut h3 = h.reshape([gs, n, d]);
        if let Some(x) = &batch.extras {
            h3 = Tensor::cat(vec![h3, x.clone()], 2);
        }
        for layer in &self.gcn {
            // Â·(H·W) + b, as PyTorch Geometric's GCNConv (the bias after the
            // propagation, so a node's degree does not scale it).
            let din = h3.dims()[2];
            let xw = h3.reshape([gs * n, din]).matmul(layer.weight.val());
            let dout = xw.dims()[1];
            let mut z = batch.adjacency.clone().matmul(xw.reshape([gs, n, dout]));
            if let Some(b) = &layer.bias {
                z = z + b.val().reshape([1, 1, dout]);
            }
            h3 = relu(z);
        }
        let dout = h3.dims()[2];
        h = match self.readout {
            GcnReadout::Centre => h3.slice([0..gs, 0..1, 0..dout]).reshape([gs, dout]),
            GcnReadout::Mean => {
                let mask = batch.node_mask.clone();
                let count = mask.clone().sum_dim(1).clamp_min(1.0).reshape([gs, 1]);
                (h3 * mask.expand([gs, n, dout]))
                    .sum_dim(1)
                    .reshape([gs, dout])
                    / count
            }
        };
        h
    }

    /// Class logits, [B, classes].
    pub fn forward(&self, batch: &WindowBatch, layout: StepLayout) -> Tensor<2> {
        let emb = self.embed(&batch.stars);
        // A batch where no robot saw anything holds one padding graph: not a
        // view, so its row becomes the zero vector too.
        let emb = if batch.stars.graphs == 0 {
            emb.zeros_like()
        } else {
            emb
        };
        self.temporal(emb, &batch.steps, layout)
    }

    /// Class logits [B, classes] from graph embeddings [G, width] (computed here
    /// or received from other robots) and the steps that pick them.
    pub fn temporal(&self, embeddings: Tensor<2>, steps: &Steps, layout: StepLayout) -> Tensor<2> {
        let (b, s, r) = (steps.windows, layout.steps, layout.robots);
        let w = r + 1;
        let e = embeddings.dims()[1];
        let device = embeddings.device();
        // The row after the embeddings is the zero vector of a missing view.
        let table = Tensor::cat(vec![embeddings, Tensor::zeros([1, e], &device)], 0);
        let views = table.select(0, steps.slots.clone()).reshape([b, s, w, e]);
        let present = steps.present.clone();
        let own = views
            .clone()
            .slice([0..b, 0..s, 0..1, 0..e])
            .reshape([b, s, e]);
        let mut parts = vec![own, present.clone().slice([0..b, 0..s, 0..1])];
        if let Some(p) = &steps.pose {
            parts.push(p.clone());
        }
        if r > 1 {
            // Robot r's view in slot 1 + r; the own robot's fixed slot is empty.
            let fixed = views.slice([0..b, 0..s, 1..w, 0..e]);
            let seen = present.slice([0..b, 0..s, 1..w]);
            match self.fusion {
                Fusion::Concat => {
                    let flagged = Tensor::cat(vec![fixed, seen.reshape([b, s, r, 1])], 3);
                    parts.push(flagged.reshape([b, s, r * (e + 1)]));
                    parts.push(steps.own.clone().reshape([b, 1, r]).expand([b, s, r]));
                }
                Fusion::Mean => {
                    let count = seen.sum_dim(2);
                    let mean = fixed.sum_dim(2).reshape([b, s, e]) / count.clone().clamp_min(1.0);
                    parts.push(mean);
                    parts.push(count / (r - 1) as f64);
                }
            }
        }
        let steps = Tensor::cat(parts, 2);
        let hidden = self.gru.forward(steps, None);
        let hd = hidden.dims()[2];
        let mut x = hidden.slice([0..b, s - 1..s, 0..hd]).reshape([b, hd]);
        for (i, lin) in self.head.iter().enumerate() {
            x = lin.forward(self.dropout.forward(x));
            if i + 1 < self.head.len() {
                x = relu(x);
            }
        }
        x
    }
}

impl GcnGru {
    /// Class logits of `windows` of `set`, in batches.
    pub fn logits_of(
        &self,
        arch: &GcnGruArchitecture,
        set: &SequenceSet,
        windows: &[Window],
        device: &Device,
    ) -> Vec<Vec<f32>> {
        let mut out = Vec::with_capacity(windows.len());
        for chunk in windows.chunks(crate::models::logits::EVAL_BATCH) {
            let batch = WindowBatch::new(set, chunk, arch.layout(), arch.extra_inputs(), device);
            out.extend(crate::models::logits::logit_rows(
                self.forward(&batch, arch.layout()),
            ));
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Config;
    use crate::models::gcn_gru::config::EdgeWeight;
    use crate::models::gcn_gru::config::TemporalConfig;
    use crate::models::gcn_gru::encoding::{Sequence, StarGraph, StepsBuilder};
    use burn::tensor::TensorData;

    fn arch(robots: usize, fusion: Fusion) -> GcnGruArchitecture {
        let c = Config::default();
        let mut temporal = c.section::<TemporalConfig>().clone();
        temporal.fusion = fusion;
        temporal.pose_dim = 2;
        temporal.hidden = 8;
        GcnGruArchitecture {
            vocabulary_size: 3,
            classes: 4,
            robots: (0..robots).map(|r| r.to_string()).collect(),
            steps: 2,
            stride: 1,
            pose_dim: 2,
            feat_dim: 0,
            gcn: GcnConfig {
                embedding_dim: 4,
                widths: vec![5, 6],
                edge_weight: EdgeWeight::Distance,
                ..GcnConfig::default()
            },
            temporal,
            robot_slots: RobotSlots::Fixed,
        }
    }

    /// A card written before fixed slots has no `robot_slots`: it reads as
    /// `relative`, and with `concat` over several robots it is refused with a
    /// line saying why (its weights were trained on another step layout).
    #[test]
    fn a_card_from_before_fixed_slots_is_refused_where_it_matters() {
        let mut json = serde_json::to_value(arch(3, Fusion::Concat)).unwrap();
        assert_eq!(json["robot_slots"], "fixed");
        json.as_object_mut().unwrap().remove("robot_slots");
        let old: GcnGruArchitecture = serde_json::from_value(json).unwrap();
        assert_eq!(old.robot_slots, RobotSlots::Relative);
        let e = old.check_robot_slots().unwrap_err().to_string();
        assert!(
            e.contains("robot_slots = relative") && e.contains("Train it again"),
            "{e}"
        );
        // Mean fusion and a single robot never depended on slot order.
        let mut mean = old.clone();
        mean.temporal.fusion = Fusion::Mean;
        assert!(mean.check_robot_slots().is_ok());
        let mut one = old;
        one.robots.truncate(1);
        assert!(one.check_robot_slots().is_ok());
        assert!(arch(3, Fusion::Concat).check_robot_slots().is_ok());
    }

    /// With fixed slots, robot r's view moves the same input columns whoever
    /// is looking, and the one-hot tells two points of view apart.
    #[test]
    fn concat_slots_are_fixed_and_say_who_is_looking() {
        let a = arch(3, Fusion::Concat);
        let e = a.embedding_width();
        assert_eq!(a.step_width(), e + 1 + 3 + 3 * (e + 1) + 3);
        let device = Device::flex();
        let layout = a.layout();
        let table = |rows: usize| -> Tensor<2> {
            let v: Vec<f32> = (0..rows * e).map(|i| i as f32 * 0.01).collect();
            Tensor::from_data(TensorData::new(v, [rows, e]), &device)
        };
        // Robot 2 sees (row 0); look from robot 0 and from robot 1.
        let steps_from = |own: usize| {
            let mut b = StepsBuilder::new(layout, 1);
            b.own(0, own);
            for step in 0..layout.steps {
                b.view(0, step, 2, own, 0);
            }
            b.build(1, &device)
        };
        let net = GcnGru::init(&a, 1, &device);
        let from0 = net.temporal(table(1), &steps_from(0), layout);
        let from1 = net.temporal(table(1), &steps_from(1), layout);
        let diff: f32 = (from0 - from1).abs().max().into_scalar();
        assert!(
            diff > 1e-6,
            "the own robot's one-hot changes the answer: {diff}"
        );
    }

    fn star(classes: Vec<u32>, weights: Vec<f32>, pose: Option<Vec<f32>>) -> StarGraph {
        let n = classes.len();
        StarGraph {
            classes,
            positions: (0..n).map(|i| [i as f32, 2.0 * i as f32, 0.5]).collect(),
            features: vec![],
            weights,
            pose,
        }
    }

    /// One sequence where robot 0 saw graph 0 at frame 0 (and nothing else).
    fn single(graph: StarGraph, robots: usize) -> SequenceSet {
        let mut s = Sequence::new("s".into(), Some(0), 1);
        s.observe(0, 0, robots, 0);
        SequenceSet {
            graphs: vec![graph],
            sequences: vec![s],
        }
    }

    mod properties {
        use super::*;
        use proptest::prelude::*;

        /// Any star graph the encoder can produce: the anchor and 0-7 objects of 3
        /// classes, non-negative edge weights, positions within 10 m.
        fn any_star() -> impl Strategy<Value = StarGraph> {
            (0usize..8).prop_flat_map(|leaves| {
                (
                    proptest::collection::vec(0u32..3, leaves + 1),
                    proptest::collection::vec(prop::array::uniform3(-10.0f32..10.0), leaves + 1),
                    proptest::collection::vec(0.0f32..12.0, leaves),
                )
                    .prop_map(|(classes, positions, weights)| StarGraph {
                        classes,
                        positions,
                        features: vec![],
                        weights,
                        pose: None,
                    })
            })
        }

        proptest! {
            #![proptest_config(crate::testutil::proptest_config(64))]

            /// The star's closed form equals D^-1/2 (A + I) D^-1/2 computed as
            /// for any graph, and is symmetric.
            #[test]
            fn star_normalisation_equals_the_general_formula(star in any_star()) {
                let n = star.len();
                let mut a = vec![0f32; n * n];
                for i in 0..n {
                    a[i * n + i] = 1.0;
                }
                for (k, &w) in star.weights.iter().enumerate() {
                    a[k + 1] = w;
                    a[(k + 1) * n] = w;
                }
                let d: Vec<f32> = (0..n).map(|i| a[i * n..(i + 1) * n].iter().sum()).collect();
                let closed = star.normalized_adjacency();
                for i in 0..n {
                    for j in 0..n {
                        let general = a[i * n + j] / (d[i] * d[j]).sqrt();
                        let c = closed[i * n + j];
                        prop_assert!((c - general).abs() <= 1e-6, "[{i},{j}] {c} vs {general}");
                        prop_assert_eq!(c, closed[j * n + i]);
                    }
                }
            }

            /// A star graph's GCN embedding is the same alone as beside bigger
            /// ones (whose size pads it).
            #[test]
            fn padding_never_changes_an_embedding(
                stars in proptest::collection::vec(any_star(), 1..5),
                seed in 0u64..1000,
            ) {
                let a = arch(1, Fusion::Concat);
                let device = Device::flex();
                let net = GcnGru::init(&a, seed, &device);
                let embed = |s: &[&StarGraph]| {
                    let batch = StarBatch::new(s, a.extra_inputs(), &device);
                    net.embed(&batch).into_data().try_to_vec::<f32>().unwrap()
                };
                let together = embed(&stars.iter().collect::<Vec<_>>());
                let alone: Vec<f32> = stars.iter().flat_map(|s| embed(&[s])).collect();
                prop_assert_eq!(together.len(), alone.len());
                // f32 rounding scales with the largest magnitude summed into an
                // entry, which the vector's largest entry bounds (see
                // `models::ecc::network`'s `close`).
                let scale = together.iter().fold(0f32, |m, v| m.max(v.abs()));
                for (x, y) in together.iter().zip(&alone) {
                    prop_assert!((x - y).abs() <= 1e-5 * (1.0 + scale), "{} vs {}", x, y);
                }
            }
        }
    }

    #[test]
    fn parameter_count_is_what_init_allocates() {
        for (robots, fusion, fc, feat) in [
            (1, Fusion::Concat, vec![], 0),
            (3, Fusion::Concat, vec![7], 2),
            (4, Fusion::Mean, vec![3, 5], 0),
        ] {
            let mut a = arch(robots, fusion);
            a.temporal.fc = fc;
            a.feat_dim = feat;
            let net = GcnGru::init(&a, 0, &Device::flex());
            let allocated: usize = crate::checkpoint::weights::collect(&net)
                .iter()
                .map(|t| t.values.len())
                .sum();
            assert_eq!(a.parameter_count().unwrap(), allocated as u128);
        }
        let mut a = arch(2, Fusion::Concat);
        a.gcn.widths.clear();
        assert!(a.parameter_count().is_err(), "no GCN layer");
    }

    /// The embedding of one star graph against a hand-written GCN layer.
    #[test]
    fn gcn_layer_matches_the_formula_by_hand() {
        let a = arch(1, Fusion::Concat);
        let device = Device::flex();
        let mut net = GcnGru::init(&a, 3, &device);
        net.gcn.truncate(1);
        let g = star(vec![2, 0, 1], vec![1.0, 2.0], None);
        let set = single(g.clone(), 1);
        let tensors = crate::checkpoint::weights::collect(&net);
        let get = |n: &str| tensors.iter().find(|t| t.name == n).unwrap().clone();
        let (emb, w, bias) = (get("embedding"), get("gcn.0.weight"), get("gcn.0.bias"));
        let (din, dout) = (w.shape[0], w.shape[1]);
        // X = embedding row ⊕ position; ReLU(Â·X·W + b); row 0 = the centre.
        let xw: Vec<Vec<f32>> = (0..3)
            .map(|i| {
                let c = g.classes[i] as usize;
                let mut x = emb.values[c * 4..(c + 1) * 4].to_vec();
                x.extend_from_slice(&g.positions[i]);
                (0..dout)
                    .map(|o| (0..din).map(|k| x[k] * w.values[k * dout + o]).sum::<f32>())
                    .collect()
            })
            .collect();
        let adj = g.normalized_adjacency();
        let expected: Vec<f32> = (0..dout)
            .map(|o| ((0..3).map(|j| adj[j] * xw[j][o]).sum::<f32>() + bias.values[o]).max(0.0))
            .collect();
        let w0 = Window {
            sequence: 0,
            end: 0,
            own: 0,
        };
        let layout = StepLayout {
            steps: 1,
            ..a.layout()
        };
        let batch = WindowBatch::new(&set, &[w0], layout, a.extra_inputs(), &device);
        let got = net
            .embed(&batch.stars)
            .into_data()
            .try_to_vec::<f32>()
            .unwrap();
        assert_eq!(got.len(), expected.len());
        for (x, y) in got.iter().zip(&expected) {
            assert!((x - y).abs() < 1e-5, "{got:?} vs {expected:?}");
        }
    }

    #[test]
    fn padding_and_missing_views_do_not_change_a_prediction() {
        for fusion in [Fusion::Concat, Fusion::Mean] {
            let a = arch(3, fusion);
            let device = Device::flex();
            let net = GcnGru::init(&a, 1, &device);
            let small = star(vec![2, 0], vec![1.0], Some(vec![0.1, 0.2]));
            let set = single(small.clone(), 3);
            let w = Window {
                sequence: 0,
                end: 1,
                own: 0,
            };
            let alone = WindowBatch::new(&set, &[w], a.layout(), a.extra_inputs(), &device);
            let alone = net
                .forward(&alone, a.layout())
                .into_data()
                .try_to_vec::<f32>()
                .unwrap();
            assert_eq!(alone.len(), 4);
            assert!(alone.iter().all(|x| x.is_finite()));
            // The same window beside one with a bigger graph (more padding for
            // the small one) gives the same logits.
            let mut big = Sequence::new("t".into(), Some(1), 1);
            big.observe(1, 2, 3, 1);
            let both = SequenceSet {
                graphs: vec![
                    small,
                    star(vec![2, 0, 1, 1, 0], vec![1.0, 2.0, 0.5, 3.0], None),
                ],
                sequences: vec![set.sequences[0].clone(), big],
            };
            let other = Window {
                sequence: 1,
                end: 1,
                own: 0,
            };
            let batch = WindowBatch::new(&both, &[w, other], a.layout(), a.extra_inputs(), &device);
            assert_eq!(batch.stars.nodes, 5);
            let v = net
                .forward(&batch, a.layout())
                .into_data()
                .try_to_vec::<f32>()
                .unwrap();
            for (x, y) in v[..4].iter().zip(&alone) {
                assert!((x - y).abs() < 1e-5, "{fusion:?}: {v:?} vs {alone:?}");
            }
            assert_ne!(v[..4], v[4..]);
        }
    }
}
