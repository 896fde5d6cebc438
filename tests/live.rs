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
