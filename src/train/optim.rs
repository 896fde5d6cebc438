//! Adam (Kingma & Ba), with PyTorch's semantics (L2 weight decay added to the
//! gradient), and its state addressed by parameter *path*.
//!
//! Why not `burn::optim::Adam`: its state is keyed by `ParamId`, which a model
//! rebuilt from a checkpoint does not keep, and its record loader rebuilds state on
//! `Device::default()` (wgpu in a build with wgpu enabled). Keying by path lets the
//! state live in the same safetensors checkpoint as the weights, so `--resume`
//! continues exactly where an uninterrupted run would be.

use std::collections::BTreeMap;

use burn::module::{Module, ModuleMapper, Param};
use burn::tensor::{Device, Gradients, Tensor, TensorData};

use crate::checkpoint::weights::{NamedTensor, PathStack};

#[derive(Debug, Clone)]
pub struct Adam {
    pub learning_rate: f64,
    pub weight_decay: f64,
    pub beta1: f64,
    pub beta2: f64,
    pub epsilon: f64,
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
            step: 0,
            moments: BTreeMap::new(),
        }
    }

    /// One update of every parameter that has a gradient.
    pub fn step<M: Module>(&mut self, model: M, grads: &Gradients) -> M {
        self.step += 1;
        let mut mapper = AdamMapper {
            adam: self,
            grads,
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

struct AdamMapper<'a> {
    adam: &'a mut Adam,
    grads: &'a Gradients,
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
        let Some(grad) = tensor.grad(self.grads) else {
            return Param::from_mapped_value(id, tensor, mapper);
        };
        let a = &mut *self.adam;
        let shape = tensor.dims();
        let n = shape.iter().product::<usize>();
        let theta = tensor.inner().reshape([n]);
        let mut g = grad.inner().reshape([n]);
        if a.weight_decay > 0.0 {
            g = g + theta.clone() * a.weight_decay;
        }
        let key = self.path.current();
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
}
