//! `--case live`: `hoi infer --input -` through a real pipe, the latency of
//! each answer for each way a graph can end.

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use anyhow::{Context, Result};
use serde_json::json;

use crate::data;
use crate::train::bench::{Quantiles, round, scratch_dir};

/// `--case live`: a small ECC run answering a stream written at a steady
/// rate, one process per (way of ending a graph, rate). The latency of a
/// graph is from the moment its last byte (and its end mark, if any) was
/// written to the pipe to the moment its answer line was read back.
pub(super) fn run() -> Result<()> {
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
    crate::train::train_config(config, &run, true, crate::models::DISPATCH)?;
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
