//! `hoi ros2` and `hoi record` against a ROS 2 peer hoi did not write:
//! Eclipse Cyclone DDS from PyPI (`tests/peers/dds_peer.py`), which publishes
//! `vision_msgs/Detection3DArray` under ROS 2's DDS names and reads hoi's
//! `vision_msgs/Classification` back. Everything stays on loopback: the peer
//! is pinned to 127.0.0.1 with multicast off, and hoi is told so by ROS 2's
//! own switch (`ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`) or
//! `--localhost-only`. Each test uses DDS domains of its own, and every peer
//! and node runs under a deadline.
#![cfg(feature = "ros2")]

#[path = "../src/testutil.rs"]
mod common;
mod support;

use std::collections::BTreeMap;
use std::io::{BufRead, BufReader, Read};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::mpsc;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use hoi::data::{Graph, LabelPolicy};
use support::{hoi, run_fails, run_ok, stdout, synth_homecare, train_quietly};

/// A DDS domain for each test (`which`: 0 to 6) of this process, apart from
/// other processes' (those below 10 are left to whatever else runs here).
/// At most 101: the ports of higher domains fall in Linux's ephemeral range,
/// where another test's TCP port could take them.
fn domain(which: u16) -> u16 {
    assert!(which < 8);
    10 + (std::process::id() % 11) as u16 * 8 + which
}

fn peer() -> Command {
    let script = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/peers/dds_peer.py");
    let mut c = Command::new("timeout");
    c.args(["120", "python3"]).arg(script);
    c
}

/// Runs the peer; its stdout lines.
fn run_peer(args: &[&str]) -> Vec<String> {
    let out = peer().args(args).output().unwrap();
    assert!(
        out.status.success(),
        "the DDS peer failed (pip install cyclonedds): {}",
        String::from_utf8_lossy(&out.stderr)
    );
    stdout(&out).lines().map(String::from).collect()
}

/// One std_msgs/String on /activity, once a reader matched.
fn send_label(domain: &str, text: &str) {
    run_peer(&[
        "labels",
        "--domain",
        domain,
        "--topic",
        "/activity",
        "--text",
        text,
    ]);
}

/// A hoi process whose output is collected as it comes; killed when dropped.
struct Running {
    child: Child,
    lines: mpsc::Receiver<String>,
    stderr: Arc<Mutex<String>>,
}

impl Running {
    fn start(cmd: &mut Command) -> Self {
        let mut child = cmd
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        let (tx, lines) = mpsc::channel();
        let out = child.stdout.take().unwrap();
        std::thread::spawn(move || {
            for line in BufReader::new(out).lines().map_while(Result::ok) {
                let _ = tx.send(line);
            }
        });
        let stderr = Arc::new(Mutex::new(String::new()));
        let mut err = child.stderr.take().unwrap();
        let sink = Arc::clone(&stderr);
        std::thread::spawn(move || {
            let mut buf = [0u8; 4096];
            while let Ok(n) = err.read(&mut buf) {
                if n == 0 {
                    break;
                }
                sink.lock()
                    .unwrap()
                    .push_str(&String::from_utf8_lossy(&buf[..n]));
            }
        });
        let running = Self {
            child,
            lines,
            stderr,
        };
        running.wait_for_stderr("hoi ", Duration::from_secs(30));
        running
    }

    fn stderr(&self) -> String {
        self.stderr.lock().unwrap().clone()
    }

    fn wait_for_stderr(&self, text: &str, within: Duration) {
        let end = Instant::now() + within;
        while !self.stderr().contains(text) {
            assert!(
                Instant::now() < end,
                "no {text:?} on stderr: {}",
                self.stderr()
            );
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    /// The next `n` stdout lines, within `within`. Short of them, the
    /// process is stopped first, so that the failure shows its closing
    /// counts (what it received and skipped).
    fn lines(&mut self, n: usize, within: Duration) -> Vec<String> {
        let end = Instant::now() + within;
        let mut got = Vec::with_capacity(n);
        while got.len() < n {
            let left = end.saturating_duration_since(Instant::now());
            match self.lines.recv_timeout(left) {
                Ok(line) => got.push(line),
                Err(_) => {
                    self.terminate(Duration::from_secs(5));
                    panic!(
                        "{} of {n} lines by the deadline; stderr, after SIGTERM: {}",
                        got.len(),
                        self.stderr()
                    )
                }
            }
        }
        got
    }

    /// SIGTERM, then its exit status once it exited, if within `within`.
    fn terminate(&mut self, within: Duration) -> Option<std::process::ExitStatus> {
        let pid = self.child.id().to_string();
        Command::new("kill").args(["-TERM", &pid]).status().unwrap();
        let end = Instant::now() + within;
        while Instant::now() < end {
            if let Some(status) = self.child.try_wait().unwrap() {
                // The reader threads take the last of its output.
                std::thread::sleep(Duration::from_millis(100));
                return Some(status);
            }
            std::thread::sleep(Duration::from_millis(50));
        }
        None
    }

    /// SIGTERM, then the exit status and stderr.
    fn stop(mut self) -> (std::process::ExitStatus, String) {
        let status = self
            .terminate(Duration::from_secs(20))
            .expect("no exit after SIGTERM");
        (status, self.stderr())
    }

    /// Peak resident memory, from /proc.
    fn peak_rss_kib(&self) -> u64 {
        let status = std::fs::read_to_string(format!("/proc/{}/status", self.child.id())).unwrap();
        let line = status.lines().find(|l| l.starts_with("VmHWM:")).unwrap();
        line.split_whitespace().nth(1).unwrap().parse().unwrap()
    }
}

impl Drop for Running {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// A small trained ecc run and some graphs it can answer.
fn trained(dir: &Path) -> (PathBuf, Vec<Graph>) {
    hoi::models::install();
    let data = dir.join("homecare.csv");
    synth_homecare(&data, 30, 5);
    let run = dir.join("run");
    train_quietly(
        "model = \"ecc\"\nseed = 1\n[ecc]\nembedding_dim = 8\nwidths = [8]\nfc = [8]\n[train]\nepochs = 2\n",
        &data,
        &run,
    );
    let graphs = hoi::config::Config::default()
        .load_data(&data, LabelPolicy::Optional)
        .unwrap()
        .graphs;
    (run, graphs.into_iter().take(12).collect())
}

/// The peer's JSON: each graph stamped `sec = 100 + i`; `skip` marks graphs
/// hoi is expected not to answer.
fn graphs_json(graphs: &[Graph], extra: Option<&str>) -> serde_json::Value {
    let mut out: Vec<serde_json::Value> = graphs
        .iter()
        .enumerate()
        .map(|(i, g)| {
            let nodes: Vec<_> = g
                .nodes
                .iter()
                .map(|n| {
                    serde_json::json!({"class_id": n.object, "x": n.pos[0], "y": n.pos[1], "z": n.pos[2]})
                })
                .collect();
            serde_json::json!({"sec": 100 + i, "nanosec": 0, "nodes": nodes})
        })
        .collect();
    if let Some(class) = extra {
        let mut nodes = out[0]["nodes"].clone();
        nodes[1]["class_id"] = class.into();
        out.push(serde_json::json!({"sec": 999, "nanosec": 0, "skip": true, "nodes": nodes}));
    }
    serde_json::Value::Array(out)
}

/// `hoi infer --format jsonl` on the same graphs, by sample.
fn infer_answers(dir: &Path, run: &Path, graphs: &[Graph]) -> BTreeMap<String, serde_json::Value> {
    let mut csv = String::from("sample,object,x,y,z\n");
    for (i, g) in graphs.iter().enumerate() {
        for n in &g.nodes {
            let [x, y, z] = n.pos;
            csv += &format!("{}.000000000,{},{x},{y},{z}\n", 100 + i, n.object);
        }
    }
    let file = dir.join("same-graphs.csv");
    std::fs::write(&file, csv).unwrap();
    let out = run_ok(
        hoi()
            .args(["infer", "--format", "jsonl", "--run"])
            .arg(run)
            .arg("--input")
            .arg(&file),
    );
    stdout(&out)
        .lines()
        .map(|l| {
            let v: serde_json::Value = serde_json::from_str(l).unwrap();
            (v["sample"].as_str().unwrap().to_string(), v)
        })
        .collect()
}

/// Every peer answer about the graphs (not the burst) equals infer's to 1e-5,
/// with the answer first; returns how many there were.
fn check_answers(peer_lines: &[String], infer: &BTreeMap<String, serde_json::Value>) -> usize {
    let mut checked = 0;
    for line in peer_lines {
        let a: serde_json::Value = serde_json::from_str(line).unwrap();
        let sample = format!("{}.{:09}", a["sec"], a["nanosec"].as_u64().unwrap());
        if a["sec"].as_u64().unwrap() >= 10_000 {
            continue; // a burst copy
        }
        let want = infer
            .get(&sample)
            .unwrap_or_else(|| panic!("an answer to {sample}, which hoi should have skipped"));
        let results = a["results"].as_array().unwrap();
        assert_eq!(results[0][0], want["label"], "{sample}");
        let probabilities = want["probabilities"].as_object().unwrap();
        assert_eq!(results.len(), probabilities.len(), "{line}");
        for r in results {
            let p = probabilities[r[0].as_str().unwrap()].as_f64().unwrap();
            assert!(
                (r[1].as_f64().unwrap() - p).abs() < 1e-5,
                "{sample}: {r} vs {p}"
            );
        }
        checked += 1;
    }
    checked
}

#[test]
fn the_node_answers_an_independent_dds_peer_as_infer_does() {
    let dir = common::tempdir();
    let (run, graphs) = trained(dir.path());
    let infer = infer_answers(dir.path(), &run, &graphs);
    let spec = dir.path().join("graphs.json");
    std::fs::write(&spec, graphs_json(&graphs, Some("spaceship")).to_string()).unwrap();
    let d = domain(0).to_string();
    // A reliable reader: the burst below is retransmitted where a datagram
    // is lost, so the graphs after it all arrive.
    let mut node = Running::start(
        hoi()
            .args(["ros2", "--domain-id", &d, "--depth", "64"])
            .args(["--reliability", "reliable", "--run"])
            .arg(&run)
            .env("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST"),
    );
    let spec = spec.to_str().unwrap();
    // Two malformed messages, an unknown class, then the graphs.
    let first = run_peer(&[
        "publish",
        "--domain",
        &d,
        "--graphs",
        spec,
        "--malformed",
        "2",
    ]);
    assert_eq!(check_answers(&first, &infer), graphs.len());
    // hoi's own lines are infer's lines for the same graphs.
    let lines = node.lines(graphs.len(), Duration::from_secs(10));
    for l in &lines {
        let v: serde_json::Value = serde_json::from_str(l).unwrap();
        let want = &infer[v["sample"].as_str().unwrap()];
        assert_eq!(v["label"], want["label"]);
        for (k, p) in want["probabilities"].as_object().unwrap() {
            assert!((v["probabilities"][k].as_f64().unwrap() - p.as_f64().unwrap()).abs() < 1e-5);
        }
    }
    // The peer went away; a new one comes, with a burst of 10 000 messages
    // before the graphs: the node keeps up or drops the oldest (its queue
    // holds the QoS depth, 64, more than the 13 that follow the burst), and
    // answers the graphs at the end.
    let second = run_peer(&[
        "publish", "--domain", &d, "--graphs", spec, "--burst", "10000",
    ]);
    assert_eq!(check_answers(&second, &infer), graphs.len());
    let peak = node.peak_rss_kib();
    assert!(peak < 400 * 1024, "peak RSS {peak} KiB after the burst");
    let (status, err) = node.stop();
    assert!(status.success(), "{err}");
    assert!(!err.contains("panicked"), "{err}");
    assert!(err.contains("skipped 2: undecodable messages"), "{err}");
    assert!(
        err.contains("skipped 2: graphs the model cannot read"),
        "{err}"
    );
    assert!(
        err.contains("spaceship"),
        "the first unknown object is named: {err}"
    );
}

/// Issue 29: the default subscription is best-effort, so a publisher with
/// ROS 2's sensor-data QoS (best-effort, what most perception drivers use)
/// and a reliable one are both answered in full, as infer answers.
#[test]
fn the_node_answers_best_effort_and_reliable_publishers_by_default() {
    let dir = common::tempdir();
    let (run, graphs) = trained(dir.path());
    let infer = infer_answers(dir.path(), &run, &graphs);
    let spec = dir.path().join("graphs.json");
    std::fs::write(&spec, graphs_json(&graphs, None).to_string()).unwrap();
    let d = domain(3).to_string();
    let node = Running::start(
        hoi()
            .args(["ros2", "--localhost-only", "--domain-id", &d, "--run"])
            .arg(&run),
    );
    let spec = spec.to_str().unwrap();
    for reliability in ["best-effort", "reliable"] {
        let answers = run_peer(&[
            "publish",
            "--domain",
            &d,
            "--graphs",
            spec,
            "--reliability",
            reliability,
            "--period",
            "0.005",
            // A best-effort message written before the reader has matched
            // its writer is lost (a sensor streaming along loses its
            // first frame); the peer waits a second after matching.
            "--settle",
            "1.0",
        ]);
        assert_eq!(
            check_answers(&answers, &infer),
            graphs.len(),
            "{reliability}"
        );
    }
    let (status, err) = node.stop();
    assert!(status.success(), "{err}");
    // (A silence warning may come first: the peer takes seconds to start.)
    assert!(!err.contains("cannot match"), "{err}");
    assert!(err.contains("24 messages received, 24 answered"), "{err}");
}

/// Issue 32: with `--set smoothing.method=ema` the node's answers (one
/// camera frame, one track) are `hoi infer`'s on the same graphs as frames of
/// one sample, smoothed the same way; a bad value is refused before the node
/// starts, naming the key.
#[test]
fn the_node_smooths_its_answers_per_camera_frame_as_infer_does() {
    let dir = common::tempdir();
    let (run, graphs) = trained(dir.path());
    let smoothing = [
        "--set",
        "smoothing.method=ema",
        "--set",
        "smoothing.alpha=0.3",
    ];
    let mut csv = String::from("sample,frame,object,x,y,z\n");
    for (i, g) in graphs.iter().enumerate() {
        for n in &g.nodes {
            let [x, y, z] = n.pos;
            csv += &format!("camera,{i},{},{x},{y},{z}\n", n.object);
        }
    }
    let file = dir.path().join("frames.csv");
    std::fs::write(&file, csv).unwrap();
    let infer_lines = |extra: &[&str]| -> Vec<serde_json::Value> {
        let out = run_ok(
            hoi()
                .args(["infer", "--format", "jsonl", "--run"])
                .arg(&run)
                .arg("--input")
                .arg(&file)
                .args(extra),
        );
        stdout(&out)
            .lines()
            .map(|l| serde_json::from_str(l).unwrap())
            .collect()
    };
    let smoothed = infer_lines(&smoothing);
    assert_ne!(smoothed, infer_lines(&[]), "smoothing changes the answers");
    let spec = dir.path().join("graphs.json");
    std::fs::write(&spec, graphs_json(&graphs, None).to_string()).unwrap();
    let d = domain(7).to_string();
    let e = run_fails(
        hoi()
            .args(["ros2", "--localhost-only", "--domain-id", &d, "--run"])
            .arg(&run)
            .args(["--set", "smoothing.switch_probability=1"]),
    );
    assert!(e.contains("smoothing.switch_probability"), "{e}");
    let node = Running::start(
        hoi()
            .args(["ros2", "--localhost-only", "--domain-id", &d])
            .args(["--reliability", "reliable", "--run"])
            .arg(&run)
            .args(smoothing),
    );
    let answers = run_peer(&[
        "publish",
        "--domain",
        &d,
        "--graphs",
        spec.to_str().unwrap(),
        "--reliability",
        "reliable",
    ]);
    assert_eq!(answers.len(), graphs.len());
    let mut answers: Vec<serde_json::Value> = answers
        .iter()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    answers.sort_by_key(|a| a["sec"].as_u64());
    for (a, want) in answers.iter().zip(&smoothed) {
        let line = a.to_string();
        let results = a["results"].as_array().unwrap();
        assert_eq!(results[0][0], want["label"], "{line}");
        for r in results {
            let p = want["probabilities"][r[0].as_str().unwrap()]
                .as_f64()
                .unwrap();
            assert!((r[1].as_f64().unwrap() - p).abs() < 1e-5, "{line}: {want}");
        }
    }
    let (status, err) = node.stop();
    assert!(status.success(), "{err}");
}

/// A reader asked to be `reliable` cannot match a best-effort publisher:
/// hoi says so, naming the topic and both sides' policies, instead of
/// waiting in silence.
#[test]
fn a_publisher_whose_qos_cannot_match_is_named() {
    let dir = common::tempdir();
    let (run, graphs) = trained(dir.path());
    let spec = dir.path().join("graphs.json");
    std::fs::write(&spec, graphs_json(&graphs[..2], None).to_string()).unwrap();
    let d = domain(4).to_string();
    let node = Running::start(
        hoi()
            .args(["ros2", "--localhost-only", "--domain-id", &d])
            .args(["--reliability", "reliable", "--run"])
            .arg(&run),
    );
    // The peer never matches hoi's reader and gives up at its deadline.
    let out = peer()
        .args(["publish", "--domain", &d, "--graphs"])
        .arg(&spec)
        .args(["--reliability", "best-effort", "--deadline", "8"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    node.wait_for_stderr(
        "warning: /detections: a publisher offers QoS this subscription cannot match (offered: reliability best_effort, durability volatile; requested: reliability reliable, durability volatile)",
        Duration::from_secs(10),
    );
    node.wait_for_stderr(
        "warning: /detections: no publisher this subscription can match after 3 s",
        Duration::from_secs(10),
    );
    let (status, err) = node.stop();
    assert!(status.success(), "{err}");
    assert_eq!(
        err.matches("cannot match (offered").count(),
        1,
        "said once: {err}"
    );
}

#[test]
fn the_recorder_survives_a_kill_and_resumes() {
    hoi::models::install();
    let dir = common::tempdir();
    let (_, graphs) = trained(dir.path());
    let d = domain(1).to_string();
    let out = dir.path().join("kitchen.csv");
    let record = || {
        let mut c = hoi();
        // Reliable: one label message labels everything after it, and a
        // best-effort reader that has not matched the label's writer yet
        // when it is written never gets it (docs/ros2.md, QoS).
        c.args(["record", "--localhost-only", "--label-topic", "/activity"])
            .args(["--reliability", "reliable", "--domain-id", &d, "--out"])
            .arg(&out);
        Running::start(&mut c)
    };
    let spec = dir.path().join("first.json");
    std::fs::write(&spec, graphs_json(&graphs[..6], None).to_string()).unwrap();
    let mut recorder = record();
    recorder.wait_for_stderr("recording to", Duration::from_secs(20));
    send_label(&d, "eating");
    let spec = spec.to_str().unwrap();
    run_peer(&["publish", "--domain", &d, "--graphs", spec, "--expect", "0"]);
    let said = recorder.lines(6, Duration::from_secs(20));
    assert!(
        said[0].starts_with("recorded kitchen:100.000000000 ("),
        "{said:?}"
    );
    // kill -9: every graph announced is in the file, whole.
    let pid = recorder.child.id().to_string();
    Command::new("kill").args(["-KILL", &pid]).status().unwrap();
    drop(recorder);
    let load = || {
        hoi::config::Config::default()
            .load_data(&out, LabelPolicy::Required)
            .unwrap()
            .graphs
    };
    let before = load();
    assert_eq!(before.len(), 6);
    for (g, want) in before.iter().zip(&graphs) {
        assert_eq!(g.label.as_deref(), Some("eating"));
        let objects: Vec<_> = want.nodes.iter().map(|n| n.object.as_str()).collect();
        assert_eq!(
            g.nodes
                .iter()
                .map(|n| n.object.as_str())
                .collect::<Vec<_>>(),
            objects
        );
        for (a, b) in g.nodes.iter().zip(&want.nodes) {
            for k in 0..3 {
                assert!(
                    (a.pos[k] - b.pos[k]).abs() <= 5e-5,
                    "{:?} {:?}",
                    a.pos,
                    b.pos
                );
            }
        }
    }
    // A row torn by a kill mid-write is cut off when the recording resumes.
    let mut text = std::fs::read_to_string(&out).unwrap();
    text += "kitchen:999.0,eat";
    std::fs::write(&out, &text).unwrap();
    let spec = dir.path().join("more.json");
    let more: Vec<Graph> = graphs[6..9].to_vec();
    let mut json = graphs_json(&more, None);
    for (i, g) in json.as_array_mut().unwrap().iter_mut().enumerate() {
        g["sec"] = (200 + i).into();
    }
    // And one stamped as a graph of the first run: it would merge into it.
    let again = graphs_json(&graphs[..1], None)[0].clone();
    json.as_array_mut().unwrap().push(again);
    std::fs::write(&spec, json.to_string()).unwrap();
    let mut recorder = record();
    recorder.wait_for_stderr("resuming", Duration::from_secs(20));
    assert!(
        recorder.stderr().contains("cut off a torn last row"),
        "{}",
        recorder.stderr()
    );
    send_label(&d, "reading");
    run_peer(&[
        "publish",
        "--domain",
        &d,
        "--graphs",
        spec.to_str().unwrap(),
        "--expect",
        "0",
    ]);
    recorder.lines(3, Duration::from_secs(20));
    let (status, err) = recorder.stop();
    assert!(status.success(), "{err}");
    assert!(
        err.contains("skipped 1: messages stamped as an earlier one"),
        "{err}"
    );
    let after = load();
    assert_eq!(after.len(), 9);
    assert_eq!(&after[..6], &before[..]);
    assert!(
        after[6..]
            .iter()
            .all(|g| g.label.as_deref() == Some("reading"))
    );
    // A file hoi did not write is never appended to.
    let foreign = dir.path().join("mine.csv");
    std::fs::write(&foreign, "sample,label,group,object,x,y,z\n").unwrap();
    let e = run_fails(
        hoi()
            .args(["record", "--localhost-only", "--domain-id", &d, "--out"])
            .arg(&foreign),
    );
    assert!(e.contains("not written by hoi"), "{e}");
    assert_eq!(
        std::fs::read_to_string(&foreign).unwrap(),
        "sample,label,group,object,x,y,z\n"
    );
}

/// A small trained gcn-gru run of two robots and a replay of one sequence.
#[cfg(feature = "robot")]
fn fleet(dir: &Path) -> (PathBuf, PathBuf) {
    let data = dir.join("factory.csv");
    run_ok(
        hoi()
            .args(["synth", "factory", "--sequences", "30", "--robots", "2"])
            .args(["--frame-step", "3", "--out"])
            .arg(&data),
    );
    let run = dir.join("fleet");
    train_quietly(
        "model = \"gcn-gru\"\nseed = 2\n[data]\ntest_fraction = 0.0\nval_fraction = 0.0\nanchor = \"person\"\nmin_nodes = 1\nunknown_object = \"box\"\n[sequence]\nhistory = 2\nstride = 3\nevery = 6\n[gcn]\nembedding_dim = 8\nwidths = [8]\n[temporal]\nhidden = 8\n[train]\nepochs = 1\nbatch_size = 32\n",
        &data,
        &run,
    );
    let replay = dir.join("replay.csv");
    run_ok(
        hoi()
            .args(["synth", "factory", "--sequences", "1", "--robots", "2"])
            .args(["--frame-step", "3", "--seed", "4", "--out"])
            .arg(&replay),
    );
    (run, replay)
}

/// `hoi robot --ros2`: a fleet robot takes its own view from ROS 2 topics
/// (detections, and the pose as std_msgs/Float32MultiArray) and answers each
/// frame as it does reading the same frames from a file.
#[cfg(feature = "robot")]
#[test]
fn a_robot_takes_its_view_from_ros2_topics() {
    hoi::models::install();
    let dir = common::tempdir();
    let (run, replay) = fleet(dir.path());
    // Robot r0's frames only, as a file and as the peer's frames.
    let own: Vec<Graph> = hoi::config::Config::default()
        .load_data(&replay, LabelPolicy::Optional)
        .unwrap()
        .graphs
        .into_iter()
        .filter(|g| g.robot == "r0")
        .take(30)
        .collect();
    assert!(own.len() >= 10);
    let sample = own[0].sample.clone();
    let own_file = dir.path().join("r0.csv");
    let mut bytes = Vec::new();
    hoi::data::write_canonical(&mut bytes, &own).unwrap();
    std::fs::write(&own_file, bytes).unwrap();
    let frames: Vec<serde_json::Value> = own
        .iter()
        .map(|g| {
            let nodes: Vec<_> = g
                .nodes
                .iter()
                .map(|n| serde_json::json!({"class_id": n.object, "x": n.pos[0], "y": n.pos[1], "z": n.pos[2]}))
                .collect();
            let pose = g.nodes.iter().find(|n| !n.pose.is_empty()).map(|n| n.pose.clone());
            // frame / 30 s, so that stamp × 30 is the frame again.
            let (sec, k) = (g.frame / 30, g.frame % 30);
            serde_json::json!({"sec": sec, "nanosec": (k as f64 * 1e9 / 30.0).round() as u64,
                "nodes": nodes, "pose": pose})
        })
        .collect();
    // Frames with and without a pose: each pose pairs with its own frame.
    let posed = frames.iter().filter(|f| !f["pose"].is_null()).count();
    assert!(
        posed > 0 && posed < frames.len(),
        "{posed} of {} frames posed",
        frames.len()
    );
    let spec = dir.path().join("frames.json");
    std::fs::write(&spec, serde_json::Value::Array(frames).to_string()).unwrap();
    let answers = |text: &str| -> BTreeMap<u64, serde_json::Value> {
        text.lines()
            .map(|l| serde_json::from_str::<serde_json::Value>(l).unwrap())
            .map(|v| (v["frame"].as_u64().unwrap(), v["probabilities"].clone()))
            .collect()
    };
    let from_file = run_ok(
        hoi()
            .args(["robot", "--robot", "r0", "--startup-ms", "100", "--run"])
            .arg(&run)
            .arg("--input")
            .arg(&own_file),
    );
    let want = answers(&stdout(&from_file));
    assert!(!want.is_empty());
    // A ROS 2 flag without --ros2 would do nothing: refused.
    let e = run_fails(
        hoi()
            .args(["robot", "--robot", "r0", "--run"])
            .arg(&run)
            .arg("--input")
            .arg(&own_file)
            .args(["--sample", "x"]),
    );
    assert!(e.contains("--sample is a flag of --ros2"), "{e}");
    let d = domain(2).to_string();
    let mut robot = Running::start(
        hoi()
            .args(["robot", "--robot", "r0", "--startup-ms", "100", "--run"])
            .arg(&run)
            .args(["--ros2", "--localhost-only", "--domain-id", &d])
            // Reliable, as the peer publishes: a frame lost on the way would
            // change every window after it, and this compares with a file.
            .args(["--reliability", "reliable"])
            .args(["--sample", &sample, "--frame-rate", "30"]),
    );
    robot.wait_for_stderr("from ROS 2", Duration::from_secs(20));
    run_peer(&["frames", "--domain", &d, "--frames", spec.to_str().unwrap()]);
    let lines = robot.lines(want.len(), Duration::from_secs(20));
    let (status, err) = robot.stop();
    assert!(status.success(), "{err}");
    let got = answers(&lines.join("\n"));
    assert_eq!(
        got.keys().collect::<Vec<_>>(),
        want.keys().collect::<Vec<_>>()
    );
    for (frame, p) in &want {
        for (label, v) in p.as_object().unwrap() {
            let g = got[frame][label].as_f64().unwrap();
            assert!(
                (g - v.as_f64().unwrap()).abs() < 1e-5,
                "frame {frame} {label}: {g} vs {v}"
            );
        }
    }
}

/// ROS 2's own arguments, as `ros2 launch`'s `Node` action appends them:
/// the node's name and namespace, a topic remap and a `[ros2]` key; hoi's
/// start line says what it took. Other commands refuse them.
#[test]
fn ros_args_name_the_node_and_remap_its_topics() {
    let dir = common::tempdir();
    let (run, _) = trained(dir.path());
    let d = domain(5).to_string();
    let node = Running::start(
        hoi()
            .args(["ros2", "--localhost-only", "--domain-id", &d, "--run"])
            .arg(&run)
            .args([
                "--ros-args",
                "-r",
                "__node:=kitchen_hoi",
                "-r",
                "__ns:=/robot1",
            ])
            .args(["-r", "/detections:=/camera/detections"])
            .args(["-p", "answer_topic:=/robot1/activity"]),
    );
    node.wait_for_stderr(
        "hoi ros2: node /robot1/kitchen_hoi answering /camera/detections on /robot1/activity",
        Duration::from_secs(10),
    );
    let (status, err) = node.stop();
    assert!(status.success(), "{err}");
    let out = hoi()
        .args(["infer", "--run"])
        .arg(&run)
        .args(["--input", "x.csv", "--ros-args", "-r", "__node:=a"])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(err.contains("--ros-args is for the ROS 2 nodes"), "{err}");
}

/// Issue 29: `hoi robot --answer-topic` publishes the fleet's consensus as
/// vision_msgs/Classification, read here by a Cyclone DDS reader hoi did not
/// write: one message per answer, stamped frame ÷ 30 with the sample as its
/// frame_id, the answer first, equal to the consensus on stdout.
#[cfg(feature = "robot")]
#[test]
fn a_robot_publishes_its_consensus_as_a_ros2_topic() {
    let dir = common::tempdir();
    let (run, replay) = fleet(dir.path());
    let d = domain(6).to_string();
    let listener = peer()
        .args(["listen", "--domain", &d, "--topic", "/fleet/activity"])
        .args(["--quiet-for", "4", "--deadline", "60"])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // The start-up wait gives DDS discovery time to match the listener.
    let robot = run_ok(
        hoi()
            .args([
                "robot",
                "--robot",
                "r0",
                "--startup-ms",
                "3000",
                "--fps",
                "30",
            ])
            .args(["--answer-topic", "/fleet/activity", "--localhost-only"])
            .args(["--domain-id", &d, "--run"])
            .arg(&run)
            .arg("--input")
            .arg(&replay),
    );
    let heard = listener.wait_with_output().unwrap();
    assert!(
        heard.status.success(),
        "{}",
        String::from_utf8_lossy(&heard.stderr)
    );
    let consensus: Vec<serde_json::Value> = stdout(&robot)
        .lines()
        .map(|l| serde_json::from_str::<serde_json::Value>(l).unwrap())
        .collect();
    let topic: Vec<serde_json::Value> = stdout(&heard)
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert!(consensus.len() >= 10, "{} answers", consensus.len());
    assert_eq!(topic.len(), consensus.len());
    for (c, t) in consensus.iter().zip(&topic) {
        let frame = c["frame"].as_u64().unwrap();
        let stamp = t["sec"].as_f64().unwrap() + t["nanosec"].as_f64().unwrap() / 1e9;
        assert_eq!((stamp * 30.0).round() as u64, frame, "{t}");
        assert_eq!(t["frame_id"], c["sample"]);
        let results = t["results"].as_array().unwrap();
        assert_eq!(results[0][0], c["consensus"]["label"], "{t} vs {c}");
        for r in results {
            if let Some(p) = c["consensus"]["probabilities"].get(r[0].as_str().unwrap()) {
                assert!(
                    (r[1].as_f64().unwrap() - p.as_f64().unwrap()).abs() < 1e-6,
                    "{t} vs {c}"
                );
            }
        }
    }
}

/// The rmw_zenoh peer (`tests/peers/rmw_zenoh_peer.py`): eclipse-zenoh and
/// rosbags, no hoi code.
fn zenoh_peer() -> Command {
    let script = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/peers/rmw_zenoh_peer.py");
    let mut c = Command::new("timeout");
    c.args(["120", "python3"]).arg(script);
    c
}

/// A Zenoh router as rmw_zenohd is one, on a loopback port of its own;
/// killed when dropped.
struct Router {
    child: Child,
    endpoint: String,
}

impl Router {
    fn start() -> Self {
        let port = std::net::TcpListener::bind("127.0.0.1:0")
            .unwrap()
            .local_addr()
            .unwrap()
            .port();
        let endpoint = format!("tcp/127.0.0.1:{port}");
        // python3 itself, not under `timeout`: killing `timeout` would leave
        // the router running.
        let script =
            PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/peers/rmw_zenoh_peer.py");
        let mut child = Command::new("python3")
            .arg(script)
            .args(["router", "--listen", &endpoint])
            .stdout(Stdio::piped())
            .spawn()
            .unwrap();
        let mut ready = String::new();
        BufReader::new(child.stdout.take().unwrap())
            .read_line(&mut ready)
            .unwrap();
        assert_eq!(
            ready.trim(),
            "ready",
            "the router did not start (pip install eclipse-zenoh)"
        );
        Self { child, endpoint }
    }

    /// What points an rmw_zenoh node at this router.
    fn override_env(&self) -> String {
        format!("connect/endpoints=[\"{}\"]", self.endpoint)
    }
}

impl Drop for Router {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// Issue 29: with `RMW_IMPLEMENTATION=rmw_zenoh_cpp`, `hoi ros2` answers a
/// peer that speaks rmw_zenoh's scheme with its own code (keys with the
/// RIHS01 type hashes rosbags computes, CDR by rosbags, the attachment by
/// zenoh's serializer), exactly as `hoi infer` answers, and shows itself to
/// the peer with liveliness tokens as an rmw_zenoh node does.
#[test]
fn the_node_answers_an_rmw_zenoh_peer_as_infer_does() {
    // The type hashes hoi computes are those rosbags computes.
    let out = zenoh_peer().arg("hashes").output().unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let theirs: BTreeMap<String, String> = serde_json::from_str(&stdout(&out)).unwrap();
    assert_eq!(theirs.len(), 5);
    for (ty, hash) in &theirs {
        assert_eq!(
            hoi::ros2::type_hash::rihs01(ty).as_deref(),
            Some(hash.as_str()),
            "{ty}"
        );
    }
    let dir = common::tempdir();
    let (run, graphs) = trained(dir.path());
    let infer = infer_answers(dir.path(), &run, &graphs);
    let spec = dir.path().join("graphs.json");
    std::fs::write(&spec, graphs_json(&graphs, Some("spaceship")).to_string()).unwrap();
    let router = Router::start();
    let node = Running::start(
        hoi()
            .args(["ros2", "--domain-id", "7", "--run"])
            .arg(&run)
            .env("RMW_IMPLEMENTATION", "rmw_zenoh_cpp")
            .env("ZENOH_CONFIG_OVERRIDE", router.override_env()),
    );
    node.wait_for_stderr("(run ", Duration::from_secs(10));
    assert!(
        node.stderr().contains(&format!(
            "rmw_zenoh, domain 7, router [\"{}\"]",
            router.endpoint
        )),
        "{}",
        node.stderr()
    );
    let out = zenoh_peer()
        .args(["publish", "--domain", "7", "--router", &router.endpoint])
        .arg("--graphs")
        .arg(&spec)
        .args(["--malformed", "2"])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}\nhoi: {}",
        String::from_utf8_lossy(&out.stderr),
        node.stderr()
    );
    let lines: Vec<String> = stdout(&out).lines().map(String::from).collect();
    // The node, its subscription and its publisher, as `ros2 node list` and
    // `ros2 topic list -v` on an rmw_zenoh machine read them.
    let tokens: serde_json::Value = serde_json::from_str(&lines[0]).unwrap();
    let tokens: Vec<&str> = tokens["tokens"]
        .as_array()
        .unwrap()
        .iter()
        .map(|t| t.as_str().unwrap())
        .collect();
    let has = |part: &str| {
        tokens
            .iter()
            .any(|t| t.starts_with("@ros2_lv/7/") && t.contains(part))
    };
    assert!(has("/0/0/NN/%/%/hoi"), "{tokens:?}");
    assert!(
        has(&format!(
            "/MS/%/%/hoi/%detections/vision_msgs::msg::dds_::Detection3DArray_/{}/2::,10:",
            theirs["vision_msgs/msg/Detection3DArray"]
        )),
        "{tokens:?}"
    );
    assert!(
        has(&format!(
            "/MP/%/%/hoi/%hoi%activity/vision_msgs::msg::dds_::Classification_/{}/::,10:",
            theirs["vision_msgs/msg/Classification"]
        )),
        "{tokens:?}"
    );
    let (answers, last) = lines[1..].split_at(lines.len() - 2);
    assert_eq!(check_answers(answers, &infer), graphs.len());
    // While it runs, the node's counts are on /diagnostics (a WARN: some
    // messages were skipped).
    let diagnostics: serde_json::Value = serde_json::from_str(&last[0]).unwrap();
    let status = &diagnostics["diagnostics"][0];
    assert_eq!(status["name"], "hoi ros2: /hoi", "{diagnostics}");
    assert_eq!(status["level"], 1, "{diagnostics}");
    let values = &status["values"];
    assert_eq!(
        values["received"],
        (graphs.len() + 3).to_string(),
        "{diagnostics}"
    );
    assert_eq!(
        values["answered"],
        graphs.len().to_string(),
        "{diagnostics}"
    );
    assert_eq!(
        values["skipped: undecodable messages"], "2",
        "{diagnostics}"
    );
    assert_eq!(
        values["skipped: graphs the model cannot read"], "1",
        "{diagnostics}"
    );
    // Each answer carries rmw_zenoh's attachment: sequence numbers that
    // count up from 1, a 16-byte GID, a source timestamp of now.
    let now = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap()
        .as_nanos() as i64;
    for (i, line) in answers.iter().enumerate() {
        let a: serde_json::Value = serde_json::from_str(line).unwrap();
        assert_eq!(a["sequence"], i as i64 + 1, "{line}");
        assert_eq!(a["gid_len"], 16, "{line}");
        let stamp = a["stamp"].as_i64().unwrap();
        assert!((now - stamp).abs() < 120_000_000_000, "{line}");
    }
    let (status, err) = node.stop();
    assert!(status.success(), "{err}");
    assert!(!err.contains("panicked"), "{err}");
    assert!(err.contains("skipped 2: undecodable messages"), "{err}");
    assert!(
        err.contains("skipped 1: graphs the model cannot read"),
        "{err}"
    );
    assert!(!err.contains("warning: no Zenoh router"), "{err}");
}

/// A node pointed at no router says so, naming where it looked and how to
/// start one, instead of waiting in silence.
#[test]
fn an_rmw_zenoh_node_without_a_router_says_so() {
    let dir = common::tempdir();
    let (run, _) = trained(dir.path());
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let node = Running::start(
        hoi()
            .args(["ros2", "--rmw", "zenoh", "--run"])
            .arg(&run)
            .env(
                "ZENOH_CONFIG_OVERRIDE",
                format!("connect/endpoints=[\"tcp/127.0.0.1:{port}\"]"),
            ),
    );
    node.wait_for_stderr(
        &format!("warning: no Zenoh router reached at [\"tcp/127.0.0.1:{port}\"] after 3 s"),
        Duration::from_secs(15),
    );
    node.wait_for_stderr(
        "warning: /detections: no rmw_zenoh publisher of vision_msgs::msg::dds_::Detection3DArray_ after 3 s",
        Duration::from_secs(10),
    );
    let (status, err) = node.stop();
    assert!(status.success(), "{err}");
    // A malformed override is refused by name.
    let bad = run_fails(
        hoi()
            .args(["ros2", "--rmw", "zenoh", "--run"])
            .arg(&run)
            .env("ZENOH_CONFIG_OVERRIDE", "connect/endpoints"),
    );
    assert!(
        bad.contains("ZENOH_CONFIG_OVERRIDE: \"connect/endpoints\" is not key=value"),
        "{bad}"
    );
    let bad = run_fails(
        hoi()
            .args(["ros2", "--run"])
            .arg(&run)
            .env("RMW_IMPLEMENTATION", "rmw_gurumdds_cpp"),
    );
    assert!(
        bad.contains("RMW_IMPLEMENTATION=\"rmw_gurumdds_cpp\": hoi speaks"),
        "{bad}"
    );
}

/// `hoi record` over rmw_zenoh: the peer's label and graphs, published
/// with its own code, become the rows `hoi import` would write, labelled.
#[test]
fn the_recorder_records_an_rmw_zenoh_peer() {
    hoi::models::install();
    let dir = common::tempdir();
    let (_, graphs) = trained(dir.path());
    let spec = dir.path().join("graphs.json");
    std::fs::write(&spec, graphs_json(&graphs, None).to_string()).unwrap();
    let router = Router::start();
    let out = dir.path().join("live.csv");
    let recorder = hoi()
        .args(["record", "--rmw", "zenoh", "--label-topic", "/activity"])
        .env_remove("ROS_DOMAIN_ID")
        .args(["--max-graphs", &graphs.len().to_string(), "--out"])
        .arg(&out)
        .env("ZENOH_CONFIG_OVERRIDE", router.override_env())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let peer = zenoh_peer()
        .args(["publish", "--router", &router.endpoint, "--no-answers"])
        .args(["--label", "read", "--graphs"])
        .arg(&spec)
        .output()
        .unwrap();
    assert!(
        peer.status.success(),
        "{}",
        String::from_utf8_lossy(&peer.stderr)
    );
    let done = recorder.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&done.stderr);
    assert!(done.status.success(), "{err}");
    assert!(err.contains("rmw_zenoh, domain 0"), "{err}");
    let recorded = hoi::config::Config::default()
        .load_data(&out, LabelPolicy::Required)
        .unwrap()
        .graphs;
    assert_eq!(recorded.len(), graphs.len(), "{err}");
    for (r, g) in recorded.iter().zip(&graphs) {
        assert_eq!(r.label.as_deref(), Some("read"));
        assert_eq!(r.nodes.len(), g.nodes.len());
        for (a, b) in r.nodes.iter().zip(&g.nodes) {
            assert_eq!(a.object, b.object);
            for k in 0..3 {
                assert!(
                    (a.pos[k] - b.pos[k]).abs() < 1e-5,
                    "{:?} {:?}",
                    a.pos,
                    b.pos
                );
            }
        }
    }
}
