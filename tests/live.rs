//! Live answers (issue 20): with an end mark (an empty line) or
//! `--graph-timeout-ms`, each answer comes before the next graph is written.
//! The tests write a graph, wait for its answer, then write the next.

#[path = "../src/testutil.rs"]
mod common;
mod support;

use std::io::{BufRead, BufReader, Write};
use std::path::Path;
use std::process::{Child, ChildStdin, Stdio};
use std::sync::mpsc::{Receiver, channel};
use std::time::Duration;

use support::{hoi, run_ok, stdout, synth_factory, synth_homecare, train_quietly};

/// `hoi infer --input -` on a run, its stdout lines on a channel.
fn live(run: &Path, extra: &[&str]) -> (Child, ChildStdin, Receiver<String>) {
    let mut child = hoi()
        .args(["infer", "--format", "jsonl", "--input", "-", "--run"])
        .arg(run)
        .args(extra)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let stdin = child.stdin.take().unwrap();
    let out = BufReader::new(child.stdout.take().unwrap());
    let (tx, rx) = channel();
    std::thread::spawn(move || {
        for line in out.lines().map_while(Result::ok) {
            if tx.send(line).is_err() {
                break;
            }
        }
    });
    (child, stdin, rx)
}

/// The next answer, which must come while the next graph is not yet written.
fn answer(rx: &Receiver<String>, what: &str) -> serde_json::Value {
    let line = rx
        .recv_timeout(Duration::from_secs(20))
        .unwrap_or_else(|_| panic!("no answer for {what} before the next graph"));
    serde_json::from_str(&line).unwrap()
}

fn ecc_run(dir: &Path) -> (std::path::PathBuf, Vec<(String, Vec<String>)>) {
    let data = dir.join("d.csv");
    synth_homecare(&data, 10, 3);
    let run = dir.join("run");
    train_quietly(
        "[ecc]\nembedding_dim = 8\nwidths = [8]\nfc = [8]\n[train]\nepochs = 2\n",
        &data,
        &run,
    );
    // The file's graphs in order: (sample, rows).
    let text = std::fs::read_to_string(&data).unwrap();
    let mut graphs: Vec<(String, Vec<String>)> = Vec::new();
    for l in text.lines().skip(1) {
        let s = l.split(',').next().unwrap().to_string();
        match graphs.last_mut() {
            Some((last, rows)) if *last == s => rows.push(l.to_string()),
            _ => graphs.push((s, vec![l.to_string()])),
        }
    }
    (run, graphs)
}

#[test]
fn an_empty_line_gets_each_graph_answered_at_once() {
    let dir = common::tempdir();
    let (run, graphs) = ecc_run(dir.path());
    let (mut child, mut stdin, rx) = live(&run, &[]);
    writeln!(stdin, "sample,label,object,x,y,z").unwrap();
    for (sample, rows) in graphs.iter().take(5) {
        writeln!(stdin, "{}\n", rows.join("\n")).unwrap();
        stdin.flush().unwrap();
        assert_eq!(answer(&rx, sample)["sample"], sample.as_str());
    }
    drop(stdin);
    assert!(child.wait().unwrap().success());
}

#[test]
fn a_silence_gets_a_graph_answered_with_graph_timeout_ms() {
    let dir = common::tempdir();
    let (run, graphs) = ecc_run(dir.path());
    let (mut child, mut stdin, rx) = live(&run, &["--graph-timeout-ms", "20"]);
    writeln!(stdin, "sample,label,object,x,y,z").unwrap();
    for (sample, rows) in graphs.iter().take(3) {
        // No empty line: the silence after the rows ends the graph.
        writeln!(stdin, "{}", rows.join("\n")).unwrap();
        stdin.flush().unwrap();
        assert_eq!(answer(&rx, sample)["sample"], sample.as_str());
    }
    drop(stdin);
    assert!(child.wait().unwrap().success());
}

/// A tiny GCN-GRU run, one replayed sequence, offline infer's answers for it,
/// and the replay's header and frames (rows per frame, in order).
struct GcnGruCase {
    run: std::path::PathBuf,
    #[cfg_attr(not(feature = "robot"), allow(dead_code))]
    replay: std::path::PathBuf,
    offline: Vec<serde_json::Value>,
    header: String,
    frames: Vec<(u64, Vec<String>)>,
}

fn gcn_gru_case(dir: &Path) -> GcnGruCase {
    let data = dir.join("f.csv");
    synth_factory(&data, 12, 1);
    let run = dir.join("run");
    train_quietly(
        "model = \"gcn-gru\"\n[data]\nanchor = \"person\"\nmin_nodes = 1\nunknown_object = \"box\"\n\
         [sequence]\nhistory = 2\nstride = 3\nevery = 6\n[gcn]\nembedding_dim = 8\nwidths = [16, 16]\n\
         [temporal]\nhidden = 16\n[train]\nepochs = 1\n",
        &data,
        &run,
    );
    let replay = dir.join("replay.csv");
    synth_factory(&replay, 1, 9);
    let offline: Vec<serde_json::Value> = stdout(&run_ok(
        hoi()
            .args(["infer", "--format", "jsonl", "--run"])
            .arg(&run)
            .arg("--input")
            .arg(&replay),
    ))
    .lines()
    .map(|l| serde_json::from_str(l).unwrap())
    .collect();
    assert!(offline.len() > 5, "{} answers", offline.len());
    let text = std::fs::read_to_string(&replay).unwrap();
    let mut lines = text.lines();
    let header = lines.next().unwrap().to_string();
    let frame_col = header.split(',').position(|c| c == "frame").unwrap();
    let mut frames: Vec<(u64, Vec<String>)> = Vec::new();
    for l in lines {
        let f: u64 = l.split(',').nth(frame_col).unwrap().parse().unwrap();
        match frames.last_mut() {
            Some((last, rows)) if *last == f => rows.push(l.to_string()),
            _ => frames.push((f, vec![l.to_string()])),
        }
    }
    GcnGruCase {
        run,
        replay,
        offline,
        header,
        frames,
    }
}

#[test]
fn a_gcn_gru_stream_answers_each_frame_before_the_next() {
    let dir = common::tempdir();
    let GcnGruCase {
        run,
        offline,
        header,
        frames,
        ..
    } = gcn_gru_case(dir.path());
    let (mut child, mut stdin, rx) = live(&run, &[]);
    writeln!(stdin, "{header}").unwrap();
    let mut answered = 0;
    for (frame, rows) in &frames {
        writeln!(stdin, "{}\n", rows.join("\n")).unwrap();
        stdin.flush().unwrap();
        // Every answer offline infer gives for this frame, before the next one.
        for o in offline.iter().filter(|o| o["frame"] == *frame) {
            let a = answer(&rx, &format!("frame {frame}"));
            assert_eq!(
                (&a["frame"], &a["robot"]),
                (&o["frame"], &o["robot"]),
                "{a}"
            );
            for (label, p) in o["probabilities"].as_object().unwrap() {
                let q = a["probabilities"][label].as_f64().unwrap();
                assert!((q - p.as_f64().unwrap()).abs() < 1e-5, "{label}");
            }
            answered += 1;
        }
    }
    assert_eq!(answered, offline.len());
    drop(stdin);
    assert!(child.wait().unwrap().success());
    assert!(
        rx.recv_timeout(Duration::from_secs(1)).is_err(),
        "no answer twice"
    );
}

/// `hoi robot` on standard input: a frame ended by an empty line is published
/// and answered before the next is written (a robot alone: its own view).
#[cfg(feature = "robot")]
#[test]
fn a_robot_answers_a_frame_ended_by_an_empty_line_at_once() {
    let dir = common::tempdir();
    let GcnGruCase {
        run,
        replay,
        header,
        frames,
        ..
    } = gcn_gru_case(dir.path());
    let robot = |input: &Path| {
        let port = std::net::TcpListener::bind("127.0.0.1:0")
            .unwrap()
            .local_addr()
            .unwrap()
            .port();
        hoi()
            .args(["robot", "--robot", "r0", "--run"])
            .arg(&run)
            .arg("--input")
            .arg(input)
            .args(["--listen", &format!("tcp/127.0.0.1:{port}")])
            .args(["--startup-ms", "100", "--timeout-ms", "50"])
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::null())
            .spawn()
            .unwrap()
    };
    // The frames r0 answers alone, from the file.
    let from_file = robot(&replay).wait_with_output().unwrap();
    let mine: Vec<u64> = String::from_utf8_lossy(&from_file.stdout)
        .lines()
        .map(|l| {
            serde_json::from_str::<serde_json::Value>(l).unwrap()["frame"]
                .as_u64()
                .unwrap()
        })
        .collect();
    assert!(mine.len() > 3, "{mine:?}");
    let mut child = robot(Path::new("-"));
    let mut stdin = child.stdin.take().unwrap();
    let out = BufReader::new(child.stdout.take().unwrap());
    let (tx, rx) = channel();
    std::thread::spawn(move || {
        for line in out.lines().map_while(Result::ok) {
            let _ = tx.send(line);
        }
    });
    writeln!(stdin, "{header}").unwrap();
    for (frame, rows) in &frames {
        writeln!(stdin, "{}\n", rows.join("\n")).unwrap();
        stdin.flush().unwrap();
        if mine.contains(frame) {
            let a = answer(&rx, &format!("frame {frame}"));
            assert_eq!(a["frame"], *frame, "{a}");
        }
    }
    drop(stdin);
    assert!(child.wait().unwrap().success());
}

/// A scene's nodes: object and position.
type Scene = Vec<(String, [f64; 3])>;

/// One person doing each activity of a `synth homecare` file for `frames`
/// frames in turn (one held scene each), every position jittered by a normal
/// of `sigma` metres each frame (a fixed-seed generator): the stream of
/// `scripts/smoothing.py stream`, made here so the test needs no Python.
/// Returns the CSV and the true label of each frame.
fn jittered_stream(scenes: &Path, frames: u64, sigma: f64) -> (String, Vec<String>) {
    let text = std::fs::read_to_string(scenes).unwrap();
    // The first scene of each activity, in the file's order.
    let mut scenes_in_order: Vec<(String, String, Scene)> = Vec::new();
    for l in text.lines().skip(1) {
        let c: Vec<&str> = l.split(',').collect();
        let node = (
            c[2].to_string(),
            [c[3], c[4], c[5]].map(|v| v.parse().unwrap()),
        );
        match scenes_in_order.last_mut() {
            Some((sample, _, nodes)) if sample == c[0] => nodes.push(node),
            _ => scenes_in_order.push((c[0].to_string(), c[1].to_string(), vec![node])),
        }
    }
    let mut held: Vec<(String, Scene)> = Vec::new();
    for (_, label, nodes) in scenes_in_order {
        if !held.iter().any(|(l, _)| *l == label) {
            held.push((label, nodes));
        }
    }
    // xorshift64* and Box-Muller: the same stream on every run and machine.
    let mut state = 0x9E37_79B9_7F4A_7C15u64;
    let mut uniform = move || {
        state ^= state >> 12;
        state ^= state << 25;
        state ^= state >> 27;
        (state.wrapping_mul(0x2545_F491_4F6C_DD1D) >> 11) as f64 / (1u64 << 53) as f64
    };
    let mut normal = move || {
        let (u, v) = (uniform().max(1e-12), uniform());
        (-2.0 * u.ln()).sqrt() * (std::f64::consts::TAU * v).cos()
    };
    let mut csv = String::from("sample,frame,object,x,y,z\n");
    let mut truth = Vec::new();
    let mut frame = 0u64;
    for (label, nodes) in &held {
        for _ in 0..frames {
            for (object, p) in nodes {
                let [x, y, z] = p.map(|v| v + sigma * normal());
                csv += &format!("person,{frame},{object},{x:.4},{y:.4},{z:.4}\n");
            }
            truth.push(label.clone());
            frame += 1;
        }
    }
    (csv, truth)
}

/// `hoi infer --input -` on `stream` with `extra` flags: the label of each answer.
fn labels_of(run: &Path, stream: &str, extra: &[&str]) -> Vec<String> {
    let mut child = hoi()
        .args(["infer", "--input", "-", "--run"])
        .arg(run)
        .args(extra)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut stdin = child.stdin.take().unwrap();
    let input = stream.to_string();
    let writer = std::thread::spawn(move || stdin.write_all(input.as_bytes()).unwrap());
    let out = child.wait_with_output().unwrap();
    writer.join().unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = stdout(&out);
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let at = header.iter().position(|c| *c == "label").unwrap();
    lines
        .map(|l| l.split(',').nth(at).unwrap().to_string())
        .collect()
}

/// Issue 32: a person's answers smoothed over time change label far less
/// often on steady activity, and still follow each real change.
#[test]
fn smoothing_cuts_label_changes_and_follows_a_real_change() {
    let dir = common::tempdir();
    let data = dir.path().join("d.csv");
    synth_homecare(&data, 30, 3);
    let run = dir.path().join("run");
    train_quietly(
        "[ecc]\nembedding_dim = 8\nwidths = [16]\nfc = [16]\n[train]\nepochs = 30\nbatch_size = 60\n",
        &data,
        &run,
    );
    let scenes = dir.path().join("scenes.csv");
    synth_homecare(&scenes, 3, 11);
    let per_activity = 100;
    let (stream, truth) = jittered_stream(&scenes, per_activity, 0.15);
    assert_eq!(truth.len(), 3 * per_activity as usize);
    let changes = |labels: &[String]| labels.windows(2).filter(|w| w[0] != w[1]).count();
    let plain = labels_of(&run, &stream, &[]);
    // The default is no smoothing: `none` answers byte for byte the same.
    assert_eq!(
        labels_of(&run, &stream, &["--set", "smoothing.method=none"]),
        plain
    );
    let smoothed = labels_of(
        &run,
        &stream,
        &[
            "--set",
            "smoothing.method=ema",
            "--set",
            "smoothing.alpha=0.2",
        ],
    );
    assert_eq!(smoothed.len(), truth.len());
    let (before, after) = (changes(&plain), changes(&smoothed));
    eprintln!("label changes: {before} unsmoothed, {after} smoothed");
    assert!(
        before >= 10,
        "the stream must flicker unsmoothed: {before} changes"
    );
    assert!(
        after * 4 <= before,
        "smoothing: {after} label changes, unsmoothed {before}"
    );
    // Each real change (every `per_activity` frames) is followed within 2 s
    // at 5 Hz, where the model itself gets the new activity right at all.
    for start in (per_activity as usize..truth.len()).step_by(per_activity as usize) {
        let right_unsmoothed = plain[start..start + per_activity as usize]
            .iter()
            .filter(|l| **l == truth[start])
            .count();
        if right_unsmoothed * 2 < per_activity as usize {
            continue;
        }
        assert!(
            smoothed[start..start + 10].contains(&truth[start]),
            "the change at frame {start} to {} is not followed within 10 answers: {:?}",
            truth[start],
            &smoothed[start..start + 10]
        );
    }
    // A bad value is refused, naming the key; another section cannot be set.
    let e = support::run_fails(
        hoi()
            .args(["infer", "--input"])
            .arg(&scenes)
            .arg("--run")
            .arg(&run)
            .args(["--set", "smoothing.alpha=0"]),
    );
    assert!(e.contains("smoothing.alpha"), "{e}");
    let e = support::run_fails(
        hoi()
            .args(["infer", "--input"])
            .arg(&scenes)
            .arg("--run")
            .arg(&run)
            .args(["--set", "train.epochs=3"]),
    );
    assert!(e.contains("only smoothing.* keys"), "{e}");
}
