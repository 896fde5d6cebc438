//! The robot runtime with real zenoh sessions on loopback: three `hoi robot`
//! processes replaying a generated factory file answer as offline `hoi infer`
//! does; a killed robot leaves the others answering; malformed messages are
//! counted and ignored. Every process runs under a deadline.
#![cfg(feature = "robot")]

#[path = "../src/testutil.rs"]
mod common;
mod support;

use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

use support::{hoi, run_fails, run_ok, stdout};

const TINY: &str = r#"
model = "gcn-gru"
seed = 2
[data]
test_fraction = 0.0
val_fraction = 0.0
anchor = "person"
min_nodes = 1
# A short training set may miss a rarely seen class that the replay has.
unknown_object = "box"
[sequence]
history = 2
stride = 3
every = 6
[gcn]
embedding_dim = 8
widths = [16, 16]
[temporal]
hidden = 16
[train]
epochs = 2
batch_size = 32
learning_rate = 0.005
# Near-uniform answers of a 2-epoch model: some fall below it, so the robots'
# `unknown` is held to offline infer's too.
[confidence]
threshold = 0.4
"#;

/// A trained tiny model and a short replay file of 2 sequences, 3 robots.
fn setup(dir: &Path) -> (PathBuf, PathBuf) {
    let data = dir.join("train.csv");
    run_ok(
        hoi()
            .args(["synth", "factory", "--sequences", "40", "--robots", "3"])
            .args(["--frame-step", "3", "--out"])
            .arg(&data),
    );
    let config = dir.join("tiny.toml");
    std::fs::write(&config, TINY).unwrap();
    let run = dir.join("run");
    run_ok(
        hoi()
            .args(["train", "--quiet", "--config"])
            .arg(&config)
            .arg("--data")
            .arg(&data)
            .arg("--out")
            .arg(&run),
    );
    let replay = dir.join("replay.csv");
    run_ok(
        hoi()
            .args(["synth", "factory", "--sequences", "2", "--robots", "3"])
            .args(["--frame-step", "3", "--seed", "4", "--out"])
            .arg(&replay),
    );
    (run, replay)
}

/// A port free on loopback below Linux's ephemeral range (32768 up): one the
/// OS hands out for `:0` may become the source port of a robot's outgoing
/// connection before the robot meant to listen on it starts (a CI run lost
/// r2 so). Each call takes the next port, from a start spread by pid.
fn free_port() -> u16 {
    static NEXT: std::sync::atomic::AtomicU16 = std::sync::atomic::AtomicU16::new(0);
    let start = 20_000 + (std::process::id() % 200) as u16 * 60;
    loop {
        let n = NEXT.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        let port = 20_000 + (start - 20_000 + n) % 12_000;
        if std::net::TcpListener::bind(("127.0.0.1", port)).is_ok() {
            return port;
        }
    }
}

/// Robot `id` listening on `port`, connected to the `others`' ports.
fn robot(run: &Path, input: &Path, id: &str, port: u16, others: &[u16], extra: &[&str]) -> Child {
    let mut c = hoi();
    c.args(["robot", "--run"])
        .arg(run)
        .args(["--robot", id, "--input"])
        .arg(input)
        .args(["--listen", &format!("tcp/127.0.0.1:{port}")])
        .args(["--startup-ms", "10000"])
        .args(extra);
    for p in others {
        c.args(["--connect", &format!("tcp/127.0.0.1:{p}")]);
    }
    c.stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap()
}

/// Waits for `child` with a deadline; kills it and fails past the deadline.
/// Its output is drained meanwhile, so a full pipe never blocks it.
fn finish(mut child: Child, limit: Duration) -> Output {
    use std::io::Read;
    let drain = |r: Option<Box<dyn Read + Send>>| {
        std::thread::spawn(move || {
            let mut buf = Vec::new();
            if let Some(mut r) = r {
                let _ = r.read_to_end(&mut buf);
            }
            buf
        })
    };
    let out = drain(
        child
            .stdout
            .take()
            .map(|s| Box::new(s) as Box<dyn Read + Send>),
    );
    let err = drain(
        child
            .stderr
            .take()
            .map(|s| Box::new(s) as Box<dyn Read + Send>),
    );
    let start = Instant::now();
    let status = loop {
        if let Some(status) = child.try_wait().unwrap() {
            break status;
        }
        if start.elapsed() > limit {
            let _ = child.kill();
            let _ = child.wait();
            let err = err.join().unwrap();
            panic!(
                "a robot ran past {limit:?}; stderr: {}",
                String::from_utf8_lossy(&err)
            );
        }
        std::thread::sleep(Duration::from_millis(20));
    };
    Output {
        status,
        stdout: out.join().unwrap(),
        stderr: err.join().unwrap(),
    }
}

/// That a process exited 0, with its standard error if not.
fn assert_ok(out: &Output) {
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

fn lines(out: &Output) -> Vec<serde_json::Value> {
    stdout(out)
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect()
}

fn status(out: &Output) -> serde_json::Value {
    let err = String::from_utf8_lossy(&out.stderr);
    let last = err
        .lines()
        .rev()
        .find(|l| l.contains("\"status\""))
        .unwrap_or_else(|| panic!("{err}"));
    serde_json::from_str(last).unwrap()
}

/// The tests start several processes each: one at a time keeps them from
/// starving each other on a 2-core machine.
static SERIAL: std::sync::Mutex<()> = std::sync::Mutex::new(());

/// Each test's start: this test's turn ([`SERIAL`], held while the guard
/// lives), a directory, and in it [`setup`]'s model and replay.
fn trained() -> (
    std::sync::MutexGuard<'static, ()>,
    common::TempDir,
    PathBuf,
    PathBuf,
) {
    let serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    // The hostile fleet member, built before any robot starts its clock.
    support::build_example("robot_inject");
    let dir = common::tempdir();
    let (run, replay) = setup(dir.path());
    (serial, dir, run, replay)
}

type Key = (String, u64, String);

fn key(v: &serde_json::Value) -> Key {
    (
        v["sample"].as_str().unwrap().to_string(),
        v["frame"].as_u64().unwrap(),
        v["robot"].as_str().unwrap().to_string(),
    )
}

fn three_robots(run: &Path, replay: &Path, extra: &[&str]) -> (Vec<u16>, Vec<Child>) {
    let ports: Vec<u16> = (0..3).map(|_| free_port()).collect();
    let children = (0..3)
        .map(|i| {
            let others: Vec<u16> = ports[..i].to_vec();
            robot(run, replay, &format!("r{i}"), ports[i], &others, extra)
        })
        .collect();
    (ports, children)
}

#[test]
fn three_robots_answer_as_offline_infer_and_agree() {
    let (_serial, _dir, run, replay) = trained();
    let offline: HashMap<Key, serde_json::Value> = stdout(&run_ok(
        hoi()
            .args(["infer", "--format", "jsonl", "--run"])
            .arg(&run)
            .arg("--input")
            .arg(&replay),
    ))
    .lines()
    .map(|l| {
        let v: serde_json::Value = serde_json::from_str(l).unwrap();
        (key(&v), v)
    })
    .collect();
    // A generous timeout: waits end as soon as the messages are there, and a
    // loaded machine must not turn a late message into a missing robot.
    let (_, children) = three_robots(&run, &replay, &["--timeout-ms", "10000"]);
    let outs: Vec<Output> = children
        .into_iter()
        .map(|c| finish(c, Duration::from_secs(60)))
        .collect();
    let mut answered = 0;
    let mut consensus: HashMap<(String, u64), Vec<serde_json::Value>> = HashMap::new();
    for out in &outs {
        assert_ok(out);
        assert_eq!(status(out)["status"]["dropped_total"], 0, "{}", status(out));
        for v in lines(out) {
            let k = key(&v);
            let o = offline
                .get(&k)
                .unwrap_or_else(|| panic!("offline has no {k:?}"));
            assert_eq!(v["label"], o["label"], "{k:?}");
            assert_eq!(v["seen_by"], o["seen_by"], "{k:?}");
            for (label, p) in o["probabilities"].as_object().unwrap() {
                let q = v["probabilities"][label].as_f64().unwrap();
                assert!((q - p.as_f64().unwrap()).abs() < 1e-4, "{k:?} {label}");
            }
            consensus
                .entry((k.0, k.1))
                .or_default()
                .push(v["consensus"].clone());
            answered += 1;
        }
    }
    // Every offline answer was given by its robot.
    assert_eq!(answered, offline.len());
    assert!(answered > 50, "{answered} answers");
    // Where all three answered a frame, they agree, and all three took part.
    let mut full = 0;
    for c in consensus.values().filter(|c| c.len() == 3) {
        assert!(c.iter().all(|x| x == &c[0]), "{c:?}");
        assert_eq!(c[0]["robots"], serde_json::json!(["r0", "r1", "r2"]));
        full += 1;
    }
    assert!(full > 10, "{full} frames with three answers");
}

#[test]
fn a_killed_robot_leaves_the_others_answering() {
    let (_serial, _dir, run, replay) = trained();
    // 30 frames a second: the replay takes several seconds.
    let (_, mut children) = three_robots(&run, &replay, &["--fps", "30", "--timeout-ms", "400"]);
    // Kill r2 once it has answered 10 frames.
    let mut dead = children.remove(2);
    let mut r2_out = std::io::BufReader::new(dead.stdout.take().unwrap());
    let mut seen = 0;
    let mut line = String::new();
    while seen < 10 {
        line.clear();
        if std::io::BufRead::read_line(&mut r2_out, &mut line).unwrap() == 0 {
            break;
        }
        seen += 1;
    }
    assert_eq!(seen, 10, "r2 answered before the kill");
    dead.kill().unwrap();
    let _ = dead.wait();
    let killed_us = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap()
        .as_micros() as u64;
    let outs: Vec<Output> = children
        .into_iter()
        .map(|c| finish(c, Duration::from_secs(90)))
        .collect();
    for out in &outs {
        assert_ok(out);
        let ls = lines(out);
        let after: Vec<&serde_json::Value> = ls
            .iter()
            .filter(|v| v["answered_us"].as_u64().unwrap() > killed_us)
            .collect();
        assert!(after.len() >= 20, "{} answers after the kill", after.len());
        // Within a second of the kill, r2 is missing from the consensus.
        let late = after
            .iter()
            .filter(|v| v["answered_us"].as_u64().unwrap() > killed_us + 1_000_000);
        for v in late {
            let robots = v["consensus"]["robots"].as_array().unwrap();
            assert!(!robots.iter().any(|r| r == "r2"), "{v}");
            assert!(
                !v["seen_by"].as_array().unwrap().iter().any(|r| r == "r2"),
                "{v}"
            );
        }
        // And they kept their pace: no gap of more than 2 s between answers.
        let mut times: Vec<u64> = after
            .iter()
            .map(|v| v["answered_us"].as_u64().unwrap())
            .collect();
        times.sort_unstable();
        let gap = times.windows(2).map(|w| w[1] - w[0]).max().unwrap_or(0);
        assert!(gap < 2_000_000, "a gap of {gap} µs after the kill");
    }
}

#[test]
fn a_restarted_robot_rejoins_without_restarting_the_others() {
    let (_serial, _dir, run, replay) = trained();
    let (ports, mut children) =
        three_robots(&run, &replay, &["--fps", "20", "--timeout-ms", "400"]);
    let mut dead = children.remove(2);
    let mut r2_out = std::io::BufReader::new(dead.stdout.take().unwrap());
    let mut line = String::new();
    for _ in 0..5 {
        line.clear();
        std::io::BufRead::read_line(&mut r2_out, &mut line).unwrap();
    }
    dead.kill().unwrap();
    let _ = dead.wait();
    std::thread::sleep(Duration::from_millis(800));
    // Back, replaying from the start as fast as it can: it catches up with the
    // others, then keeps their pace.
    let back_us = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap()
        .as_micros() as u64;
    let again = robot(
        &run,
        &replay,
        "r2",
        free_port(),
        &ports[..2],
        &["--timeout-ms", "400"],
    );
    let outs: Vec<Output> = children
        .into_iter()
        .chain(std::iter::once(again))
        .map(|c| finish(c, Duration::from_secs(90)))
        .collect();
    for out in &outs {
        assert_ok(out);
    }
    // After the restart, r0 fuses r2's views and agrees with it again.
    let rejoined = lines(&outs[0])
        .into_iter()
        .filter(|v| v["answered_us"].as_u64().unwrap() > back_us)
        .filter(|v| {
            v["consensus"]["robots"]
                .as_array()
                .unwrap()
                .iter()
                .any(|r| r == "r2")
        })
        .count();
    assert!(rejoined > 5, "{rejoined} answers of r0 with r2 back");
}

#[test]
fn malformed_messages_are_counted_and_ignored() {
    let (_serial, _dir, run, replay) = trained();
    // 30 frames a second: the replay outlasts the injection (which first waits
    // until it is connected to all three).
    let (ports, children) = three_robots(&run, &replay, &["--fps", "30"]);
    let inject = support::example("robot_inject")
        .args(["--robot", "r1", "--rounds", "5", "--run"])
        .arg(&run)
        .args(
            ports
                .iter()
                .flat_map(|p| ["--connect".to_string(), format!("tcp/127.0.0.1:{p}")]),
        )
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let injected = finish(inject, Duration::from_secs(20));
    assert_ok(&injected);
    let outs: Vec<Output> = children
        .into_iter()
        .map(|c| finish(c, Duration::from_secs(90)))
        .collect();
    for out in &outs {
        assert_ok(out);
        let s = status(out);
        let d = &s["status"]["dropped"];
        // 5 rounds of 8 kinds, each counted under its reason (a robot whose
        // link to the injector comes up late misses the first messages).
        for reason in [
            "undecodable",
            "oversized",
            "version",
            "model",
            "dimension",
            "unknown_robot",
            "sender",
            "stale",
        ] {
            let n = d[reason].as_u64().unwrap();
            assert!((1..=5).contains(&n), "{reason}: {s}");
        }
        assert!(!lines(out).is_empty());
    }
}

/// A robot whose fleet never answers says so, at start-up and at the end,
/// and still answers from its own view.
#[test]
fn a_fleet_never_heard_is_warned_about() {
    let (_serial, _dir, run, replay) = trained();
    let lone = hoi()
        .args(["robot", "--robot", "r0", "--run"])
        .arg(&run)
        .arg("--input")
        .arg(&replay)
        .args(["--listen", &format!("tcp/127.0.0.1:{}", free_port())])
        .args(["--startup-ms", "300", "--timeout-ms", "50"])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let out = finish(lone, Duration::from_secs(60));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    assert!(
        err.contains("warning: not heard from r1, r2 within --startup-ms 300"),
        "{err}"
    );
    assert!(
        err.contains("warning: never heard from r1, r2: every answer was made without their views"),
        "{err}"
    );
    assert!(!lines(&out).is_empty(), "no answers: {err}");
}

/// A hostile process floods the fleet with well-formed embeddings and
/// predictions for distinct (sample, frame) keys while three robots run: each
/// answers every frame it saw itself as offline infer does and nothing infer
/// does not, their memory stays bounded, and the window counter accounts for
/// what they did not keep.
///
/// The flood speaks as r1, so it shares r1's queue in the others' inboxes,
/// and a full queue drops its oldest: r1's own messages overflow with it
/// whenever a robot falls 1024 messages (a few ms of flood) behind. A frame
/// only r1 saw then goes unanswered by the others, and waits end by timeout:
/// how many depends on scheduling, so only a robot's own view is held to it.
#[test]
fn a_flood_of_well_formed_messages_keeps_memory_bounded_and_every_answer() {
    let (_serial, _dir, run, replay) = trained();
    let offline = stdout(&run_ok(
        hoi()
            .args(["infer", "--format", "jsonl", "--run"])
            .arg(&run)
            .arg("--input")
            .arg(&replay),
    ));
    // Per robot, the frames offline infer answers, and whether it saw them itself.
    let mut per_robot: HashMap<String, HashMap<Key, bool>> = HashMap::new();
    for l in offline.lines() {
        let v: serde_json::Value = serde_json::from_str(l).unwrap();
        let me = v["robot"].as_str().unwrap();
        let own = v["seen_by"].as_array().unwrap().iter().any(|r| r == me);
        per_robot
            .entry(me.to_string())
            .or_default()
            .insert(key(&v), own);
    }
    let (ports, children) = three_robots(&run, &replay, &["--fps", "30", "--timeout-ms", "10000"]);
    let started = Instant::now();
    let flood = support::example("robot_inject")
        .args(["--robot", "r1", "--rounds", "0", "--flood", FLOOD, "--run"])
        .arg(&run)
        .args(
            ports
                .iter()
                .flat_map(|p| ["--connect".to_string(), format!("tcp/127.0.0.1:{p}")]),
        )
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let outs: Vec<Output> = children
        .into_iter()
        .map(|c| finish(c, Duration::from_secs(180)))
        .collect();
    let flooded = finish(flood, Duration::from_secs(180));
    eprintln!("flood of {FLOOD} messages: {:?}", started.elapsed());
    assert_ok(&flooded);
    let mut heard = Vec::new();
    for out in &outs {
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(out.status.success(), "{err}");
        let s = status(out);
        let me = s["robot"].as_str().unwrap().to_string();
        let offline = &per_robot[&me];
        let answered: std::collections::HashSet<Key> = lines(out).iter().map(key).collect();
        assert_eq!(
            answered.len(),
            lines(out).len(),
            "{me}: a frame answered twice"
        );
        let extra: Vec<&Key> = answered
            .iter()
            .filter(|k| !offline.contains_key(*k))
            .collect();
        assert!(
            extra.is_empty(),
            "{me}: answers infer does not give: {extra:?}; {s}"
        );
        let mut unanswered: Vec<&Key> = offline
            .iter()
            .filter(|(k, own)| **own && !answered.contains(*k))
            .map(|(k, _)| k)
            .collect();
        unanswered.sort();
        assert!(
            unanswered.is_empty(),
            "{me}: frames it saw itself unanswered: {unanswered:?}; {s}"
        );
        let rss = s["status"]["peak_rss_mb"].as_f64().unwrap();
        assert!(rss < PEAK_RSS_MB, "{me}: peak RSS {rss} MB; {s}");
        eprintln!("{me}: {s}");
        if me != "r1" {
            // What reached it is accounted: kept, or dropped for a reason
            // (r1 takes messages under its own name for its own).
            let d = &s["status"]["dropped"];
            let kept = s["status"]["received"].as_u64().unwrap();
            let total = s["status"]["dropped_total"].as_u64().unwrap();
            assert!(
                d["overflow"].as_u64().unwrap() + d["window"].as_u64().unwrap() > 0,
                "{s}"
            );
            heard.push(kept + total);
        }
    }
    let flood: u64 = FLOOD.parse().unwrap();
    // The injector's own zenoh queue may drop some under congestion; most arrive.
    assert!(heard.iter().all(|&h| h > flood / 2), "{heard:?} of {flood}");
}

/// Messages in the flood test (issue 14: a million).
const FLOOD: &str = "1000000";
/// The bound on each robot's peak resident memory during the flood, in MB.
const PEAK_RSS_MB: f64 = 100.0;

/// A slow loris as robot r2: a `Hello` every `every_ms` to the robots on
/// `ports` for `for_ms`, never answering a frame.
fn loris(run: &Path, ports: &[u16], every_ms: u64, for_ms: u64) -> Child {
    fake_r2(
        run,
        ports,
        &[
            "--loris-ms",
            &every_ms.to_string(),
            "--loris-for-ms",
            &for_ms.to_string(),
        ],
    )
}

/// The injector (`examples/robot_inject.rs`) as robot r2, connected to
/// `ports`, with `args`.
fn fake_r2(run: &Path, ports: &[u16], args: &[&str]) -> Child {
    support::example("robot_inject")
        .args(["--robot", "r2", "--rounds", "0", "--run"])
        .arg(run)
        .args(args)
        .args(
            ports
                .iter()
                .flat_map(|p| ["--connect".to_string(), format!("tcp/127.0.0.1:{p}")]),
        )
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap()
}

/// A slow loris: a process that keeps robot r2 "alive" with a `Hello` every
/// timeout − 1 ms but never answers a frame. The others wait for it once (one
/// timeout), then not again until it catches up: they keep their pace.
#[test]
fn a_slow_loris_costs_one_timeout_not_one_a_frame() {
    let (_serial, _dir, run, replay) = trained();
    let text = std::fs::read_to_string(&replay).unwrap();
    let header: Vec<&str> = text.lines().next().unwrap().split(',').collect();
    let (s, f) = (
        header.iter().position(|c| *c == "sample").unwrap(),
        header.iter().position(|c| *c == "frame").unwrap(),
    );
    let ticks: std::collections::HashSet<(String, String)> = text
        .lines()
        .skip(1)
        .map(|l| {
            let v: Vec<&str> = l.split(',').collect();
            (v[s].to_string(), v[f].to_string())
        })
        .collect();
    let timeout_ms = 300u64;
    let ports: Vec<u16> = (0..2).map(|_| free_port()).collect();
    // No lag rule to hide behind: a robot far behind would stop being waited
    // for anyway after --max-lag-frames.
    let extra = [
        "--fps",
        "30",
        "--timeout-ms",
        "300",
        "--max-lag-frames",
        "1000000",
    ];
    let started = Instant::now();
    let r0 = robot(&run, &replay, "r0", ports[0], &[], &extra);
    let r1 = robot(&run, &replay, "r1", ports[1], &ports[..1], &extra);
    let loris = loris(&run, &ports, timeout_ms - 1, 60_000);
    let outs: Vec<Output> = [r0, r1]
        .into_iter()
        .map(|c| finish(c, Duration::from_secs(120)))
        .collect();
    let elapsed = started.elapsed();
    let mut loris = loris;
    let _ = loris.kill();
    let _ = loris.wait();
    // The replay's pace, plus start-up, one timeout per wait at most once, and
    // slack for a loaded machine; a timeout a frame would be ticks × 0.3 s.
    let bound = Duration::from_secs_f64(ticks.len() as f64 / 30.0 + 10.0);
    assert!(
        elapsed < bound,
        "{} ticks took {elapsed:?} (bound {bound:?}): the loris stalled the fleet",
        ticks.len()
    );
    assert!(
        (ticks.len() as f64) * (timeout_ms as f64) / 1000.0 > bound.as_secs_f64(),
        "the test can tell a stall from a pace"
    );
    for out in &outs {
        assert_ok(out);
        assert!(!lines(out).is_empty());
    }
}

/// A client robot started before its router waits for it (zenoh's client
/// default would give up at once) and the two then share their views.
#[test]
fn a_client_started_before_its_router_waits_for_it() {
    let (_serial, _dir, run, replay) = trained();
    let (router_port, client_port) = (free_port(), free_port());
    let client = robot(
        &run,
        &replay,
        "r1",
        client_port,
        &[router_port],
        &["--mode", "client"],
    );
    std::thread::sleep(Duration::from_millis(1500));
    let router = robot(&run, &replay, "r0", router_port, &[], &["--mode", "router"]);
    let client = finish(client, Duration::from_secs(60));
    let router = finish(router, Duration::from_secs(60));
    for (name, out) in [("client", &client), ("router", &router)] {
        assert!(
            out.status.success(),
            "{name}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
    }
    // Each heard the other (the third robot of the model never runs).
    for (out, other) in [(&client, "r0"), (&router, "r1")] {
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(
            status(out)["status"]["received"].as_u64().unwrap() > 0,
            "{err}"
        );
        assert!(!err.contains(&format!("never heard from {other}")), "{err}");
        assert!(!lines(out).is_empty(), "{err}");
    }
}

/// The replay's frames in order (each frame's rows) and its header.
fn frames_of(replay: &Path) -> (String, Vec<Vec<String>>) {
    let text = std::fs::read_to_string(replay).unwrap();
    let mut rows = text.lines();
    let header = rows.next().unwrap().to_string();
    let mut frames: Vec<Vec<String>> = Vec::new();
    let mut last = None;
    for row in rows {
        let v: Vec<&str> = row.split(',').collect();
        let k = (v[0].to_string(), v[2].to_string());
        if last.as_ref() != Some(&k) {
            frames.push(Vec::new());
            last = Some(k);
        }
        frames.last_mut().unwrap().push(row.to_string());
    }
    (header, frames)
}

/// Robots r0, r1, … (one per `offsets`) reading `--input -`, each connected
/// to the ones before it, with `--startup-ms 2000` and `extra(i)`; from 3 s
/// after their start, frame i (its rows, then an empty line) goes to robot r
/// at t0 + i·`period` + `offsets[r]`. `meanwhile(ports)` starts at t0 (a
/// process killed once the robots are done). Their outputs, drained as they
/// run (a full pipe would stall them).
fn fed_robots(
    run: &Path,
    header: &str,
    frames: &[Vec<String>],
    period: Duration,
    offsets: &[Duration],
    extra: &dyn Fn(usize) -> Vec<&'static str>,
    meanwhile: impl FnOnce(&[u16]) -> Option<Child>,
) -> Vec<Output> {
    use std::io::Write;
    let ports: Vec<u16> = offsets.iter().map(|_| free_port()).collect();
    let mut robots: Vec<Child> = (0..offsets.len())
        .map(|i| {
            let mut c = hoi();
            c.args(["robot", "--run"])
                .arg(run)
                .args(["--robot", &format!("r{i}"), "--input", "-"])
                .args(["--listen", &format!("tcp/127.0.0.1:{}", ports[i])])
                .args(["--startup-ms", "2000"])
                .args(extra(i));
            for p in &ports[..i] {
                c.args(["--connect", &format!("tcp/127.0.0.1:{p}")]);
            }
            c.stdin(Stdio::piped())
                .stdout(Stdio::piped())
                .stderr(Stdio::piped())
                .spawn()
                .unwrap()
        })
        .collect();
    let t0 = Instant::now() + Duration::from_secs(3);
    let feeders: Vec<_> = robots
        .iter_mut()
        .zip(offsets)
        .map(|(child, &offset)| {
            let mut stdin = child.stdin.take().unwrap();
            let (frames, header) = (frames.to_vec(), header.to_string());
            std::thread::spawn(move || {
                // A robot that died shows in its output, not as a panic here.
                let _ = writeln!(stdin, "{header}");
                for (i, rows) in frames.iter().enumerate() {
                    let at = t0 + period * i as u32 + offset;
                    std::thread::sleep(at.saturating_duration_since(Instant::now()));
                    if writeln!(stdin, "{}\n", rows.join("\n"))
                        .and_then(|()| stdin.flush())
                        .is_err()
                    {
                        break;
                    }
                }
            })
        })
        .collect();
    let running: Vec<_> = robots
        .into_iter()
        .map(|c| std::thread::spawn(move || finish(c, Duration::from_secs(60))))
        .collect();
    std::thread::sleep(t0.saturating_duration_since(Instant::now()));
    let other = meanwhile(&ports);
    for f in feeders {
        f.join().unwrap();
    }
    let outs = running.into_iter().map(|r| r.join().unwrap()).collect();
    if let Some(mut other) = other {
        let _ = other.kill();
        let _ = other.wait();
    }
    outs
}

/// A slow loris (alive, never answering) joins mid-replay: r0 and r1 each
/// wait for it once, r1 (`--timeout-ms 600`) longer than r0 (300), so r1
/// answers that frame after r0's deadline and is late for r0. Once r1, which
/// runs a little behind r0, keeps up again, r0 waits for it again: r0's
/// consensus has r1 back. (r1 used to stay late for good: a late robot came
/// back only if it was ahead of the others when they ticked.)
#[test]
fn a_robot_late_once_is_waited_for_again_once_it_keeps_up() {
    let (_serial, _dir, run, replay) = trained();
    let text = std::fs::read_to_string(&replay).unwrap();
    let mut rows = text.lines();
    let header = rows.next().unwrap().to_string();
    let col = |name: &str| header.split(',').position(|c| c == name).unwrap();
    let (sample_col, frame_col, robot_col) = (col("sample"), col("frame"), col("robot"));
    // The replay's frames in order, where r0 and r1 both see what the
    // frame's first robot sees (so both answer every frame once T steps
    // fit), and the index of each (sample, frame).
    let mut frames: Vec<Vec<String>> = Vec::new();
    let mut index: HashMap<(String, u64), usize> = HashMap::new();
    let mut first_robot = String::new();
    for row in rows {
        let mut v: Vec<&str> = row.split(',').collect();
        let k = (
            v[sample_col].to_string(),
            v[frame_col].parse::<u64>().unwrap(),
        );
        if let std::collections::hash_map::Entry::Vacant(e) = index.entry(k) {
            e.insert(frames.len());
            frames.push(Vec::new());
            first_robot = v[robot_col].to_string();
        }
        if v[robot_col] == first_robot {
            let frame = frames.last_mut().unwrap();
            for id in ["r0", "r1"] {
                v[robot_col] = id;
                frame.push(v.join(","));
            }
        }
    }
    assert!(frames.len() > 100, "{} frames", frames.len());
    // r2 is the loris, which comes later: both wait --startup-ms for it.
    // Frame i goes to r0 at t0 + i·P and to r1 30 ms later.
    let outs = fed_robots(
        &run,
        &header,
        &frames,
        Duration::from_millis(60),
        &[Duration::ZERO, Duration::from_millis(30)],
        &|i| vec!["--timeout-ms", if i == 0 { "300" } else { "600" }],
        // The loris speaks from about a second into the replay, for 2 s.
        |ports| Some(loris(&run, ports, 299, 2000)),
    );
    let (r0, r1) = (&outs[0], &outs[1]);
    for out in [r0, r1] {
        assert_ok(out);
    }
    // r0's answers in frame order: index, and whether r1's prediction took part.
    let mut answers: Vec<(usize, bool)> = lines(r0)
        .iter()
        .map(|v| {
            let i = index[&(
                v["sample"].as_str().unwrap().to_string(),
                v["frame"].as_u64().unwrap(),
            )];
            let robots = v["consensus"]["robots"].as_array().unwrap();
            assert!(!robots.iter().any(|r| r == "r2"), "the loris voted: {v}");
            (i, robots.iter().any(|r| r == "r1"))
        })
        .collect();
    answers.sort_unstable();
    let summary = format!("{answers:?}");
    // Where r1 first missed r0's deadline (waiting for the loris).
    let episode = answers
        .iter()
        .position(|a| !a.1)
        .unwrap_or_else(|| panic!("r1 was never late: {summary}"));
    // r1's 600 ms wait leaves it ten frames behind, which it catches up.
    let after = &answers[(episode + 20).min(answers.len())..];
    let with_r1 = after.iter().filter(|a| a.1).count();
    assert!(after.len() >= 30, "{summary}");
    // 70 %: a load spike past r0's timeout may cost a few frames; with the
    // return rule planted out, 41 of 95.
    assert!(
        with_r1 * 10 >= after.len() * 7,
        "{with_r1} of {} answers with r1 after the loris: {summary}",
        after.len()
    );
}

/// A robot that will not predict a frame (it has had no rows of the sample
/// yet) says so with its view, so the others answer without waiting for its
/// next frame: three robots fed each frame together, 100 ms apart, answer
/// within a fraction of that where another robot has not appeared yet
/// (before, they waited for that robot's next frame: about 100 ms).
#[test]
fn a_robot_that_will_not_predict_is_not_waited_for() {
    let (_serial, _dir, run, replay) = trained();
    let (header, frames) = frames_of(&replay);
    // Per frame index: the robots that have had rows of its sample so far.
    let mut appeared: Vec<std::collections::HashSet<String>> = Vec::new();
    let mut seen = std::collections::HashSet::new();
    let mut sample = String::new();
    for rows in &frames {
        let v: Vec<&str> = rows[0].split(',').collect();
        if v[0] != sample {
            sample = v[0].to_string();
            seen.clear();
        }
        seen.extend(
            rows.iter()
                .map(|r| r.split(',').nth(3).unwrap().to_string()),
        );
        appeared.push(seen.clone());
    }
    let index: HashMap<(String, u64), usize> = frames
        .iter()
        .enumerate()
        .map(|(i, rows)| {
            let v: Vec<&str> = rows[0].split(',').collect();
            ((v[0].to_string(), v[2].parse().unwrap()), i)
        })
        .collect();
    let outs = fed_robots(
        &run,
        &header,
        &frames,
        Duration::from_millis(100),
        &[Duration::ZERO; 3],
        &|_| vec![],
        |_| None,
    );
    for out in &outs {
        assert_ok(out);
    }
    // The answers of robots at frames where another robot has not appeared.
    let mut took_ms: Vec<f64> = Vec::new();
    for v in outs.iter().flat_map(lines) {
        let i = index[&(
            v["sample"].as_str().unwrap().to_string(),
            v["frame"].as_u64().unwrap(),
        )];
        if appeared[i].len() < 3 {
            let us = v["answered_us"].as_u64().unwrap() - v["sent_us"].as_u64().unwrap();
            took_ms.push(us as f64 / 1000.0);
        }
    }
    took_ms.sort_by(f64::total_cmp);
    assert!(took_ms.len() >= 20, "{took_ms:?}");
    let median = took_ms[took_ms.len() / 2];
    assert!(median < 50.0, "median {median} ms: {took_ms:?}");
}

/// A peer that sends its view of every frame at once but never a
/// prediction (here r2, echoing r0's frames) is late for r0's consensus
/// once, then not waited for again: its views coming in time do not bring it
/// back into the wait it keeps missing. (Brought back by each view, it cost
/// a timeout a frame.)
#[test]
fn a_peer_that_never_predicts_costs_one_timeout_not_one_a_frame() {
    let (_serial, _dir, run, replay) = trained();
    let ports: Vec<u16> = (0..2).map(|_| free_port()).collect();
    let extra = ["--fps", "30", "--timeout-ms", "300"];
    let r0 = robot(&run, &replay, "r0", ports[0], &[], &extra);
    let r1 = robot(&run, &replay, "r1", ports[1], &ports[..1], &extra);
    let mut echo = fake_r2(
        &run,
        &ports,
        &["--echo-views-of", "r0", "--echo-for-ms", "60000"],
    );
    let outs: Vec<Output> = [r0, r1]
        .into_iter()
        .map(|c| finish(c, Duration::from_secs(120)))
        .collect();
    let _ = echo.kill();
    let _ = echo.wait();
    for out in &outs {
        assert_ok(out);
        assert!(!lines(out).is_empty());
    }
    // Each robot waits the whole timeout once, at the frame where r2
    // becomes late with its predictions (one more is allowed: a load spike
    // past a deadline). Brought back by each of its views, r2 cost a
    // timeout a frame (20 of 20 answers).
    for out in &outs {
        let stalled: Vec<u64> = lines(out)
            .iter()
            .map(|v| v["answered_us"].as_u64().unwrap() - v["sent_us"].as_u64().unwrap())
            .filter(|us| *us >= 290_000)
            .collect();
        let answers = lines(out).len();
        assert!(answers >= 10, "{answers} answers");
        assert!(
            stalled.len() <= 2,
            "{} of {answers} answers took the whole timeout",
            stalled.len()
        );
    }
}

/// `hoi robot` `id` of `run` on `replay`, listening on `port` and connected
/// to `connect`, waiting long for its fleet's messages (answers that do not
/// depend on timing) and 2 s at start-up for robots that never come.
fn patient_robot(run: &Path, replay: &Path, id: &str, port: u16, connect: &[u16]) -> Child {
    fleet_robot(run, replay, id, port, connect, None)
}

/// A patient robot on `tcp` loopback, or on `tls` with the certificates of
/// the fleet folder `tls` (and 10 s at start-up: TLS links take longer to come up).
fn fleet_robot(
    run: &Path,
    replay: &Path,
    id: &str,
    port: u16,
    connect: &[u16],
    tls: Option<&Path>,
) -> Child {
    let (protocol, startup) = if tls.is_some() {
        ("tls", "10000")
    } else {
        ("tcp", "2000")
    };
    let mut c = hoi();
    c.args(["robot", "--run"])
        .arg(run)
        .args(["--robot", id, "--input"])
        .arg(replay)
        .args(["--listen", &format!("{protocol}/127.0.0.1:{port}")])
        .args(["--startup-ms", startup, "--timeout-ms", "10000"]);
    if let Some(dir) = tls {
        c.arg("--tls").arg(dir);
    }
    for p in connect {
        c.args(["--connect", &format!("{protocol}/127.0.0.1:{p}")]);
    }
    c.stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap()
}

/// The hostile fleet member (`tests/peers/zenoh_spoofer.py`: PyPI's
/// `eclipse-zenoh` and `cbor2`, none of hoi's code) connected to `endpoint`,
/// speaking as r2 for up to a minute, with `args`.
fn spoofer(endpoint: &str, args: &[&str]) -> Child {
    let script = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/peers/zenoh_spoofer.py");
    Command::new("timeout")
        .args(["-k", "5", "90", "python3"])
        .arg(script)
        .args(["--connect", endpoint, "--as", "r2", "--seconds", "60"])
        .args(args)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap()
}

/// Stops a [`spoofer`]; the counts it prints of itself.
fn stop_spoofer(a: Child) -> serde_json::Value {
    Command::new("kill")
        .args(["-TERM", &a.id().to_string()])
        .status()
        .unwrap();
    let out = finish(a, Duration::from_secs(30));
    assert!(
        out.status.success(),
        "the spoofer failed (pip install eclipse-zenoh cbor2): {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_str(stdout(&out).trim()).unwrap()
}

/// Patient robots r0 and r1 on plaintext loopback, with a [`spoofer`] of
/// `attack`'s arguments connected to r0 when there is one: r0's output, its
/// peak RSS (KiB), and what the spoofer counted.
fn pair_under(
    run: &Path,
    replay: &Path,
    attack: Option<&[&str]>,
) -> (Output, u64, Option<serde_json::Value>) {
    let ports = [free_port(), free_port()];
    let r0 = patient_robot(run, replay, "r0", ports[0], &[]);
    let attacker = attack.map(|args| spoofer(&format!("tcp/127.0.0.1:{}", ports[0]), args));
    // The attacker joins before the robots start talking.
    std::thread::sleep(Duration::from_millis(300));
    let r1 = patient_robot(run, replay, "r1", ports[1], &[ports[0]]);
    let peak = peak_rss_kib(r0.id());
    let (o0, o1) = (
        finish(r0, Duration::from_secs(90)),
        finish(r1, Duration::from_secs(90)),
    );
    let peak = peak.join().unwrap();
    assert_ok(&o0);
    assert_ok(&o1);
    (o0, peak, attacker.map(stop_spoofer))
}

/// Issue 30: a hostile fleet member written apart from hoi (PyPI's
/// `eclipse-zenoh` and `cbor2`, `tests/peers/zenoh_spoofer.py`) answers
/// every frame it hears as robot r2 with `[1e30, 0, 0, 0]`, and a view of
/// r2's whose every value is 1e6 (finite, of the right size). Its votes are
/// not probability vectors and its views are far beyond the bound the card
/// learned from training: r0 drops and counts every one, and answers exactly
/// as the same two robots do without it.
#[test]
fn a_vote_that_is_not_a_probability_vector_is_dropped_and_changes_nothing() {
    let (_serial, _dir, run, replay) = trained();
    let (honest, _, _) = pair_under(&run, &replay, None);
    let attack = ["--probabilities", "[1e30, 0, 0, 0]", "--embedding", "1e6"];
    let (attacked, _, spoofed) = pair_under(&run, &replay, Some(&attack));
    let lies = spoofed.unwrap()["lies"].as_u64().unwrap();
    let answers = |o: &Output| -> Vec<(Key, serde_json::Value)> {
        lines(o)
            .into_iter()
            .map(|v| (key(&v), v["consensus"].clone()))
            .collect()
    };
    let (want, got) = (answers(&honest), answers(&attacked));
    assert!(want.len() >= 15, "{} answers", want.len());
    assert_eq!(got.len(), want.len());
    for ((k, a), (k2, b)) in want.iter().zip(&got) {
        assert_eq!(k, k2);
        assert_eq!(a["robots"], b["robots"], "{k:?}");
        assert_eq!(a["label"], b["label"], "{k:?}");
        for (label, p) in a["probabilities"].as_object().unwrap() {
            let q = b["probabilities"][label].as_f64().unwrap();
            assert!((q - p.as_f64().unwrap()).abs() < 1e-6, "{k:?} {label}");
        }
    }
    let dropped = status(&attacked)["status"]["dropped"]["range"]
        .as_u64()
        .unwrap();
    // A vote and a view for each lie.
    assert!(
        lies > 20 && dropped > 40,
        "{lies} lies, {dropped} dropped as out of range"
    );
    assert!(dropped <= 2 * lies);
}

/// Issue 34 item 10: a robot whose rows are not in its input says so,
/// naming the robots the input has, instead of a bare status line.
#[test]
fn a_robot_with_no_rows_of_its_own_says_so() {
    let (_serial, dir, run, replay) = trained();
    let text = std::fs::read_to_string(&replay).unwrap();
    let header = text.lines().next().unwrap();
    let robot = header.split(',').position(|c| c == "robot").unwrap();
    let only_r0: Vec<&str> = text
        .lines()
        .skip(1)
        .filter(|l| l.split(',').nth(robot) == Some("r0"))
        .collect();
    let file = dir.path().join("r0-only.csv");
    std::fs::write(&file, format!("{header}\n{}\n", only_r0.join("\n"))).unwrap();
    let child = hoi()
        .args(["robot", "--robot", "r1", "--run"])
        .arg(&run)
        .arg("--input")
        .arg(&file)
        .args(["--listen", &format!("tcp/127.0.0.1:{}", free_port())])
        .args(["--startup-ms", "200", "--timeout-ms", "50"])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let out = finish(child, Duration::from_secs(60));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    assert!(
        err.contains("r0-only.csv has no row of robot \"r1\" (its robot column names \"r0\")"),
        "{err}"
    );
}

/// Robot `id` of a TLS fleet: listening on `tls/127.0.0.1:port`, connected
/// to the `connect` ports, with the certificates of `fleet`.
fn tls_robot(
    run: &Path,
    replay: &Path,
    fleet: &Path,
    id: &str,
    port: u16,
    connect: &[u16],
) -> Child {
    fleet_robot(run, replay, id, port, connect, Some(fleet))
}

/// Each robot's answers, by robot and key, with their consensus.
fn answers_of(outs: &[Output]) -> BTreeMap<(usize, Key), serde_json::Value> {
    let mut all = BTreeMap::new();
    for (i, o) in outs.iter().enumerate() {
        assert_ok(o);
        for v in lines(o) {
            all.insert((i, key(&v)), v);
        }
    }
    all
}

/// Issue 30: `hoi fleet certs` makes a fleet CA and one certificate per
/// robot; three robots on mutual TLS with them answer as the same three on
/// plaintext loopback: the same frames, and at least nine answers in ten
/// the same to 1e-6 (the others are start-up frames where a peer's view
/// came after the deadline). A link off this machine without TLS is
/// refused unless `--insecure` says so.
#[test]
fn a_tls_fleet_answers_as_the_plaintext_fleet() {
    let (_serial, dir, run, replay) = trained();
    let fleet = dir.path().join("fleet");
    let made = run_ok(
        hoi()
            .args(["fleet", "certs", "--robots", "r0,r1,r2", "--out"])
            .arg(&fleet),
    );
    assert!(
        String::from_utf8_lossy(&made.stderr).contains("keep ca.key off the robots"),
        "{made:?}"
    );
    for f in ["ca.pem", "ca.key", "r0.pem", "r0.key", "r1.pem", "r2.key"] {
        assert!(fleet.join(f).is_file(), "{f}");
    }
    use std::os::unix::fs::PermissionsExt;
    let mode = |f: &str| {
        std::fs::metadata(fleet.join(f))
            .unwrap()
            .permissions()
            .mode()
            & 0o777
    };
    assert_eq!(mode("r0.key"), 0o600);
    assert_eq!(mode("ca.key"), 0o600);
    assert_eq!(
        std::fs::metadata(&fleet).unwrap().permissions().mode() & 0o777,
        0o700
    );
    // Certificates are not replaced by accident.
    let again = run_fails(
        hoi()
            .args(["fleet", "certs", "--robots", "r0", "--out"])
            .arg(&fleet),
    );
    assert!(
        again.contains("already holds ca.pem, ca.key, r0.pem, r0.key: pass --force"),
        "{again}"
    );
    let plain = {
        let (_, children) = three_robots(&run, &replay, &["--timeout-ms", "10000"]);
        let outs: Vec<Output> = children
            .into_iter()
            .map(|c| finish(c, Duration::from_secs(60)))
            .collect();
        answers_of(&outs)
    };
    let tls = {
        let ports = [free_port(), free_port(), free_port()];
        let children = vec![
            tls_robot(&run, &replay, &fleet, "r0", ports[0], &[]),
            tls_robot(&run, &replay, &fleet, "r1", ports[1], &[ports[0]]),
            tls_robot(&run, &replay, &fleet, "r2", ports[2], &[ports[0], ports[1]]),
        ];
        // zenoh on one thread under --tls (docs/robots.md: its TLS link is
        // polled from two threads otherwise, eclipse-zenoh/zenoh#2557): hoi
        // starts itself again with ZENOH_RUNTIME set, in the same process.
        let pid = children[0].id();
        let started = Instant::now();
        while !std::fs::read(format!("/proc/{pid}/environ"))
            .unwrap_or_default()
            .split(|b| *b == 0)
            .any(|v| v.starts_with(b"ZENOH_RUNTIME=(rx: (handover: tx)"))
        {
            assert!(
                started.elapsed() < Duration::from_secs(10),
                "--tls: hoi robot did not put zenoh on one thread"
            );
            std::thread::sleep(Duration::from_millis(5));
        }
        let outs: Vec<Output> = children
            .into_iter()
            .map(|c| finish(c, Duration::from_secs(60)))
            .collect();
        for o in &outs {
            assert_eq!(status(o)["status"]["dropped_total"], 0, "{}", status(o));
            let err = String::from_utf8_lossy(&o.stderr);
            assert!(err.contains("listening on [\"tls/127.0.0.1:"), "{err}");
        }
        answers_of(&outs)
    };
    assert!(plain.len() > 50, "{} answers", plain.len());
    // A robot that falls behind skips frames to keep pace, on either
    // transport: the frames both fleets answered are nearly all of them.
    let shared = plain.keys().filter(|k| tls.contains_key(k)).count();
    assert!(
        shared * 100 >= plain.len() * 95 && shared * 100 >= tls.len() * 95,
        "{shared} answers in common of {} (plaintext) and {} (TLS)",
        plain.len(),
        tls.len()
    );
    // A robot's answer is the same on either transport once every view it
    // fuses came before its deadline; at start-up a peer's view can miss it
    // (a few early frames, differently from run to run), so nearly every
    // answer, not every one, is the same to 1e-6, label, views fused
    // (`seen_by`), probabilities and consensus alike.
    let close = |x: &serde_json::Value, y: &serde_json::Value| {
        x.as_object()
            .unwrap()
            .iter()
            .all(|(label, p)| (y[label].as_f64().unwrap() - p.as_f64().unwrap()).abs() < 1e-6)
    };
    let mut same = 0;
    let mut differ = Vec::new();
    for (k, a) in &plain {
        let Some(b) = tls.get(k) else { continue };
        let (x, y) = (&a["consensus"], &b["consensus"]);
        if a["label"] == b["label"]
            && a["seen_by"] == b["seen_by"]
            && close(&a["probabilities"], &b["probabilities"])
            && x["robots"] == y["robots"]
            && x["label"] == y["label"]
            && close(&x["probabilities"], &y["probabilities"])
        {
            same += 1;
        } else {
            differ.push(k.clone());
        }
    }
    eprintln!("TLS against plaintext: {same} of {shared} answers the same; differing: {differ:?}");
    assert!(
        same * 10 >= shared * 9,
        "{same} of {shared} answers the same; differing: {differ:?}"
    );
    // Off loopback, plaintext is refused by name; --insecure accepts it.
    let refusal = |extra: &[&std::ffi::OsStr]| {
        run_fails(
            hoi()
                .args(["robot", "--robot", "r0", "--run"])
                .arg(&run)
                .arg("--input")
                .arg(&replay)
                .args(extra),
        )
    };
    let port = free_port();
    let listen = format!("tcp/0.0.0.0:{port}");
    let refused = refusal(&["--listen".as_ref(), listen.as_ref()]);
    assert!(
        refused.contains(&format!(
            "tcp/0.0.0.0:{port}: a fleet link off this machine without TLS"
        )),
        "{refused}"
    );
    let refused = refusal(&["--connect".as_ref(), "tcp/192.0.2.7:7447".as_ref()]);
    assert!(
        refused.contains("tcp/192.0.2.7:7447: a fleet link off this machine"),
        "{refused}"
    );
    let missing = refusal(&["--tls".as_ref(), dir.path().as_os_str()]);
    assert!(
        missing.contains(
            "no ca.pem there: make the fleet's certificates with hoi fleet certs --robots r0,r1,r2"
        ),
        "{missing}"
    );
}

/// Issue 30, TLS: a fleet member holding r1's certificate that votes as r2
/// (valid probability vectors this time, which would pass every check of
/// the message itself) is stopped by access control: no vote of "r2" ever
/// reaches r0's consensus. A stranger with the CA but no certificate of its
/// own cannot join: it hears nothing.
#[test]
fn a_certificate_speaks_for_its_own_robot_only() {
    let (_serial, dir, run, replay) = trained();
    let fleet = dir.path().join("fleet");
    run_ok(
        hoi()
            .args(["fleet", "certs", "--robots", "r0,r1,r2", "--out"])
            .arg(&fleet),
    );
    let attack = |port: u16, cert: &str| {
        spoofer(
            &format!("tls/127.0.0.1:{port}"),
            &[
                "--probabilities",
                "[1, 0, 0, 0]",
                "--tls",
                fleet.to_str().unwrap(),
                "--cert",
                cert,
            ],
        )
    };
    let fleet_run = |cert: Option<&str>| -> (Output, Option<serde_json::Value>) {
        let ports = [free_port(), free_port()];
        let r0 = tls_robot(&run, &replay, &fleet, "r0", ports[0], &[]);
        let attacker = cert.map(|c| attack(ports[0], c));
        // Give the attacker time to join before the robots start talking.
        std::thread::sleep(Duration::from_millis(500));
        let r1 = tls_robot(&run, &replay, &fleet, "r1", ports[1], &[ports[0]]);
        let (o0, o1) = (
            finish(r0, Duration::from_secs(90)),
            finish(r1, Duration::from_secs(90)),
        );
        assert_ok(&o0);
        assert_ok(&o1);
        (o0, attacker.map(stop_spoofer))
    };
    // Every consensus r0 gave is of r0 and r1 alone: the votes r1's
    // certificate sent as r2 never reached it (with the access control
    // planted out, r2 is in r0's consensus from the first frame).
    let (attacked, spoofer) = fleet_run(Some("r1"));
    let spoofer = spoofer.unwrap();
    let answers = lines(&attacked);
    assert!(answers.len() >= 15, "{} answers", answers.len());
    for v in &answers {
        let robots = v["consensus"]["robots"].as_array().unwrap();
        assert!(
            !robots.iter().any(|r| r == "r2"),
            "r1's certificate voted as r2: {v}"
        );
    }
    // It was in the fleet (it heard the views and answered them) and r0
    // never saw its votes: dropped by zenoh's access control, not by hoi.
    assert!(spoofer["heard"].as_u64().unwrap() > 20, "{spoofer}");
    assert!(spoofer["lies"].as_u64().unwrap() > 20, "{spoofer}");
    assert_eq!(
        status(&attacked)["status"]["dropped_total"],
        0,
        "{}",
        status(&attacked)
    );
    // Without a certificate: no link, nothing heard.
    let (_, stranger) = fleet_run(Some("none"));
    let stranger = stranger.unwrap();
    assert_eq!(stranger["heard"], 0, "{stranger}");
}

/// The largest resident set process `pid` reaches, read from /proc until
/// it exits.
fn peak_rss_kib(pid: u32) -> std::thread::JoinHandle<u64> {
    std::thread::spawn(move || {
        let mut peak = 0;
        while let Ok(status) = std::fs::read_to_string(format!("/proc/{pid}/status")) {
            if let Some(kib) = status
                .lines()
                .find(|l| l.starts_with("VmHWM:"))
                .and_then(|l| l.split_whitespace().nth(1)?.parse::<u64>().ok())
            {
                peak = peak.max(kib);
            }
            if status.contains("State:\tZ") {
                break;
            }
            std::thread::sleep(Duration::from_millis(50));
        }
        peak
    })
}

/// Issue 30: hostile traffic from a peer written apart from hoi (as r2, a
/// robot of the model that is not running): ten `Done` for each view it
/// hears, views 100 000 frames ahead, valid votes stamped a minute ago (a
/// replay), and, after fifteen votes and ten far-ahead views, one 64 MiB message (zenoh refuses it
/// before reassembling it and closes the attacker's link). r0 answers exactly
/// as without it, counts the far-ahead views (`window`) and the replays
/// (`stale`), and its memory stays as it was (measured: 24.4 MB without the
/// attacker, 26.0 MB with it).
#[test]
fn hostile_traffic_changes_no_answer() {
    let (_serial, _dir, run, replay) = trained();
    let (honest, quiet_peak, _) = pair_under(&run, &replay, None);
    let attack = ["--probabilities", "[1, 0, 0, 0]", "--hostile"];
    let (attacked, peak, spoofed) = pair_under(&run, &replay, Some(&attack));
    eprintln!("r0's peak RSS: {quiet_peak} KiB alone, {peak} KiB attacked");
    for p in [quiet_peak, peak] {
        assert!(p < 300 * 1024, "r0's peak RSS {p} KiB");
    }
    let v = spoofed.unwrap();
    assert!(v["lies"].as_u64().unwrap() >= 15, "{v}");
    let ahead = v["ahead"].as_u64().unwrap();
    assert!(ahead >= 10, "{v}");
    let answers = |o: &Output| -> Vec<(Key, serde_json::Value, serde_json::Value)> {
        lines(o)
            .into_iter()
            .map(|v| (key(&v), v["consensus"].clone(), v["seen_by"].clone()))
            .collect()
    };
    let (want, got) = (answers(&honest), answers(&attacked));
    assert!(want.len() >= 15, "{} answers", want.len());
    assert_eq!(got, want);
    let dropped = &status(&attacked)["status"]["dropped"];
    // Each far-ahead view: dropped on arrival, or, if it came before r0
    // started the sample, when r0 starts it (the last may be lost with the
    // link the huge message closes).
    assert!(
        dropped["window"].as_u64().unwrap() + 2 >= ahead,
        "{dropped}, {ahead} views sent far ahead"
    );
    // Each replayed vote (the last few may be lost with the link the huge
    // message closes).
    assert!(dropped["stale"].as_u64().unwrap() >= 10, "{dropped}");
}
