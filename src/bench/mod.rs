//! `hoi bench`: the seed's ECC architecture on `synth homecare` data, measured the
//! way the PyTorch Geometric reference (`scripts/bench/pyg_ecc.py`) measures it, so
//! that the two print comparable JSON lines. With `--compare FILE` (the reference's
//! JSON line) it also prints the ratios, which travel between machines better than
//! the absolute numbers.

use std::fs::File;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use burn::module::Module;
use serde_json::json;

use crate::config::{Backend, Config};
use crate::data::{self, LabelPolicy};
use crate::models::ecc::config::EccConfig;
use crate::models::ecc::learner::EccLearner;
use crate::models::ecc::predict;
use crate::models::gcn_gru::learner::GcnGruLearner;
use crate::report;
use crate::train::{Learner, Part};
use crate::{device, synth};

/// What `hoi bench` is asked for (its flags, in `cli/bench.rs`); every
/// count is at least 1.
#[derive(Debug, Clone)]
pub struct BenchOptions {
    /// Canonical CSV to measure on [default: `synth homecare`, seed 0].
    pub data: Option<PathBuf>,
    /// Training graphs (the rest are the test / inference set).
    pub train: usize,
    pub epochs: usize,
    pub batch: usize,
    /// Single-graph inference calls to time.
    pub calls: usize,
    pub device: Backend,
    /// JSON lines of PyTorch references, to print hoi's ratios to.
    pub compare: Vec<PathBuf>,
    pub case: BenchCase,
    /// Sequences to generate for the gcn-gru case.
    pub sequences: usize,
    /// Fleet sizes of the robots case (2 to 32 each).
    pub fleet: Vec<usize>,
    pub fleet_mode: FleetMode,
}

/// How the robots case's fleet connects (`--fleet-mode`'s help says how;
/// its values carry no doc comment, which clap would add to the help).
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum FleetMode {
    Peer,
    Router,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum BenchCase {
    Ecc,
    GcnGru,
    /// 2-5 `hoi robot` processes on loopback: publish-to-consensus latency.
    Robots,
    /// `hoi infer --input -` through a real pipe: last byte of a graph in →
    /// its answer out, for each way a graph can end, at 2, 10 and 30 graphs/s.
    Live,
}

/// The JSON line a PyTorch reference printed (`--compare`), read before any
/// measuring so that a wrong path fails at once.
fn read_reference(path: &std::path::Path) -> Result<serde_json::Value> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?;
    serde_json::from_str(text.lines().last().unwrap_or("")).with_context(|| {
        format!(
            "{}: expected the JSON line scripts/bench/pyg_ecc.py or torch_ecc.py prints",
            path.display()
        )
    })
}

pub fn run(opts: &BenchOptions) -> Result<()> {
    // epochs, batch, calls, train and sequences are at least 1 (BenchOptions).
    let references = opts
        .compare
        .iter()
        .map(|p| read_reference(p).and_then(|r| like_with_like(p, &r, opts).map(|()| r)))
        .collect::<Result<Vec<_>>>()?;
    match opts.case {
        BenchCase::GcnGru => gcn_gru(opts),
        BenchCase::Robots => robots(opts),
        BenchCase::Live => live(),
        BenchCase::Ecc => ecc(opts, &references),
    }
}

/// Refuses a reference measured on another thread count, batch or split
/// than this run's: its ratios would compare unlike with unlike. A key the
/// reference does not print is not checked. (The references print no hash
/// of their data file: the same `--data`, or none, is the user's to give.)
fn like_with_like(
    path: &std::path::Path,
    reference: &serde_json::Value,
    opts: &BenchOptions,
) -> Result<()> {
    let threads = crate::device::threads() as u64;
    let test = |key: &str, ours: u64, flag: &str| -> Result<()> {
        match reference.get(key).and_then(serde_json::Value::as_u64) {
            Some(theirs) if theirs != ours => bail!(
                "{}: the reference ran with {key} = {theirs}, this run with {ours}: ratios between them would compare unlike with unlike; pass {flag} {theirs} (or rerun the reference with {ours})",
                path.display()
            ),
            _ => Ok(()),
        }
    };
    test("threads", threads, "--threads")?;
    test("batch", opts.batch as u64, "--batch")?;
    test("train_graphs", opts.train as u64, "--train")
}

/// Sorted measurements and their quantiles.
struct Quantiles(Vec<f64>);

impl Quantiles {
    fn new(mut values: Vec<f64>) -> Self {
        values.sort_by(f64::total_cmp);
        Self(values)
    }

    /// The `q` quantile (nearest rank), NaN when nothing was measured.
    fn at(&self, q: f64) -> f64 {
        let i = ((self.0.len().max(1) as f64 - 1.0) * q).round() as usize;
        self.0.get(i).copied().unwrap_or(f64::NAN)
    }
}

/// The seed's ECC on `synth homecare` data (or `--data`): training, the
/// tensor path and the host path, as one JSON line.
fn ecc(opts: &BenchOptions, references: &[serde_json::Value]) -> Result<()> {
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
        "threads": crate::device::threads(),
        "train_graphs": learner.train_len(),
        "test_graphs": test.len(),
        "epochs_timed": opts.epochs,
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
    config.ecc = EccConfig::default();
    config.train.batch_size = opts.batch;
    config.train.learning_rate = 1e-3;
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

/// The industrial seed's GCN-GRU (configs/gcn_gru.toml's architecture): training
/// windows per second, and the time to answer a frame from every robot's view as
/// `hoi infer` does on a stream.
fn gcn_gru(opts: &BenchOptions) -> Result<()> {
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
    let mut config = Config::default();
    config.model = crate::config::ModelKind::GcnGru;
    config.data.anchor = factory::PERSON.into();
    (config.data.val_fraction, config.data.test_fraction) = (0.0, 0.0);
    config.train.batch_size = 64;
    config.train.learning_rate = 1e-3;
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

/// For 2..=5 robots: a small model trained on generated data, then one
/// `hoi robot` process per robot replaying 2 sequences on loopback at 30 fps;
/// per frame that two or more robots answer, the time from the first (and
/// from the last) robot's publication of its view to the last robot's
/// consensus answer.
fn robots(opts: &BenchOptions) -> Result<()> {
    if !cfg!(feature = "robot") {
        anyhow::bail!("--case robots needs the `robot` feature (on by default)");
    }
    let dir = scratch_dir("robots")?;
    for &n in &opts.fleet {
        let (run, replay) = fleet_run(&dir, n, opts.device)?;
        let outputs = run_fleet(&run, &replay, n, opts.fleet_mode)?;
        // Frames two or more robots answered (a robot answers once it has seen
        // the sequence): first publication to last consensus.
        let frames = frames_answered(&outputs, n)?;
        let shared: Vec<&FrameTimes> = frames.values().filter(|f| f.answers >= 2).collect();
        let answers =
            shared.iter().map(|f| f.answers).sum::<usize>() as f64 / shared.len().max(1) as f64;
        let ms = |from: fn(&FrameTimes) -> u64| {
            Quantiles::new(
                shared
                    .iter()
                    .map(|f| f.answered.saturating_sub(from(f)) as f64 / 1000.0)
                    .collect(),
            )
        };
        // From the first view published, which holds the phase between the
        // robots' clocks, and from the last, which holds messaging and work.
        let (lat, last) = (ms(|f| f.first_sent), ms(|f| f.last_sent));
        println!(
            "{}",
            json!({
                "impl": "hoi",
                "case": "robots-loopback",
                "robots": n,
                "fleet_mode": format!("{:?}", opts.fleet_mode).to_lowercase(),
                "frames_shared": shared.len(),
                "answers_per_frame": round(answers, 2),
                "publish_to_consensus_ms_p50": round(lat.at(0.5), 2),
                "publish_to_consensus_ms_p99": round(lat.at(0.99), 2),
                "last_publish_to_consensus_ms_p50": round(last.at(0.5), 2),
                "last_publish_to_consensus_ms_p99": round(last.at(0.99), 2),
            })
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
    Ok(())
}

/// A one-epoch `n`-robot run trained in `dir`, and a short replay for it.
fn fleet_run(dir: &Path, n: usize, device: Backend) -> Result<(PathBuf, PathBuf)> {
    use crate::synth::factory::{self, FactoryOptions};
    let write = |name: &str, sequences: usize, seed: u64| -> Result<PathBuf> {
        let graphs = factory::factory(&FactoryOptions {
            sequences,
            robots: n,
            seed,
            frame_step: 3,
            ..FactoryOptions::default()
        });
        let mut bytes = Vec::new();
        data::write_canonical(&mut bytes, &graphs)?;
        let file = dir.join(format!("{name}{n}.csv"));
        crate::files::write_data(&file, &bytes)?;
        Ok(file)
    };
    let train = write("train", 16, 0)?;
    let replay = write("replay", 2, 9)?;
    let mut config = crate::config::Config::parse(
        "model = \"gcn-gru\"\n[data]\nanchor = \"person\"\nmin_nodes = 1\ntest_fraction = 0.0\nval_fraction = 0.0\n[sequence]\nhistory = 3\nstride = 3\n[train]\nepochs = 1\nbatch_size = 64\n",
    )?;
    config.data.path = Some(train);
    config.train.device = device;
    let run = dir.join(format!("run{n}"));
    crate::train::train_config(config, &run, true)?;
    Ok((run, replay))
}

/// `n` robot processes on loopback replaying at 30 fps, each connected to the
/// ones before it (peer), or robot 0 a router and the others its clients;
/// their outputs once all have finished.
fn run_fleet(
    run: &Path,
    replay: &Path,
    n: usize,
    mode: FleetMode,
) -> Result<Vec<std::process::Output>> {
    let exe = std::env::current_exe()?;
    let ports = listen_ports(n)?;
    let children: Vec<std::process::Child> = (0..n)
        .map(|i| {
            // A zenoh client gives up at once on a router that is not
            // listening yet: the router is up before the first client starts.
            if mode == FleetMode::Router && i == 1 {
                wait_for_port(ports[0], Duration::from_secs(20));
            }
            let mut c = std::process::Command::new(&exe);
            c.arg("robot")
                .arg("--run")
                .arg(run)
                .args(["--robot", &crate::synth::factory::robot_id(i), "--input"])
                .arg(replay)
                .args([
                    "--fps",
                    "30",
                    "--startup-ms",
                    "20000",
                    "--listen",
                    &format!("tcp/127.0.0.1:{}", ports[i]),
                ]);
            let connect: &[u16] = match mode {
                FleetMode::Peer => &ports[..i],
                FleetMode::Router if i == 0 => &[],
                FleetMode::Router => &ports[..1],
            };
            for p in connect {
                c.args(["--connect", &format!("tcp/127.0.0.1:{p}")]);
            }
            if mode == FleetMode::Router {
                c.args(["--mode", if i == 0 { "router" } else { "client" }]);
            }
            c.stdout(std::process::Stdio::piped())
                .stderr(std::process::Stdio::piped())
                .spawn()
        })
        .collect::<std::io::Result<_>>()?;
    // Drain every robot at once: a full pipe would stall a robot the others
    // wait for. Every robot is waited for before an error is returned.
    let outputs: Vec<std::io::Result<std::process::Output>> = children
        .into_iter()
        .map(|c| std::thread::spawn(move || c.wait_with_output()))
        .collect::<Vec<_>>()
        .into_iter()
        .map(|h| h.join().expect("a waiting thread"))
        .collect();
    Ok(outputs.into_iter().collect::<std::io::Result<_>>()?)
}

/// `n` distinct ports free on loopback, below Linux's ephemeral range
/// (32768 up): a port the OS hands out for `:0` may also become the source
/// port of one of the fleet's own outgoing connections before the robot
/// meant to listen on it starts, which then fails (the likely cause of one
/// failed 16-robot peer run, whose error was not kept).
fn listen_ports(n: usize) -> Result<Vec<u16>> {
    // Two benches at once most likely start 60 ports apart.
    let start = 20_000 + (std::process::id() % 200) as u16 * 60;
    let mut ports = Vec::with_capacity(n);
    for port in (start..32_000).chain(20_000..start) {
        if ports.len() == n {
            break;
        }
        if std::net::TcpListener::bind(("127.0.0.1", port)).is_ok() {
            ports.push(port);
        }
    }
    anyhow::ensure!(ports.len() == n, "{n} free ports below 32000 on loopback");
    Ok(ports)
}

/// Until something listens on 127.0.0.1:`port`, or `limit`.
fn wait_for_port(port: u16, limit: Duration) {
    let start = Instant::now();
    while std::net::TcpStream::connect(("127.0.0.1", port)).is_err() && start.elapsed() < limit {
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// One frame across the fleet (Unix µs).
struct FrameTimes {
    /// The first and the last publication of a view, among the robots
    /// that answered the frame (the others print no line).
    first_sent: u64,
    last_sent: u64,
    /// The last robot's consensus answer.
    answered: u64,
    answers: usize,
}

/// Each (sample, frame) the fleet answered.
type FramesAnswered = std::collections::HashMap<(String, u64), FrameTimes>;

/// The fleet's outputs as [`FramesAnswered`].
fn frames_answered(outputs: &[std::process::Output], n: usize) -> Result<FramesAnswered> {
    let mut frames = std::collections::HashMap::new();
    for (i, out) in outputs.iter().enumerate() {
        if !out.status.success() {
            let err = String::from_utf8_lossy(&out.stderr);
            let last = err.lines().rev().find(|l| !l.trim().is_empty());
            anyhow::bail!(
                "robot {} of the {n}-robot bench failed ({}): {}",
                crate::synth::factory::robot_id(i),
                out.status,
                last.unwrap_or("no message")
            );
        }
        for line in String::from_utf8_lossy(&out.stdout).lines() {
            let v: serde_json::Value = serde_json::from_str(line)?;
            let k = (
                v["sample"].as_str().unwrap_or("").to_string(),
                v["frame"].as_u64().unwrap_or(0),
            );
            let (sent, answered) = (
                v["sent_us"].as_u64().unwrap_or(0),
                v["answered_us"].as_u64().unwrap_or(0),
            );
            let e = frames.entry(k).or_insert(FrameTimes {
                first_sent: u64::MAX,
                last_sent: 0,
                answered: 0,
                answers: 0,
            });
            e.first_sent = e.first_sent.min(sent);
            e.last_sent = e.last_sent.max(sent);
            e.answered = e.answered.max(answered);
            e.answers += 1;
        }
    }
    Ok(frames)
}

/// `--case live`: a small ECC run answering a stream written at a steady
/// rate, one process per (way of ending a graph, rate). The latency of a
/// graph is from the moment its last byte (and its end mark, if any) was
/// written to the pipe to the moment its answer line was read back.
fn live() -> Result<()> {
    let dir = scratch_dir("live")?;
    let run = live_run(&dir)?;
    let (header, blocks) = streamed_graphs()?;
    let ways: [(&str, &[&str], &str); 3] = [
        ("empty line", &[], "\n"),
        ("--graph-timeout-ms 20", &["--graph-timeout-ms", "20"], ""),
        ("the next graph's first row", &[], ""),
    ];
    for (way, extra, end) in ways {
        for rate in [2.0f64, 10.0, 30.0] {
            let n = ((rate * 4.0) as usize).clamp(10, blocks.len());
            let stream = Stream {
                header: &header,
                blocks: &blocks[..n],
                end,
                rate,
            };
            let (written, answered) = stream_to_infer(&run, extra, &stream)?;
            if answered.len() != n {
                anyhow::bail!(
                    "--case live ({way}, {rate}/s): {} answers for {n} graphs",
                    answered.len()
                );
            }
            let ms = Quantiles::new(
                written
                    .iter()
                    .zip(&answered)
                    .map(|(w, a)| a.saturating_duration_since(*w).as_secs_f64() * 1000.0)
                    .collect(),
            );
            println!(
                "{}",
                json!({
                    "impl": "hoi",
                    "case": "live",
                    "graph_ends_by": way,
                    "graphs_per_s": rate,
                    "graphs": n,
                    "answer_latency_ms_p50": round(ms.at(0.5), 3),
                    "answer_latency_ms_p99": round(ms.at(0.99), 3),
                })
            );
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
    Ok(())
}

/// A small two-epoch ECC run in `dir`.
fn live_run(dir: &Path) -> Result<PathBuf> {
    let mut bytes = Vec::new();
    data::write_canonical(&mut bytes, &crate::synth::homecare(40, 0))?;
    let train = dir.join("train.csv");
    crate::files::write_data(&train, &bytes)?;
    let mut config = crate::config::Config::parse(
        "[data]\nval_fraction = 0.0\n[ecc]\nembedding_dim = 16\nwidths = [16, 16]\nfc = [16]\n[train]\nepochs = 2\n",
    )?;
    config.data.path = Some(train);
    let run = dir.join("run");
    crate::train::train_config(config, &run, true)?;
    Ok(run)
}

/// The streamed graphs: the canonical header, and each graph's rows as one
/// block (sample, rows).
fn streamed_graphs() -> Result<(String, Vec<(String, String)>)> {
    let mut text = Vec::new();
    data::write_canonical(&mut text, &crate::synth::homecare(20, 7))?;
    let text = String::from_utf8(text)?;
    let mut lines = text.lines();
    let header = lines.next().unwrap_or_default().to_string();
    let mut blocks: Vec<(String, String)> = Vec::new();
    for l in lines {
        let sample = l.split(',').next().unwrap_or_default().to_string();
        match blocks.last_mut() {
            Some((s, rows)) if *s == sample => {
                rows.push_str(l);
                rows.push('\n');
            }
            _ => blocks.push((sample, format!("{l}\n"))),
        }
    }
    Ok((header, blocks))
}

/// Graphs written at a steady rate, each followed by `end`.
struct Stream<'a> {
    header: &'a str,
    blocks: &'a [(String, String)],
    end: &'a str,
    rate: f64,
}

/// `hoi infer --input -` fed `stream`: when each graph was written and when
/// each answer arrived.
fn stream_to_infer(
    run: &Path,
    extra: &[&str],
    stream: &Stream<'_>,
) -> Result<(Vec<Instant>, Vec<Instant>)> {
    use std::io::{BufRead, Write};
    let mut child = std::process::Command::new(std::env::current_exe()?)
        .args(["infer", "--format", "jsonl", "--input", "-", "--run"])
        .arg(run)
        .args(extra)
        .stdin(std::process::Stdio::piped())
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::null())
        .spawn()?;
    let mut stdin = child.stdin.take().context("a piped stdin")?;
    let out = std::io::BufReader::new(child.stdout.take().context("a piped stdout")?);
    let reader = std::thread::spawn(move || {
        out.lines()
            .map_while(Result::ok)
            .map(|_| Instant::now())
            .collect::<Vec<Instant>>()
    });
    writeln!(stdin, "{}", stream.header)?;
    stdin.flush()?;
    // Let the process load its run first: start-up is not latency.
    std::thread::sleep(Duration::from_millis(500));
    let period = Duration::from_secs_f64(1.0 / stream.rate);
    let mut written = Vec::with_capacity(stream.blocks.len());
    let start = Instant::now();
    for (k, (_, rows)) in stream.blocks.iter().enumerate() {
        let at = start + period * k as u32;
        if let Some(wait) = at.checked_duration_since(Instant::now()) {
            std::thread::sleep(wait);
        }
        stdin.write_all(rows.as_bytes())?;
        stdin.write_all(stream.end.as_bytes())?;
        stdin.flush()?;
        written.push(Instant::now());
    }
    // The last graph waits a period before the input ends, so that
    // without a mark it too is answered only by what follows it.
    std::thread::sleep(period);
    drop(stdin);
    let answered = reader
        .join()
        .map_err(|_| anyhow::anyhow!("a reader thread"))?;
    child.wait()?;
    Ok((written, answered))
}

/// A new folder of this benchmark's own under the temp dir (`create_dir`
/// fails on one that exists), so removing it at the end removes only what
/// the benchmark wrote.
fn scratch_dir(case: &str) -> Result<PathBuf> {
    let dir = std::env::temp_dir().join(format!(
        "hoi-bench-{case}-{}-{}",
        std::process::id(),
        std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_nanos())
    ));
    std::fs::create_dir(&dir).with_context(|| format!("cannot create {}", dir.display()))?;
    Ok(dir)
}

fn round(v: f64, digits: i32) -> f64 {
    let m = 10f64.powi(digits);
    (v * m).round() / m
}

/// Peak resident set size of this process (Linux `VmHWM`), in MB.
pub fn peak_rss_mb() -> Option<f64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kb: f64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb / 1024.0)
}
