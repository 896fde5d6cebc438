//! `--case robots`: `hoi robot` fleets on loopback, publish-to-consensus
//! latency.

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use anyhow::Result;
use serde_json::json;

use super::{BenchOptions, FleetMode};
use crate::config::Backend;
use crate::data;
use crate::train::bench::{Quantiles, round, scratch_dir};

/// For 2..=5 robots: a small model trained on generated data, then one
/// `hoi robot` process per robot replaying 2 sequences on loopback at 30 fps;
/// per frame that two or more robots answer, the time from the first (and
/// from the last) robot's publication of its view to the last robot's
/// consensus answer.
pub(super) fn run(opts: &BenchOptions) -> Result<()> {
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
    crate::train::train_config(config, &run, true, crate::models::DISPATCH)?;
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
