//! `--case ecc`: the seed's ECC on `synth homecare` data, its training epoch
//! and its three inference paths (tensor, host, fused), comparable with the
//! PyTorch references' JSON lines.

use std::fs::File;
use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context, Result};
use burn::module::Module;
use serde_json::json;

use crate::config::Config;
use crate::data::{self, LabelPolicy};
use crate::device::peak_rss_mb;
use crate::models::ecc::learner::EccLearner;
use crate::models::ecc::predict;
use crate::report;
use crate::train::bench::{BenchOptions, Quantiles, round, scratch_dir, training_path};
use crate::train::{Learner, Part};
use crate::{device, synth};

/// The seed's ECC on `synth homecare` data (or `--data`): training, the
/// tensor path and the host path, as one JSON line.
pub(super) fn run(opts: &BenchOptions, references: &[serde_json::Value]) -> Result<()> {
    let learner = ecc_learner(opts)?;
    let test = learner.test_graphs();
    let device = device::select(opts.device)?;
    let base_rss = peak_rss_mb();

    // Training: seconds per epoch, the median of `epochs`.
    let ad = device.clone().autodiff();
    let (net, epoch_s) = crate::train::time_epochs(&learner, opts.epochs, &ad)?;
    let train_epoch_s = Quantiles::new(epoch_s).at(0.5);
    let net = net.valid();
    let logits = learner.logits_of(&net, Part::Test, &device);
    let test_acc = logits
        .iter()
        .zip(test)
        .filter(|(p, g)| Some(report::argmax(p)) == g.label)
        .count() as f64
        / test.len().max(1) as f64;
    let (lat, gps) = tensor_path(&net, test, opts.calls, &device);
    let arch = learner.arch();
    let host = host_path(arch, &net, test, &logits, opts.calls)?;
    let fused = fused_path(arch, &net, test, &logits)?;

    let line = json!({
        "impl": "hoi",
        "device": format!("{:?}", opts.device).to_lowercase(),
        "case": "ecc-seed",
        "data_sha256": opts.data.as_deref().map(crate::train::bench::file_sha256).transpose()?,
        "threads": crate::device::threads(),
        "train_graphs": learner.train_len(),
        "test_graphs": test.len(),
        "epochs_timed": opts.epochs,
        "training": training_path(learner.trains_fused()),
        "batch": opts.batch,
        "train_epoch_s": round(train_epoch_s, 4),
        "train_100_epochs_s_est": round(train_epoch_s * 100.0, 1),
        "test_acc_after_timed_epochs": round(test_acc, 4),
        "infer_us_p50": round(lat.at(0.5), 1),
        "infer_us_p99": round(lat.at(0.99), 1),
        "batched_graphs_per_s": gps.round(),
        "host_infer_us_p50": round(host.latency.at(0.5), 2),
        "host_infer_us_p99": round(host.latency.at(0.99), 2),
        "host_graphs_per_s": host.graphs_per_s.round(),
        "host_threads": host.threads,
        "host_agrees_with_tensor_path": round(host.agreement, 4),
        "fused_graphs_per_s": fused.graphs_per_s.round(),
        "fused_agrees_with_tensor_path": round(fused.agreement, 4),
        "peak_rss_mb": peak_rss_mb().map(|v| round(v, 1)),
        "rss_before_mb": base_rss.map(|v| round(v, 1)),
    });
    println!("{line}");
    for reference in references {
        let f = |k: &str| reference.get(k).and_then(serde_json::Value::as_f64);
        let epoch = f("train_s").zip(f("epochs")).map(|(s, e)| s / e);
        let name = reference["impl"].as_str().unwrap_or("the reference");
        let host_p50 = host.latency.at(0.5);
        println!(
            "{}",
            json!({
                "impl": format!("ratio hoi vs {name} (>1 = hoi faster)"),
                "train_epoch_speedup": epoch.map(|p| round(p / train_epoch_s, 2)),
                "infer_p50_speedup": f("infer_us_p50").map(|p| round(p / lat.at(0.5), 2)),
                "batched_throughput_ratio": f("batched_graphs_per_s").map(|p| round(gps / p, 2)),
                "host_infer_p50_speedup": f("infer_us_p50").map(|p| round(p / host_p50, 2)),
                "host_throughput_ratio": f("batched_graphs_per_s").map(|p| round(host.graphs_per_s / p, 2)),
                "fused_throughput_ratio": f("batched_graphs_per_s").map(|p| round(fused.graphs_per_s / p, 2)),
                "peak_rss_ratio": f("peak_rss_mb").zip(peak_rss_mb()).map(|(p, h)| round(p / h, 2)),
            })
        );
    }
    Ok(())
}

/// The ECC learner of the benchmark: the first `--train` graphs train, the
/// rest answer, through files and `hoi train`'s own learner (no copy of its
/// data preparation here).
fn ecc_learner(opts: &BenchOptions) -> Result<EccLearner> {
    let graphs = match &opts.data {
        Some(p) => data::load(p, LabelPolicy::Required, None, data::Limits::default())?.graphs,
        None => synth::homecare(1000, 0),
    };
    let file = opts
        .data
        .clone()
        .unwrap_or_else(|| PathBuf::from("<synth>"));
    if graphs.len() < 2 {
        anyhow::bail!(
            "{}: {} graph(s): the benchmark needs at least 2 (one to train on, one to answer)",
            file.display(),
            graphs.len()
        );
    }
    let n_train = opts.train.min(graphs.len() - 1);
    if n_train < opts.train || graphs.len() - n_train < 100 {
        eprintln!(
            "warning: --train {} on {} graphs leaves {} to answer: inference figures from so few graphs are noisy (use more data or a smaller --train)",
            opts.train,
            graphs.len(),
            graphs.len() - n_train
        );
    }
    let dir = scratch_dir("ecc")?;
    let mut config = Config::default();
    config.data.path = Some(dir.join("train.csv"));
    config.data.test_path = Some(dir.join("test.csv"));
    (config.data.val_fraction, config.data.test_fraction) = (0.0, 0.0);
    (config.data.min_nodes, config.data.max_nodes) = (1, 1024);
    config.train.batch_size = opts.batch;
    config.train.learning_rate = 1e-3;
    // The learner picks its training path by the config's device: on
    // `--device wgpu` burn's autodiff on the GPU, not the CPU's fused step.
    config.train.device = opts.device;
    let learner = (|| {
        data::write_canonical(File::create(dir.join("train.csv"))?, &graphs[..n_train])?;
        data::write_canonical(File::create(dir.join("test.csv"))?, &graphs[n_train..])?;
        EccLearner::new(config, None)
    })();
    let _ = std::fs::remove_dir_all(&dir);
    learner
}

/// The tensor path: single-graph latency (µs, one graph a call, as a robot
/// calls it) and batched throughput (the whole set in one call, 5 times).
fn tensor_path(
    net: &crate::models::ecc::network::EccNet,
    test: &[crate::models::scene::encoding::EncodedGraph],
    calls: usize,
    device: &burn::tensor::Device,
) -> (Quantiles, f64) {
    let mut lat = Vec::new();
    for g in test.iter().cycle().take(calls) {
        let t = Instant::now();
        let logits = predict::logits(net, std::slice::from_ref(g), false, device);
        let _ = report::softmax(&logits[0], 1.0);
        lat.push(t.elapsed().as_secs_f64() * 1e6);
    }
    let t = Instant::now();
    // 5 passes: through burn a pass takes about ten times the fused pass's.
    for _ in 0..5 {
        let logits = predict::logits_batched(net, test, false, device, test.len());
        let _: Vec<Vec<f32>> = logits.iter().map(|l| report::softmax(l, 1.0)).collect();
    }
    let gps = 5.0 * test.len() as f64 / t.elapsed().as_secs_f64();
    (Quantiles::new(lat), gps)
}

/// Passes over the test set for a batched throughput (about 0.2 s on the
/// seed's 2000 test graphs): 5 were too short to hold still on a shared
/// 2-core machine.
const PASSES: usize = 25;

/// What the host path (`models::ecc::host`) measured.
struct HostFigures {
    /// µs per graph, one graph a call, no allocation.
    latency: Quantiles,
    /// On every core, one workspace per thread.
    graphs_per_s: f64,
    threads: usize,
    /// The share of test graphs where its answer is the tensor path's.
    agreement: f64,
}

fn host_path(
    arch: &crate::models::ecc::network::EccArchitecture,
    net: &crate::models::ecc::network::EccNet,
    test: &[crate::models::scene::encoding::EncodedGraph],
    tensor_logits: &[Vec<f32>],
    calls: usize,
) -> Result<HostFigures> {
    let host = crate::models::ecc::host::HostEcc::new(
        arch,
        false,
        &crate::checkpoint::weights::collect(net),
    )?
    .context("one-Linear edge network")?;
    let mut ws = host.workspace(1024);
    let mut out = vec![0f32; host.classes()];
    let mut lat = Vec::new();
    for g in test.iter().cycle().take(calls.max(1) * 4) {
        let t = Instant::now();
        host.probabilities(g, &mut ws, &mut out);
        lat.push(t.elapsed().as_secs_f64() * 1e6);
    }
    let agree = test
        .iter()
        .zip(tensor_logits)
        .filter(|(g, l)| {
            host.probabilities(g, &mut ws, &mut out);
            report::argmax(&out) == report::argmax(l)
        })
        .count();
    let threads = crate::models::fused_ops::cores();
    let t = Instant::now();
    std::thread::scope(|s| {
        for part in test.chunks(test.len().div_ceil(threads)) {
            let host = &host;
            s.spawn(move || {
                let mut ws = host.workspace(1024);
                let mut out = vec![0f32; host.classes()];
                for _ in 0..PASSES {
                    for g in part {
                        host.probabilities(g, &mut ws, &mut out);
                    }
                }
            });
        }
    });
    Ok(HostFigures {
        latency: Quantiles::new(lat),
        graphs_per_s: (PASSES * test.len()) as f64 / t.elapsed().as_secs_f64(),
        threads,
        agreement: agree as f64 / test.len().max(1) as f64,
    })
}

/// What the fused pass (`models::ecc::fused`) measured on the whole test set
/// at once, on every core: what `hoi eval` and a batch through `hoi infer`
/// run on the CPU.
struct FusedFigures {
    graphs_per_s: f64,
    /// The share of test graphs where its answer is the tensor path's.
    agreement: f64,
}

fn fused_path(
    arch: &crate::models::ecc::network::EccArchitecture,
    net: &crate::models::ecc::network::EccNet,
    test: &[crate::models::scene::encoding::EncodedGraph],
    tensor_logits: &[Vec<f32>],
) -> Result<FusedFigures> {
    let weights = crate::models::ecc::fused::FusedEcc::new(
        arch,
        &crate::checkpoint::weights::collect(net),
        false,
    )?;
    let logits = predict::fused_logits(&weights, test);
    let agree = logits
        .iter()
        .zip(tensor_logits)
        .filter(|(a, b)| report::argmax(a) == report::argmax(b))
        .count();
    let t = Instant::now();
    for _ in 0..PASSES {
        let logits = predict::fused_logits(&weights, test);
        let _: Vec<Vec<f32>> = logits.iter().map(|l| report::softmax(l, 1.0)).collect();
    }
    Ok(FusedFigures {
        graphs_per_s: (PASSES * test.len()) as f64 / t.elapsed().as_secs_f64(),
        agreement: agree as f64 / test.len().max(1) as f64,
    })
}
