//! Adam (Kingma & Ba) with PyTorch's semantics (L2 weight decay added to the
//! gradient) or AdamW's (Loshchilov & Hutter: decay decoupled, θ ← θ (1 − lr λ)
//! before the update), optional clipping of the global gradient norm
//! (`torch.nn.utils.clip_grad_norm_`: g ← g · min(1, c / (‖g‖ + 1e-6))), and
//! its state addressed by parameter *path*.
//!
//! Why not `burn::optim::Adam`: its state is keyed by `ParamId`, which a model
//! rebuilt from a checkpoint does not keep, and its record loader rebuilds state on
//! `Device::default()` (wgpu in a build with wgpu enabled). Keying by path lets the
//! state live in the same safetensors checkpoint as the weights, so `--resume`
//! continues exactly where an uninterrupted run would be.

use std::collections::BTreeMap;

use burn::module::{Module, ModuleMapper, ModuleVisitor, Param};
use burn::tensor::{Device, Gradients, Tensor, TensorData};

use crate::checkpoint::weights::{NamedTensor, PathStack};

#[derive(Debug, Clone)]
pub struct Adam {
    pub learning_rate: f64,
    pub weight_decay: f64,
    pub beta1: f64,
    pub beta2: f64,
    pub epsilon: f64,
    /// AdamW: weight decay decoupled from the gradient.
    pub decoupled: bool,
    /// Clip the global gradient norm to this (0 = off).
    pub clip_norm: f64,
    /// Steps taken so far (bias correction uses it).
    pub step: u64,
    /// First and second moments, flattened, by parameter path.
    moments: BTreeMap<String, (Tensor<1>, Tensor<1>)>,
}

impl Adam {
    pub fn new(learning_rate: f64, weight_decay: f64) -> Self {
        Self {
            learning_rate,
            weight_decay,
            beta1: 0.9,
            beta2: 0.999,
            epsilon: 1e-8,
            decoupled: false,
            clip_norm: 0.0,
            step: 0,
            moments: BTreeMap::new(),
        }
    }

    /// The optimiser `[train]` asks for (the schedule sets the rate per epoch).
    pub fn for_config(t: &crate::config::TrainConfig) -> Self {
        Self {
            decoupled: t.optimizer == crate::config::Optimizer::Adamw,
            clip_norm: t.gradient_clip_norm,
            ..Self::new(t.learning_rate, t.weight_decay)
        }
    }

    /// One update of every parameter that has a gradient.
    pub fn step<M: Module>(&mut self, model: M, grads: &Gradients) -> M {
        self.step_with(model, StepGradients::Autodiff(grads))
    }

    /// One update from gradients computed without autodiff (by parameter
    /// path, flattened), as [`crate::models::ecc::fused`] returns them.
    pub fn step_host<M: Module>(&mut self, model: M, grads: &BTreeMap<String, Vec<f32>>) -> M {
        self.step_with(model, StepGradients::Host(grads))
    }

    fn step_with<M: Module>(&mut self, model: M, grads: StepGradients) -> M {
        self.step += 1;
        let scale = if self.clip_norm > 0.0 {
            let norm = match grads {
                StepGradients::Autodiff(g) => gradient_norm(&model, g),
                StepGradients::Host(g) => g
                    .values()
                    .flat_map(|v| v.iter())
                    .map(|&x| f64::from(x) * f64::from(x))
                    .sum::<f64>()
                    .sqrt(),
            };
            (self.clip_norm / (norm + 1e-6)).min(1.0)
        } else {
            1.0
        };
        let mut mapper = AdamMapper {
            adam: self,
            grads,
            scale,
            path: PathStack::default(),
        };
        model.map(&mut mapper)
    }

    /// The moments as named tensors (`m.<path>`, `v.<path>`), for checkpoints.
    pub fn state(&self) -> Vec<NamedTensor> {
        let mut out = Vec::new();
        for (path, (m, v)) in &self.moments {
            for (prefix, t) in [("m", m), ("v", v)] {
                out.push(NamedTensor {
                    name: format!("{prefix}.{path}"),
                    shape: t.dims().to_vec(),
                    values: t
                        .clone()
                        .into_data()
                        .try_to_vec::<f32>()
                        .expect("f32 moments"),
                });
            }
        }
        out
    }

    /// Restores moments written by [`Adam::state`].
    pub fn load_state(
        &mut self,
        step: u64,
        tensors: &[NamedTensor],
        device: &Device,
    ) -> anyhow::Result<()> {
        let mut m = BTreeMap::new();
        let mut v = BTreeMap::new();
        for t in tensors {
            let tensor =
                Tensor::<1>::from_data(TensorData::new(t.values.clone(), [t.values.len()]), device);
            if let Some(p) = t.name.strip_prefix("m.") {
                m.insert(p.to_string(), tensor);
            } else if let Some(p) = t.name.strip_prefix("v.") {
                v.insert(p.to_string(), tensor);
            } else {
                anyhow::bail!("optimizer state tensor {:?} is neither m.* nor v.*", t.name);
            }
        }
        self.moments.clear();
        for (path, mt) in m {
            let vt = v
                .remove(&path)
                .ok_or_else(|| anyhow::anyhow!("optimizer state has m.{path} but no v.{path}"))?;
            self.moments.insert(path, (mt, vt));
        }
        self.step = step;
        Ok(())
    }
}

/// The global L2 norm of every parameter's gradient, √Σ‖g‖².
pub fn gradient_norm<M: Module>(model: &M, grads: &Gradients) -> f64 {
    struct SquaredNorm<'a> {
        grads: &'a Gradients,
        sum: f64,
    }
    impl ModuleVisitor for SquaredNorm<'_> {
        fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
            if let Some(g) = param.val().grad(self.grads) {
                let s: f32 = (g.clone() * g).sum().into_scalar();
                self.sum += f64::from(s);
            }
        }
    }
    let mut v = SquaredNorm { grads, sum: 0.0 };
    model.visit(&mut v);
    v.sum.sqrt()
}

/// Where a step's gradients come from.
#[derive(Clone, Copy)]
enum StepGradients<'a> {
    Autodiff(&'a Gradients),
    Host(&'a BTreeMap<String, Vec<f32>>),
}

struct AdamMapper<'a> {
    adam: &'a mut Adam,
    grads: StepGradients<'a>,
    /// The clipping factor of this step's gradients (1 = not clipped).
    scale: f64,
    path: PathStack,
}

impl ModuleMapper for AdamMapper<'_> {
    fn enter_module(&mut self, name: &str, _container_type: &str) {
        self.path.enter(name);
    }

    fn exit_module(&mut self, _name: &str, _container_type: &str) {
        self.path.exit();
    }

    fn map_float<const D: usize>(&mut self, param: Param<Tensor<D>>) -> Param<Tensor<D>> {
        let (id, tensor, mapper) = param.consume();
        let shape = tensor.dims();
        let n = shape.iter().product::<usize>();
        let key = self.path.current();
        let grad = match self.grads {
            StepGradients::Autodiff(g) => tensor.grad(g).map(|g| g.inner().reshape([n])),
            StepGradients::Host(g) => g.get(&key).map(|v| {
                assert_eq!(
                    v.len(),
                    n,
                    "a host gradient for {key} of its parameter's size"
                );
                Tensor::from_data(
                    TensorData::new(v.clone(), [n]),
                    &tensor.clone().inner().device(),
                )
            }),
        };
        let Some(mut g) = grad else {
            return Param::from_mapped_value(id, tensor, mapper);
        };
        let a = &mut *self.adam;
        let mut theta = tensor.inner().reshape([n]);
        if self.scale < 1.0 {
            g = g * self.scale;
        }
        if a.weight_decay > 0.0 {
            if a.decoupled {
                theta = theta * (1.0 - a.learning_rate * a.weight_decay);
            } else {
                g = g + theta.clone() * a.weight_decay;
            }
        }
        let (m, v) = match a.moments.remove(&key) {
            Some((m, v)) => (
                m * a.beta1 + g.clone() * (1.0 - a.beta1),
                v * a.beta2 + g.clone() * g * (1.0 - a.beta2),
            ),
            None => (g.clone() * (1.0 - a.beta1), g.clone() * g * (1.0 - a.beta2)),
        };
        let t = a.step as i32;
        let bias1 = 1.0 - a.beta1.powi(t);
        let bias2 = 1.0 - a.beta2.powi(t);
        let update = (m.clone() / bias1) / ((v.clone() / bias2).sqrt() + a.epsilon);
        let theta = theta - update * a.learning_rate;
        a.moments.insert(key, (m, v));
        let theta = Tensor::from_inner(theta.reshape(shape)).require_grad();
        Param::from_mapped_value(id, theta, mapper)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::checkpoint::weights;
    use burn::nn::Linear;

    fn linear(values: Vec<f32>, device: &Device) -> Linear {
        Linear {
            weight: Param::from_tensor(Tensor::from_data(TensorData::new(values, [2, 1]), device)),
            bias: None,
        }
    }

    /// Adam's first step moves each weight by lr · g / (|g| + ε) ≈ lr · sign(g).
    #[test]
    fn first_step_moves_by_the_learning_rate_against_the_gradient() {
        let device = Device::flex().autodiff();
        let lin = linear(vec![1.0, -2.0], &device);
        // loss = 3·w0 − 0.5·w1, so the gradient is (3, −0.5).
        let x = Tensor::<2>::from_data(TensorData::new(vec![3.0f32, -0.5], [1, 2]), &device);
        let grads = lin.forward(x).sum().backward();
        let mut adam = Adam::new(0.1, 0.0);
        let lin = adam.step(lin, &grads);
        let w = weights::collect(&lin)[0].values.clone();
        assert!(
            (w[0] - 0.9).abs() < 1e-6 && (w[1] - -1.9).abs() < 1e-6,
            "{w:?}"
        );
        let state = adam.state();
        assert_eq!(
            state.iter().map(|t| t.name.as_str()).collect::<Vec<_>>(),
            ["m.weight", "v.weight"]
        );
        // The state restores into a fresh optimizer and gives the same next step.
        let mut again = Adam::new(0.1, 0.0);
        again.load_state(adam.step, &state, &device).unwrap();
        let x = Tensor::<2>::from_data(TensorData::new(vec![1.0f32, 1.0], [1, 2]), &device);
        let grads = lin.forward(x.clone()).sum().backward();
        let a = weights::collect(&adam.step(lin.clone(), &grads))[0]
            .values
            .clone();
        let grads = lin.forward(x).sum().backward();
        let b = weights::collect(&again.step(lin, &grads))[0].values.clone();
        assert_eq!(a, b);
    }

    /// Clipping: the gradient (3, −4) has norm 5; clipped to 1 it is
    /// (0.6, −0.8), and Adam's first step is lr · sign(g) either way, so the
    /// second step (whose moments carry the clipped first) tells them apart.
    #[test]
    fn gradient_norm_and_clipping_by_hand() {
        let device = Device::flex().autodiff();
        let lin = linear(vec![0.0, 0.0], &device);
        let x = Tensor::<2>::from_data(TensorData::new(vec![3.0f32, -4.0], [1, 2]), &device);
        let grads = lin.forward(x.clone()).sum().backward();
        assert!((gradient_norm(&lin, &grads) - 5.0).abs() < 1e-6);
        // Two steps with the same gradient g: m₂ = (0.9·0.1 + 0.1)·g·s = 0.19 g s,
        // v₂ = (0.999·0.001 + 0.001)·g²s² = 0.001999 g² s², bias-corrected by
        // 1 − 0.9² = 0.19 and 1 − 0.999² = 0.001999: the update is sign(g) again
        // whatever s; so compare the moments, which do carry the scale s.
        let mut clipped = Adam {
            clip_norm: 1.0,
            ..Adam::new(0.1, 0.0)
        };
        let _ = clipped.step(lin.clone(), &grads);
        let m = clipped.state()[0].values.clone();
        // m₁ = 0.1 · g · s with s = 1 / (5 + 1e-6).
        let s = 1.0 / (5.0 + 1e-6);
        for (got, g) in m.iter().zip([3.0f64, -4.0]) {
            assert!((f64::from(*got) - 0.1 * g * s).abs() < 1e-6, "{m:?}");
        }
        // Under the threshold nothing changes: m₁ = 0.1 · g.
        let mut loose = Adam {
            clip_norm: 10.0,
            ..Adam::new(0.1, 0.0)
        };
        let _ = loose.step(lin, &grads);
        let m = loose.state()[0].values.clone();
        assert!(
            (m[0] - 0.3).abs() < 1e-6 && (m[1] + 0.4).abs() < 1e-6,
            "{m:?}"
        );
    }

    /// AdamW shrinks the weight by lr · λ before the update; Adam adds λ·θ to
    /// the gradient instead (here it flips the sign of a small gradient).
    #[test]
    fn adamw_decouples_the_weight_decay() {
        let device = Device::flex().autodiff();
        let lin = linear(vec![2.0, 2.0], &device);
        // Gradient (0.1, 0.1); λ = 0.5: Adam's gradient becomes 0.1 + 1 = 1.1.
        let x = Tensor::<2>::from_data(TensorData::new(vec![0.1f32, 0.1], [1, 2]), &device);
        let grads = lin.forward(x).sum().backward();
        let mut adamw = Adam {
            decoupled: true,
            ..Adam::new(0.1, 0.5)
        };
        let w = weights::collect(&adamw.step(lin.clone(), &grads))[0]
            .values
            .clone();
        // θ (1 − 0.1 · 0.5) − 0.1 · sign(g) = 2 · 0.95 − 0.1 = 1.8.
        assert!((w[0] - 1.8).abs() < 1e-5, "{w:?}");
        let m = adamw.state()[0].values.clone();
        assert!((m[0] - 0.01).abs() < 1e-7, "the moment sees g alone: {m:?}");
        let mut adam = Adam::new(0.1, 0.5);
        let w = weights::collect(&adam.step(lin, &grads))[0].values.clone();
        assert!((w[0] - 1.9).abs() < 1e-5, "{w:?}");
        let m = adam.state()[0].values.clone();
        assert!((m[0] - 0.11).abs() < 1e-6, "the moment sees g + λθ: {m:?}");
    }
}
