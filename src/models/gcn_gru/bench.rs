//! `--case gcn-gru`: the industrial seed's GCN-GRU, its training windows per
//! second and its per-frame answer through the tracker.

use std::fs::File;
use std::path::PathBuf;
use std::time::Instant;

use anyhow::Result;
use burn::module::Module;
use serde_json::json;

use crate::config::Config;
use crate::config::ModelKind;
use crate::data::{self, LabelPolicy};
use crate::device;
use crate::device::peak_rss_mb;
use crate::models::gcn_gru::config::FAMILY;
use crate::models::gcn_gru::learner::GcnGruLearner;
use crate::train::Learner;
use crate::train::bench::{BenchOptions, Quantiles, round, scratch_dir};

/// The industrial seed's GCN-GRU (configs/gcn_gru.toml's architecture): training
/// windows per second, and the time to answer a frame from every robot's view as
/// `hoi infer` does on a stream. (No PyTorch reference prints ratios to
/// this line: `scripts/bench-gcn-gru.sh` sets them side by side.)
pub(super) fn run(opts: &BenchOptions, _references: &[serde_json::Value]) -> Result<()> {
    use crate::synth::factory::{self, FactoryOptions};

    let graphs = match &opts.data {
        Some(p) => data::load(p, LabelPolicy::Required, None, data::Limits::default())?.graphs,
        None => factory::factory(&FactoryOptions {
            sequences: opts.sequences,
            ..FactoryOptions::default()
        }),
    };
    let file = opts
        .data
        .clone()
        .unwrap_or_else(|| PathBuf::from("<synth>"));
    // Every window trains, through a file and `hoi train`'s own learner and
    // epoch loop (no copy of either here).
    let mut config = Config {
        model: ModelKind::of_family(FAMILY.name),
        ..Config::default()
    };
    config.data.anchor = factory::PERSON.into();
    (config.data.val_fraction, config.data.test_fraction) = (0.0, 0.0);
    config.train.batch_size = 64;
    config.train.learning_rate = 1e-3;
    // The learner picks its training path by the config's device: on
    // `--device wgpu` burn's autodiff on the GPU, not the CPU's fused step.
    config.train.device = opts.device;
    let dir = scratch_dir("gcn-gru")?;
    config.data.path = Some(dir.join("sequences.csv"));
    let learner = (|| {
        data::write_canonical(File::create(dir.join("sequences.csv"))?, &graphs)?;
        GcnGruLearner::new(config)
    })();
    let _ = std::fs::remove_dir_all(&dir);
    let learner = learner?;
    let (architecture, objects, labels) = learner.card_base();
    let arch: crate::models::gcn_gru::network::GcnGruArchitecture =
        architecture.parse("gcn-gru")?;
    let device = device::select(opts.device)?;
    let ad = device.clone().autodiff();
    let (net, epoch_s) = crate::train::time_epochs(&learner, opts.epochs, &ad)?;
    let epoch = Quantiles::new(epoch_s).at(0.5);

    // Per-frame latency through the tracker, with a checkpoint-free model.
    let net = net.valid();
    let mut frame_us = Vec::new();
    let model = crate::models::gcn_gru::predict::GcnGruModel::from_parts(
        learner.config().clone(),
        arch.clone(),
        objects.clone(),
        labels.clone(),
        net,
        device.clone(),
        opts.device,
    )?;
    let mut tracker = crate::models::gcn_gru::predict::Tracker::new(&model);
    let mut answers = 0usize;
    for g in graphs.iter().take(20_000) {
        let t = Instant::now();
        let out = tracker.push(g.clone(), &file)?;
        if !out.is_empty() {
            frame_us.push(t.elapsed().as_secs_f64() * 1e6);
            answers += out.len();
        }
    }
    let frames = frame_us.len();
    let frame_us = Quantiles::new(frame_us);
    let line = json!({
        "impl": "hoi",
        "device": format!("{:?}", opts.device).to_lowercase(),
        "case": "gcn-gru-seed",
        "threads": crate::device::threads(),
        "sequences": learner.samples().train.len(),
        "robots": arch.robots.len(),
        "train_windows": learner.train_len(),
        "batch": learner.config().train.batch_size,
        "epochs_timed": opts.epochs,
        "training": crate::train::bench::training_path(learner.trains_fused()),
        "train_epoch_s": round(epoch, 3),
        "train_windows_per_s": (learner.train_len() as f64 / epoch).round(),
        "frames_answered": frames,
        "answers_per_frame": round(answers as f64 / frames.max(1) as f64, 2),
        "frame_us_p50": round(frame_us.at(0.5), 1),
        "frame_us_p99": round(frame_us.at(0.99), 1),
        "peak_rss_mb": peak_rss_mb().map(|v| round(v, 1)),
    });
    println!("{line}");
    Ok(())
}
