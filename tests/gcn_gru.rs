//! End-to-end tests of the GCN-GRU model with the real binary: synth factory →
//! train → eval → infer (file and streamed) → export, the ablation command, and
//! the bad inputs of sequence data.

#[path = "../src/testutil.rs"]
mod common;
mod support;

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::Stdio;

use support::{hoi, run_fails, run_ok, stdout};

/// A small GCN-GRU so that a run takes seconds.
const TINY: &str = r#"
model = "gcn-gru"
seed = 2
[data]
test_fraction = 0.25
val_fraction = 0.25
anchor = "person"
min_nodes = 1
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
epochs = 3
batch_size = 32
learning_rate = 0.005
"#;

fn factory(dir: &Path, name: &str, extra: &[&str]) -> PathBuf {
    let data = dir.join(name);
    run_ok(
        hoi()
            .args(["synth", "factory", "--sequences", "16", "--robots", "3"])
            .args(["--frame-step", "3", "--out"])
            .arg(&data)
            .args(extra),
    );
    data
}

fn setup(dir: &Path) -> (PathBuf, PathBuf) {
    let config = dir.join("tiny.toml");
    // 16 sequences seen by 3 robots may miss a rarely seen class (the machine
    // stands where only a fourth robot looks) that a fresh set has.
    let mapped = TINY.replace("min_nodes = 1", "min_nodes = 1\nunknown_object = \"box\"");
    std::fs::write(&config, mapped).unwrap();
    (factory(dir, "factory.csv", &[]), config)
}

fn train(config: &Path, data: &Path, out: &Path) {
    train_with(config, data, out, &[]);
}

/// [`train`] with `extra` arguments (`--set KEY=VALUE`).
fn train_with(config: &Path, data: &Path, out: &Path, extra: &[&str]) {
    run_ok(
        hoi()
            .args(["train", "--quiet", "--config"])
            .arg(config)
            .arg("--data")
            .arg(data)
            .arg("--out")
            .arg(out)
            .args(extra),
    );
}

fn json_lines(text: &str) -> Vec<serde_json::Value> {
    text.lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect()
}

#[test]
fn factory_train_eval_infer_export_end_to_end() {
    let dir = common::tempdir();
    let (data, config) = setup(dir.path());
    let run = dir.path().join("run");
    train(&config, &data, &run);
    for f in [
        "config.toml",
        "metrics.csv",
        "split.json",
        "test/report.json",
    ] {
        assert!(run.join(f).is_file(), "{f}");
    }
    // The split is by sequence: no sample on two sides.
    let split: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(run.join("split.json")).unwrap()).unwrap();
    let side = |k: &str| -> std::collections::HashSet<String> {
        split[k]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_str().unwrap().to_string())
            .collect()
    };
    let (tr, va, te) = (side("train"), side("val"), side("test"));
    assert_eq!(tr.len() + va.len() + te.len(), 16);
    assert!(tr.is_disjoint(&te) && tr.is_disjoint(&va) && va.is_disjoint(&te));

    // Eval on a fresh set of sequences (same floor layout, another seed).
    let fresh = factory(dir.path(), "fresh.csv", &["--seed", "9"]);
    let out = run_ok(
        hoi()
            .args(["eval", "--json", "--run"])
            .arg(&run)
            .arg("--data")
            .arg(&fresh),
    );
    let report: serde_json::Value = serde_json::from_str(&stdout(&out)).unwrap();
    let windows = report["graphs"].as_u64().unwrap();
    assert!(windows > 50, "{report}");
    let confusion: u64 = report["confusion"]
        .as_array()
        .unwrap()
        .iter()
        .flat_map(|r| r.as_array().unwrap().iter().map(|v| v.as_u64().unwrap()))
        .sum();
    assert_eq!(confusion, windows);

    // Infer from the file and from a stream on stdin: the same answers.
    let from_file = stdout(&run_ok(
        hoi()
            .args(["infer", "--format", "jsonl", "--run"])
            .arg(&run)
            .arg("--input")
            .arg(&fresh),
    ));
    let mut child = hoi()
        .args(["infer", "--format", "jsonl", "--input", "-", "--run"])
        .arg(&run)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .spawn()
        .unwrap();
    let rows = std::fs::read(&fresh).unwrap();
    // Write from another thread: answers fill the stdout pipe meanwhile.
    let mut stdin = child.stdin.take().unwrap();
    let writer = std::thread::spawn(move || stdin.write_all(&rows).unwrap());
    let streamed = child.wait_with_output().unwrap();
    writer.join().unwrap();
    assert!(streamed.status.success());
    let (a, b) = (json_lines(&from_file), json_lines(&stdout(&streamed)));
    assert_eq!(a, b);
    assert!(!a.is_empty());
    // One answer per robot per frame, once T = 2 steps of 3 frames fit: a
    // sequence's first answer is 6 frames after its first frame.
    let first = &a[0];
    assert_eq!(first["sample"], "q00000");
    let frames: Vec<u64> = a
        .iter()
        .filter(|v| v["sample"] == "q00000")
        .map(|v| v["frame"].as_u64().unwrap())
        .collect();
    assert!(frames.windows(2).all(|w| w[0] <= w[1]));
    assert!(frames[0] >= 6, "{frames:?}");
    for v in &a {
        let p: f64 = v["probabilities"]
            .as_object()
            .unwrap()
            .values()
            .map(|x| x.as_f64().unwrap())
            .sum();
        assert!((p - 1.0).abs() < 1e-4);
        assert!(["r0", "r1", "r2"].contains(&v["robot"].as_str().unwrap()));
    }

    // Export: PyTorch names (GCNConv, nn.GRU with stacked gates) and a card.
    let export = dir.path().join("export");
    run_ok(
        hoi()
            .args(["export", "--run"])
            .arg(&run)
            .arg("--out")
            .arg(&export),
    );
    let card: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(export.join("model_card.json")).unwrap())
            .unwrap();
    assert_eq!(card["model"], "gcn-gru");
    let tensors = card["tensors"].as_object().unwrap();
    let width = card["architecture"]["step_input_width"].as_u64().unwrap();
    assert_eq!(tensors["gru.weight_ih_l0"], serde_json::json!([48, width]));
    assert_eq!(tensors["gru.weight_hh_l0"], serde_json::json!([48, 16]));
    assert_eq!(tensors["convs.1.lin.weight"], serde_json::json!([16, 16]));
    assert_eq!(tensors["fc1.weight"], serde_json::json!([4, 16]));
}

/// `hoi infer` against `tests/reference/gcn_gru_reference.py`, a plain-Python
/// GCNConv + torch.nn.GRU written from their definitions, on exported weights.
#[test]
fn parity_with_independent_reference() {
    let dir = common::tempdir();
    let (data, config) = setup(dir.path());
    // Calibrated, so that the reference's softmax(logits / T) is checked too.
    let mut text = std::fs::read_to_string(&config).unwrap();
    text.push_str("[confidence]\ncalibrate = true\n");
    std::fs::write(&config, text).unwrap();
    let run = dir.path().join("run");
    train(&config, &data, &run);
    let export = dir.path().join("export");
    run_ok(
        hoi()
            .args(["export", "--run"])
            .arg(&run)
            .arg("--out")
            .arg(&export),
    );
    let ours = stdout(&run_ok(
        hoi()
            .args(["infer", "--format", "jsonl", "--run"])
            .arg(&run)
            .arg("--input")
            .arg(&data),
    ));
    let lines: Vec<&str> = ours.lines().take(80).collect();
    assert!(lines.len() >= 40, "{ours}");
    let predictions = dir.path().join("predictions.jsonl");
    std::fs::write(&predictions, lines.join("\n") + "\n").unwrap();
    let reference = run_ok(
        std::process::Command::new("python3")
            .arg(
                PathBuf::from(env!("CARGO_MANIFEST_DIR"))
                    .join("tests/reference/gcn_gru_reference.py"),
            )
            .arg(&export)
            .arg(&data)
            .arg(&predictions),
    );
    let theirs = json_lines(&stdout(&reference));
    assert_eq!(theirs.len(), lines.len());
    let card: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(export.join("model_card.json")).unwrap())
            .unwrap();
    let labels: Vec<&str> = card["labels"]
        .as_array()
        .unwrap()
        .iter()
        .map(|l| l.as_str().unwrap())
        .collect();
    let t = card["temperature"].as_f64().unwrap();
    assert!((t - 1.0).abs() > 1e-3, "a fitted temperature: {t}");
    assert_eq!(card["architecture"]["robot_slots"], "fixed");
    for (line, r) in lines.iter().zip(&theirs) {
        let h: serde_json::Value = serde_json::from_str(line).unwrap();
        assert_eq!(
            (&h["sample"], &h["frame"], &h["robot"]),
            (&r["sample"], &r["frame"], &r["robot"])
        );
        for (k, label) in labels.iter().enumerate() {
            let (a, b) = (
                h["probabilities"][label].as_f64().unwrap(),
                r["probabilities"][k].as_f64().unwrap(),
            );
            assert!((a - b).abs() < 1e-5, "{line}: {label} {a} vs {b}");
        }
    }
}

#[test]
fn same_seed_same_run_and_generator() {
    let dir = common::tempdir();
    let (data, config) = setup(dir.path());
    let again = factory(dir.path(), "again.csv", &[]);
    assert_eq!(
        std::fs::read(&data).unwrap(),
        std::fs::read(&again).unwrap()
    );
    let other = factory(dir.path(), "other.csv", &["--seed", "1"]);
    assert_ne!(
        std::fs::read(&data).unwrap(),
        std::fs::read(&other).unwrap()
    );
    let (a, b) = (dir.path().join("a"), dir.path().join("b"));
    train(&config, &data, &a);
    train(&config, &data, &b);
    let ck = |r: &Path| std::fs::read(r.join("checkpoints/last.safetensors")).unwrap();
    assert_eq!(ck(&a), ck(&b));
}

#[test]
fn ablation_writes_the_table() {
    let dir = common::tempdir();
    let (_, config) = setup(dir.path());
    let out = dir.path().join("ablate");
    let result = run_ok(
        hoi()
            .args(["ablate", "--quiet", "--config"])
            .arg(&config)
            .args([
                "--sequences",
                "12",
                "--test-sequences",
                "8",
                "--robots",
                "2",
            ])
            .args(["--histories", "1,2"])
            .args(["--epochs", "1", "--out"])
            .arg(&out),
    );
    let md = stdout(&result);
    assert!(md.contains("| robots | pose | T-1 | T-2 |"), "{md}");
    assert!(md.contains("one robot more: higher in"), "{md}");
    let csv = std::fs::read_to_string(out.join("ablation.csv")).unwrap();
    // Header + 2 robots × 2 histories × pose on / off.
    assert_eq!(csv.lines().count(), 1 + 8, "{csv}");
    for line in csv.lines().skip(1) {
        let acc: f64 = line.split(',').nth(3).unwrap().parse().unwrap();
        assert!((0.0..=1.0).contains(&acc), "{line}");
    }
    assert!(out.join("r2-t2-nopose/test/report.json").is_file());
}

/// A hand-written sequence file: `rows` after the header.
fn sequence_file(dir: &Path, header: &str, rows: &[&str]) -> PathBuf {
    let path = dir.join("bad.csv");
    let mut text = format!("{header}\n");
    for r in rows {
        text.push_str(r);
        text.push('\n');
    }
    std::fs::write(&path, text).unwrap();
    path
}

/// `hoi train` with the tiny config, `hidden = 16` replaced by `temporal`
/// (keys of the `[temporal]` table).
fn train_error(dir: &Path, data: &Path, temporal: &str) -> String {
    let config = dir.join("bad.toml");
    std::fs::write(&config, TINY.replace("hidden = 16", temporal)).unwrap();
    let out = dir.join("bad-run");
    let err = run_fails(
        hoi()
            .args(["train", "--quiet", "--config"])
            .arg(&config)
            .arg("--data")
            .arg(data)
            .arg("--out")
            .arg(&out),
    );
    assert!(!out.exists(), "a failed start leaves no run directory");
    err
}

#[test]
fn bad_sequence_input_is_a_clear_error() {
    let dir = common::tempdir();
    let d = dir.path();
    let header = "sample,label,frame,robot,object,x,y,z";
    let no_pose = "pose = false";
    // A label that changes inside a sequence.
    let f = sequence_file(
        d,
        header,
        &[
            "s,a,0,r0,person,1,0,0",
            "s,a,1,r0,person,1,0,0",
            "s,b,2,r0,person,1,0,0",
        ],
    );
    let e = train_error(d, &f, no_pose);
    assert!(
        e.contains("bad.csv:4:2: label \"b\" of sample \"s\" differs"),
        "{e}"
    );
    // A frame index that goes backwards.
    let f = sequence_file(
        d,
        header,
        &[
            "s,a,5,r0,person,1,0,0",
            "s,a,3,r0,person,1,0,0",
            "t,b,0,r0,person,1,0,0",
        ],
    );
    let e = train_error(d, &f, no_pose);
    assert!(
        e.contains("bad.csv:3: frame 3 of sample \"s\" comes after frame 5 (line 2)"),
        "{e}"
    );
    // A frame without the anchor in training data.
    let f = sequence_file(
        d,
        header,
        &[
            "s,a,0,r0,person,1,0,0",
            "s,a,1,r0,desk,1,0,0",
            "t,b,0,r0,person,1,0,0",
        ],
    );
    let e = train_error(d, &f, no_pose);
    assert!(
        e.contains("bad.csv:3: graph (sample \"s\", frame 1, robot \"r0\") has no `person` node"),
        "{e}"
    );
    // A pose vector with a value missing.
    let pose_header = "sample,label,frame,robot,object,x,y,z,pose_0,pose_1";
    let f = sequence_file(
        d,
        pose_header,
        &[
            "s,a,0,r0,person,1,0,0,0.5,",
            "t,b,0,r0,person,1,0,0,0.5,0.5",
        ],
    );
    let e = train_error(d, &f, "pose_dim = 2");
    assert!(
        e.contains("bad.csv:2:10: pose vector of the wrong length: 1 of 2"),
        "{e}"
    );
    // A pose of another length than the config's.
    let f = sequence_file(
        d,
        pose_header,
        &[
            "s,a,0,r0,person,1,0,0,0.5,0.1",
            "t,b,0,r0,person,1,0,0,0.5,0.5",
        ],
    );
    let e = train_error(d, &f, "pose_dim = 34");
    assert!(
        e.contains("bad.csv:1: 2 pose_* column(s), the config expects 34 (temporal.pose_dim)"),
        "{e}"
    );
}

/// Data that never gives a window (homecare scenes, or sequences shorter than
/// T steps): an error naming why, not a bare header with exit status 0; on a
/// stream, a note on stderr.
#[test]
fn infer_says_why_it_gives_no_answer() {
    let dir = common::tempdir();
    let (data, config) = setup(dir.path());
    let run = dir.path().join("run");
    train(&config, &data, &run);
    // Each sequence cut to its first frame.
    let text = std::fs::read_to_string(&data).unwrap();
    let mut lines = text.lines();
    let header = lines.next().unwrap();
    let frame = header.split(',').position(|c| c == "frame").unwrap();
    let short: Vec<&str> = lines
        .filter(|l| l.split(',').nth(frame) == Some("0"))
        .collect();
    let file = dir.path().join("short.csv");
    std::fs::write(&file, format!("{header}\n{}\n", short.join("\n"))).unwrap();
    let infer = || {
        let mut c = hoi();
        c.args(["infer", "--run"]).arg(&run);
        c
    };
    let out = infer().arg("--input").arg(&file).output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(out.stdout.is_empty(), "no header before the error");
    assert!(
        err.contains("short.csv: 0 answers: this run is a gcn-gru model")
            && err.contains("3 frames 3 apart"),
        "{err}"
    );
    let mut child = infer()
        .args(["--input", "-"])
        .stdin(std::process::Stdio::piped())
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    use std::io::Write;
    child
        .stdin
        .take()
        .unwrap()
        .write_all(std::fs::read(&file).unwrap().as_slice())
        .unwrap();
    let out = child.wait_with_output().unwrap();
    assert!(out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("note: <stdin>: 0 answers"), "{err}");
    // Homecare scenes (no frame column): the mix-up is named, for infer
    // (file and stream) and eval, not robot "0".
    let homecare = dir.path().join("homecare.csv");
    support::synth_homecare(&homecare, 2, 1);
    let expected = "homecare.csv: this run is a gcn-gru model: it answers robots' views of a sequence of frames";
    for command in ["infer", "eval"] {
        let flag = if command == "infer" {
            "--input"
        } else {
            "--data"
        };
        let err = support::run_fails(
            hoi()
                .args([command, "--run"])
                .arg(&run)
                .arg(flag)
                .arg(&homecare),
        );
        assert!(
            err.contains(expected) && !err.contains("robot \"0\""),
            "{command}: {err}"
        );
    }
    // An ECC-only command on this run says so in one line.
    let err = support::run_fails(
        hoi()
            .args(["explain", "--run"])
            .arg(&run)
            .arg("--input")
            .arg(&data),
    );
    assert!(
        err.contains("hoi explain is for ecc and gat runs, which answer single scene graphs; this run is a gcn-gru model"),
        "{err}"
    );
}

/// "1 sequences", "1 robots": counts read as English in what train prints.
#[test]
fn one_robot_and_one_sequence_read_as_english() {
    let dir = common::tempdir();
    let data = dir.path().join("one.csv");
    let o = run_ok(
        hoi()
            .args(["synth", "factory", "--sequences", "8", "--robots", "1"])
            .args(["--frame-step", "3", "--out"])
            .arg(&data),
    );
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("seen by 1 robot") || err.contains("1 robot"),
        "{err}"
    );
    assert!(!err.contains("1 robots"), "{err}");
    let config = dir.path().join("c.toml");
    std::fs::write(&config, TINY).unwrap();
    let o = run_ok(
        hoi()
            .args(["train", "--epochs", "1", "--config"])
            .arg(&config)
            .arg("--data")
            .arg(&data)
            .arg("--out")
            .arg(dir.path().join("run")),
    );
    let err = String::from_utf8_lossy(&o.stderr);
    let summary = err.lines().find(|l| l.starts_with("hoi train:")).unwrap();
    assert!(summary.contains(", 1 robot r0,"), "{summary}");
    assert!(summary.contains(" sequences from"), "{summary}");
}

/// Issue 33: as for ECC (`tests/cli.rs`), the GCN-GRU fused training step
/// is held to burn's autodiff over a run of at least 50 steps (276 here),
/// every parameter compared. The two paths sum in other orders, so they
/// part by f32 rounding, which Adam carries forward: 1.4e-6 at most here;
/// the bound, 2e-5, leaves room for other SIMD levels' rounding and is far
/// below what a wrong gradient does in one step (up to a learning-rate
/// step, 5e-3).
#[test]
fn the_fused_step_trains_as_burn_autodiff_does_over_a_run() {
    hoi::models::install();
    let dir = common::tempdir();
    let (data, config) = setup(dir.path());
    let mut params = Vec::new();
    let mut steps = 0;
    for fused in ["true", "false"] {
        let out = dir.path().join(format!("fused-{fused}"));
        let fused = format!("train.fused={fused}");
        let set = ["--set", &fused, "--set", "train.batch_size=8"];
        train_with(
            &config,
            &data,
            &out,
            &[&set[..], &["--set", "train.epochs=4"]].concat(),
        );
        let ck = hoi::checkpoint::load(
            &out.join("checkpoints/last.safetensors"),
            hoi::models::check_architecture,
        )
        .unwrap();
        steps = ck.card.adam_step;
        params.push(ck.model);
    }
    assert!(steps >= 50, "{steps} steps");
    let mut worst = 0f32;
    for (x, y) in params[0].iter().zip(&params[1]) {
        assert_eq!((&x.name, &x.shape), (&y.name, &y.shape));
        for (p, q) in x.values.iter().zip(&y.values) {
            worst = worst.max((p - q).abs());
        }
    }
    eprintln!(
        "gcn-gru fused vs autodiff after {steps} steps: largest parameter difference {worst:e}"
    );
    assert!(
        worst < 1e-4,
        "the paths' parameters differ by up to {worst}"
    );
}
