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
    moments: BTreeMap<String, Moments>,
}

/// A parameter's first and second moments, where its gradients are: on the
/// device for autodiff steps, on the host for fused ones (so that a fused
/// step reads and writes each value once, in one loop, instead of a dozen
/// tensor operations each allocating a parameter-sized buffer).
#[derive(Debug, Clone)]
enum Moments {
    /// Boxed: a tensor handle is large beside a vector.
    Device(Box<(Tensor<1>, Tensor<1>)>),
    Host(Vec<f32>, Vec<f32>),
}

impl Moments {
    fn on_device(self, device: &Device) -> (Tensor<1>, Tensor<1>) {
        match self {
            Moments::Device(mv) => *mv,
            Moments::Host(m, v) => {
                let n = m.len();
                (
                    Tensor::from_data(TensorData::new(m, [n]), device),
                    Tensor::from_data(TensorData::new(v, [n]), device),
                )
            }
        }
    }

    fn on_host(self) -> (Vec<f32>, Vec<f32>) {
        match self {
            Moments::Host(m, v) => (m, v),
            Moments::Device(mv) => (host(mv.0), host(mv.1)),
        }
    }
}

fn host(t: Tensor<1>) -> Vec<f32> {
    t.into_data().try_to_vec::<f32>().expect("f32 values")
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
    /// path, flattened), as the fused passes (`models::ecc::fused`, `models::gcn_gru::fused`) return them.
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
        for (path, moments) in &self.moments {
            let (m, v) = moments.clone().on_host();
            for (prefix, values) in [("m", m), ("v", v)] {
                out.push(NamedTensor {
                    name: format!("{prefix}.{path}"),
                    shape: vec![values.len()],
                    values,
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
            self.moments
                .insert(path, Moments::Device(Box::new((mt, vt))));
        }
        self.step = step;
        Ok(())
    }
}

/// What a checkpoint keeps of Adam: its step count and its moments.
impl crate::checkpoint::OptimizerState for Adam {
    fn steps(&self) -> u64 {
        self.step
    }

    fn tensors(&self) -> Vec<NamedTensor> {
        self.state()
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

impl AdamMapper<'_> {
    /// The Adam update of the parameter `key` (flattened `theta`) from a host
    /// gradient: the tensor path's arithmetic, in f32 and in the same order,
    /// in one loop.
    fn host_update(&mut self, key: String, theta: Tensor<1>, grad: &[f32]) -> Tensor<1> {
        let a = &mut *self.adam;
        let device = theta.device();
        let mut theta = host(theta);
        let n = theta.len();
        let (mut m, mut v) = a
            .moments
            .remove(&key)
            .map_or_else(|| (vec![0.0; n], vec![0.0; n]), Moments::on_host);
        // As the tensor path's shapes would: the loop below must not stop short.
        assert!(
            m.len() == n && v.len() == n,
            "moments for {key} of its parameter's size"
        );
        let t = a.step as i32;
        let f = |x: f64| x as f32;
        let (b1, b2, lr, eps) = (f(a.beta1), f(a.beta2), f(a.learning_rate), f(a.epsilon));
        let (bias1, bias2) = (f(1.0 - a.beta1.powi(t)), f(1.0 - a.beta2.powi(t)));
        let (one_b1, one_b2) = (f(1.0 - a.beta1), f(1.0 - a.beta2));
        // The options as factors that are exact no-ops when off (x·1 and
        // x + 0 round to x), so the loop has no branch and vectorises.
        let scale = if self.scale < 1.0 { f(self.scale) } else { 1.0 };
        let (decay, shrink) = match (a.weight_decay > 0.0, a.decoupled) {
            (false, _) => (0.0, 1.0),
            (true, false) => (f(a.weight_decay), 1.0),
            (true, true) => (0.0, f(1.0 - a.learning_rate * a.weight_decay)),
        };
        for (((theta, m), v), &g) in theta.iter_mut().zip(&mut m).zip(&mut v).zip(grad) {
            *theta *= shrink;
            let g = g * scale + *theta * decay;
            *m = *m * b1 + g * one_b1;
            *v = *v * b2 + g * g * one_b2;
            let update = (*m / bias1) / ((*v / bias2).sqrt() + eps);
            *theta -= update * lr;
        }
        a.moments.insert(key, Moments::Host(m, v));
        Tensor::from_data(TensorData::new(theta, [n]), &device)
    }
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
            StepGradients::Host(g) => {
                let Some(grad) = g.get(&key) else {
                    return Param::from_mapped_value(id, tensor, mapper);
                };
                assert_eq!(
                    grad.len(),
                    n,
                    "a host gradient for {key} of its parameter's size"
                );
                let theta = self.host_update(key, tensor.clone().inner().reshape([n]), grad);
                return Param::from_mapped_value(
                    id,
                    Tensor::from_inner(theta.reshape(shape)).require_grad(),
                    mapper,
                );
            }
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
        let device = theta.device();
        let (m, v) = match a.moments.remove(&key).map(|m| m.on_device(&device)) {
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
        a.moments.insert(key, Moments::Device(Box::new((m, v))));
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

    /// A fused step's update (host gradients, one loop) is the tensor path's:
    /// the same weights and moments over three steps, with each option on.
    #[test]
    fn host_steps_equal_tensor_steps() {
        let device = Device::flex().autodiff();
        let x = Tensor::<2>::from_data(TensorData::new(vec![3.0f32, -4.0], [1, 2]), &device);
        for (decay, decoupled, clip) in [(0.0, false, 0.0), (0.1, false, 1.0), (0.1, true, 0.0)] {
            let new = || Adam {
                decoupled,
                clip_norm: clip,
                ..Adam::new(0.05, decay)
            };
            let (mut tensor, mut host) = (new(), new());
            let (mut a, mut b) = (
                linear(vec![1.0, -2.0], &device),
                linear(vec![1.0, -2.0], &device),
            );
            for _ in 0..3 {
                let grads = a.forward(x.clone()).sum().backward();
                a = tensor.step(a, &grads);
                let g = b.forward(x.clone()).sum().backward();
                let g = b
                    .weight
                    .val()
                    .grad(&g)
                    .unwrap()
                    .into_data()
                    .try_to_vec::<f32>()
                    .unwrap();
                b = host.step_host(b, &BTreeMap::from([("weight".to_string(), g)]));
            }
            let (wa, wb) = (weights::collect(&a), weights::collect(&b));
            for (p, q) in wa[0].values.iter().zip(&wb[0].values) {
                assert!(
                    (p - q).abs() <= 1e-6 * p.abs().max(1.0),
                    "{decay} {decoupled} {clip}: {p} vs {q}"
                );
            }
            for (p, q) in tensor.state().iter().zip(host.state()) {
                assert_eq!(p.name, q.name);
                for (u, v) in p.values.iter().zip(&q.values) {
                    assert!(
                        (u - v).abs() <= 1e-6 * u.abs().max(1e-3),
                        "{}: {u} vs {v}",
                        p.name
                    );
                }
            }
        }
    }
}
