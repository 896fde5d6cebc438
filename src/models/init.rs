//! What every network's constructor shares: size checks that run before any
//! allocation (a checkpoint's card is held against its tensors with them), and
//! PyTorch's default initialisations drawn on the host from a seeded RNG, so
//! that one seed gives the same weights on every backend.

use anyhow::Result;
use burn::module::Param;
use burn::nn::Linear;
use burn::tensor::{Device, Tensor, TensorData};
use rand::Rng;
use rand_chacha::ChaCha8Rng;

/// The largest size any one dimension of a network may have (2^20): far above
/// any real model, far below what would overflow a count of its parameters.
pub(crate) const MAX_DIM: usize = 1 << 20;

/// Checks that sizes, and every entry of the lists of sizes, are in
/// 1..=MAX_DIM, naming the first that is not.
pub(crate) fn check_dims(sizes: &[(&str, usize)], lists: &[(&str, &[usize])]) -> Result<()> {
    let entries = lists
        .iter()
        .flat_map(|&(name, v)| v.iter().map(move |&d| (name, d)));
    for (name, d) in sizes.iter().copied().chain(entries) {
        if !(1..=MAX_DIM).contains(&d) {
            anyhow::bail!("{name} = {d}: expected 1..={MAX_DIM}");
        }
    }
    Ok(())
}

/// Dropout must be a probability below 1 (burn's `Dropout` panics otherwise).
pub(crate) fn check_dropout(name: &str, p: f64) -> Result<()> {
    if !(0.0..1.0).contains(&p) {
        anyhow::bail!("{name} = {p}: expected 0 <= value < 1");
    }
    Ok(())
}

/// Parameters of a Linear [din → dout] with bias.
pub(crate) fn linear_parameters(din: usize, dout: usize) -> u128 {
    (din as u128) * (dout as u128) + dout as u128
}

pub(crate) fn param<const D: usize>(
    values: Vec<f32>,
    shape: [usize; D],
    device: &Device,
) -> Param<Tensor<D>> {
    Param::from_tensor(Tensor::from_data(TensorData::new(values, shape), device))
}

/// PyTorch's `nn.Linear` default: weight and bias uniform in ±1/√fan_in.
pub(crate) fn linear(rng: &mut ChaCha8Rng, din: usize, dout: usize, device: &Device) -> Linear {
    linear_bounded(rng, din, dout, 1.0 / (din as f32).sqrt(), device)
}

/// A Linear [din → dout] with weight, then bias, uniform in ±`bound`.
pub(crate) fn linear_bounded(
    rng: &mut ChaCha8Rng,
    din: usize,
    dout: usize,
    bound: f32,
    device: &Device,
) -> Linear {
    Linear {
        weight: param(uniform(rng, din * dout, bound), [din, dout], device),
        bias: Some(param(uniform(rng, dout, bound), [dout], device)),
    }
}

pub(crate) fn uniform(rng: &mut ChaCha8Rng, n: usize, bound: f32) -> Vec<f32> {
    (0..n).map(|_| rng.random_range(-bound..bound)).collect()
}

/// Standard normal by Box–Muller (PyTorch's `nn.Embedding` default).
pub(crate) fn normal(rng: &mut ChaCha8Rng, n: usize) -> Vec<f32> {
    (0..n)
        .map(|_| {
            let u1: f64 = rng.random_range(f64::EPSILON..1.0);
            let u2: f64 = rng.random();
            ((-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()) as f32
        })
        .collect()
}
