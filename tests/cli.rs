//! End-to-end tests of the real `hoi` binary: synth → train → eval → infer →
//! export, the seed's wide format, the bad inputs of the data contract, resume,
//! and parity with an independent reference implementation.

#[path = "../src/testutil.rs"]
mod common;
mod support;

use hoi::models::ecc::config::EccConfig;
use std::io::{BufRead, BufReader, Write};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

use support::{hoi, run_ok, stdout};

/// `hoi train --quiet --config CONFIG --data DATA --out OUT EXTRA...`
fn train(config: &Path, data: &Path, out: &Path, extra: &[&str]) -> Command {
    let mut c = hoi();
    c.args(["train", "--quiet", "--config"])
        .arg(config)
        .arg("--data")
        .arg(data)
        .arg("--out")
        .arg(out)
        .args(extra);
    c
}

/// `hoi infer --format jsonl`: one JSON object per graph.
fn infer_jsonl(run: &Path, input: &Path) -> Vec<serde_json::Value> {
    let out = run_ok(
        hoi()
            .args(["infer", "--format", "jsonl", "--run"])
            .arg(run)
            .arg("--input")
            .arg(input),
    );
    stdout(&out)
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect()
}

/// `hoi export --run RUN --out OUT`, and the model card it wrote.
fn export_card(run: &Path, out: &Path) -> serde_json::Value {
    run_ok(
        hoi()
            .args(["export", "--run"])
            .arg(run)
            .arg("--out")
            .arg(out),
    );
    serde_json::from_str(&std::fs::read_to_string(out.join("model_card.json")).unwrap()).unwrap()
}

fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// A small network so that each training run takes a second or two.
const TINY: &str = r#"
seed = 3
[data]
test_fraction = 0.25
val_fraction = 0.2
[ecc]
embedding_dim = 12
widths = [8, 10]
fc = [12]
[train]
epochs = 3
batch_size = 32
learning_rate = 0.005
"#;

fn tiny_setup(dir: &Path, per_scenario: usize) -> (PathBuf, PathBuf) {
    let data = dir.join("homecare.csv");
    run_ok(
        hoi()
            .args([
                "synth",
                "homecare",
                "--per-scenario",
                &per_scenario.to_string(),
                "--seed",
                "5",
                "--out",
            ])
            .arg(&data),
    );
    let config = dir.join("tiny.toml");
    std::fs::write(&config, TINY).unwrap();
    (data, config)
}

fn metrics_without_seconds(run: &Path) -> Vec<String> {
    std::fs::read_to_string(run.join("metrics.csv"))
        .unwrap()
        .lines()
        .map(|l| {
            // Every column but `seconds` (the sixth) and `checkpoint_seconds`
            // (the ninth), which are measurements.
            let mut cols: Vec<&str> = l.split(',').collect();
            cols.truncate(8);
            cols.remove(5);
            cols.join(",")
        })
        .collect()
}

#[test]
fn synth_train_eval_infer_export_end_to_end() {
    let dir = common::tempdir();
    let (data, config) = tiny_setup(dir.path(), 20);
    let csv = std::fs::read_to_string(&data).unwrap();
    assert!(csv.starts_with("sample,label,object,x,y,z\n"));
    let run = dir.path().join("run");
    run_ok(&mut train(&config, &data, &run, &[]));
    for f in [
        "config.toml",
        "split.json",
        "metrics.csv",
        "loss.svg",
        "accuracy.svg",
        "checkpoints/last.safetensors",
        "checkpoints/best.safetensors",
        "test/report.json",
        "test/confusion.csv",
        "test/confusion.svg",
    ] {
        assert!(run.join(f).is_file(), "missing {f}");
    }
    let metrics = std::fs::read_to_string(run.join("metrics.csv")).unwrap();
    let lines: Vec<&str> = metrics.lines().collect();
    assert_eq!(
        lines[0],
        "epoch,train_loss,train_acc,val_loss,val_acc,seconds,learning_rate,val_macro_f1,checkpoint_seconds"
    );
    assert_eq!(lines.len(), 4, "{metrics}");

    // A second train into the same directory refuses instead of clobbering it.
    let again = train(&config, &data, &run, &[]).output().unwrap();
    assert!(!again.status.success());
    assert!(String::from_utf8_lossy(&again.stderr).contains("--resume"));

    // eval --json: one object with accuracy, per_class and confusion.
    let out = run_ok(
        hoi()
            .args(["eval", "--json", "--run"])
            .arg(&run)
            .arg("--data")
            .arg(&data),
    );
    let report: serde_json::Value = serde_json::from_str(&stdout(&out)).unwrap();
    let acc = report["accuracy"].as_f64().unwrap();
    assert_eq!(report["per_class"].as_object().unwrap().len(), 3);
    let confusion: Vec<Vec<u64>> = report["confusion"]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| {
            r.as_array()
                .unwrap()
                .iter()
                .map(|v| v.as_u64().unwrap())
                .collect()
        })
        .collect();
    let total: u64 = confusion.iter().flatten().sum();
    assert_eq!(total, 120);
    // The accuracy is the confusion matrix's diagonal share, and each class's
    // recall its row's (the report is consistent with itself).
    let diagonal: u64 = (0..3).map(|i| confusion[i][i]).sum();
    assert!(
        (acc - diagonal as f64 / total as f64).abs() < 1e-12,
        "{report}"
    );
    for (i, label) in report["labels"].as_array().unwrap().iter().enumerate() {
        let row: u64 = confusion[i].iter().sum();
        let recall = report["per_class"][label.as_str().unwrap()]["recall"]
            .as_f64()
            .unwrap();
        assert!(
            (recall - confusion[i][i] as f64 / row as f64).abs() < 1e-12,
            "{label}"
        );
    }
    assert!(run.join("eval/homecare/confusion.svg").is_file());

    // infer from a file: one line per graph, probabilities summing to 1.
    let lines = infer_jsonl(&run, &data);
    assert_eq!(lines.len(), 120);
    let p: f64 = lines[0]["probabilities"]
        .as_object()
        .unwrap()
        .values()
        .map(|v| v.as_f64().unwrap())
        .sum();
    assert!((p - 1.0).abs() < 1e-4, "{p}");
    assert!(
        lines[0].get("frame").is_none(),
        "no frame column in the input"
    );
    let out = run_ok(
        hoi()
            .args(["infer", "--run"])
            .arg(&run)
            .arg("--input")
            .arg(&data),
    );
    let csv_out = stdout(&out);
    assert_eq!(
        csv_out.lines().next().unwrap(),
        "sample,label,p_eating,p_reading,p_working"
    );
    assert_eq!(csv_out.lines().count(), 121);

    // Accuracy from eval equals the agreement of infer's labels with the truth.
    let truth: std::collections::HashMap<String, String> = csv
        .lines()
        .skip(1)
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            (f[0].to_string(), f[1].to_string())
        })
        .collect();
    let agree = lines
        .iter()
        .filter(|l| truth[l["sample"].as_str().unwrap()] == l["label"].as_str().unwrap())
        .count();
    assert!((agree as f64 / 120.0 - acc).abs() < 1e-9);

    // export: PyTorch names and a model card.
    let export = dir.path().join("export");
    run_ok(
        hoi()
            .args(["export", "--format", "safetensors", "--run"])
            .arg(&run)
            .arg("--out")
            .arg(&export),
    );
    let card: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(export.join("model_card.json")).unwrap())
            .unwrap();
    assert_eq!(
        card["labels"],
        serde_json::json!(["eating", "reading", "working"])
    );
    assert_eq!(
        card["tensors"]["convs.0.lin.weight"],
        serde_json::json!([8, 12])
    );
    assert_eq!(
        card["tensors"]["convs.1.nn.weight"],
        serde_json::json!([80, 3])
    );
    assert_eq!(card["tensors"]["fc2.weight"], serde_json::json!([3, 12]));
}

#[test]
fn infer_answers_a_stream_graph_by_graph() {
    let dir = common::tempdir();
    let (data, config) = tiny_setup(dir.path(), 10);
    let run = dir.path().join("run");
    run_ok(&mut train(&config, &data, &run, &["--epochs", "1"]));
    let mut child = hoi()
        .args(["infer", "--format", "jsonl", "--input", "-", "--run"])
        .arg(&run)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .spawn()
        .unwrap();
    let mut stdin = child.stdin.take().unwrap();
    let mut out = BufReader::new(child.stdout.take().unwrap());
    writeln!(stdin, "sample,frame,robot,object,x,y,z").unwrap();
    writeln!(stdin, "a,0,r1,face,0,-0.2,1.2\na,0,r1,book,0,0.1,0.9").unwrap();
    // The first row of the next graph completes graph (a, 0): its answer must come
    // while stdin is still open.
    writeln!(stdin, "a,1,r1,face,0,-0.2,1.2").unwrap();
    stdin.flush().unwrap();
    let mut line = String::new();
    out.read_line(&mut line).unwrap();
    let v: serde_json::Value = serde_json::from_str(&line).unwrap();
    assert_eq!(
        (
            v["sample"].as_str(),
            v["frame"].as_u64(),
            v["robot"].as_str()
        ),
        (Some("a"), Some(0), Some("r1"))
    );
    writeln!(stdin, "a,1,r1,laptop,0.1,0.1,0.8").unwrap();
    drop(stdin);
    line.clear();
    out.read_line(&mut line).unwrap();
    let v: serde_json::Value = serde_json::from_str(&line).unwrap();
    assert_eq!(v["frame"].as_u64(), Some(1));
    assert!(child.wait().unwrap().success());
}

#[test]
fn resume_ends_where_an_uninterrupted_run_would() {
    let dir = common::tempdir();
    let (data, config) = tiny_setup(dir.path(), 15);
    let full = dir.path().join("full");
    run_ok(&mut train(&config, &data, &full, &["--epochs", "4"]));
    let part = dir.path().join("part");
    run_ok(&mut train(&config, &data, &part, &["--epochs", "2"]));
    assert_eq!(metrics_without_seconds(&part).len(), 3);
    run_ok(
        hoi()
            .args(["train", "--quiet", "--epochs", "4", "--resume"])
            .arg(&part),
    );
    assert_eq!(
        metrics_without_seconds(&full),
        metrics_without_seconds(&part)
    );
    assert_eq!(
        std::fs::read_to_string(full.join("test/report.json")).unwrap(),
        std::fs::read_to_string(part.join("test/report.json")).unwrap()
    );
    // Another seed gives another run.
    let other = dir.path().join("other");
    run_ok(&mut train(
        &config,
        &data,
        &other,
        &["--epochs", "2", "--seed", "99"],
    ));
    assert_ne!(
        metrics_without_seconds(&other),
        metrics_without_seconds(&part)[..3].to_vec()
    );
}

#[test]
fn parity_with_independent_pyg_style_reference() {
    let dir = common::tempdir();
    let (data, config) = tiny_setup(dir.path(), 8);
    let run = dir.path().join("run");
    run_ok(&mut train(&config, &data, &run, &["--epochs", "2"]));
    let export = dir.path().join("export");
    run_ok(
        hoi()
            .args(["export", "--run"])
            .arg(&run)
            .arg("--out")
            .arg(&export),
    );
    let reference = run_ok(
        Command::new("python3")
            .arg(repo().join("tests/reference/ecc_reference.py"))
            .arg(&export)
            .arg(&data),
    );
    let ours = infer_jsonl(&run, &data);
    let theirs: Vec<serde_json::Value> = stdout(&reference)
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(ours.len(), 48);
    assert_eq!(ours.len(), theirs.len());
    let labels = ["eating", "reading", "working"];
    for (a, b) in ours.iter().zip(&theirs) {
        assert_eq!(a["sample"], b["sample"]);
        let logits: Vec<f64> = b["logits"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_f64().unwrap())
            .collect();
        let m = logits.iter().cloned().fold(f64::MIN, f64::max);
        let z: f64 = logits.iter().map(|l| (l - m).exp()).sum();
        for (k, l) in labels.iter().enumerate() {
            let p_ref = (logits[k] - m).exp() / z;
            let p = a["probabilities"][l].as_f64().unwrap();
            assert!(
                (p - p_ref).abs() < 1e-5,
                "{}: {l} {p} vs reference {p_ref}",
                a["sample"]
            );
        }
    }
}

/// Writes `text` as `name`, runs `hoi train` on it, expects a clear error.
fn expect_train_error(name: &str, text: &str, expected: &[&str]) {
    let dir = common::tempdir();
    let data = dir.path().join(name);
    std::fs::write(&data, text).unwrap();
    expect_train_failure(&["--data".as_ref(), data.as_os_str()], dir.path(), expected);
}

/// `hoi train ARGS --out DIR/run` fails with exit status 1, a message containing
/// each of `expected`, no panic, and no run directory.
fn expect_train_failure(args: &[&std::ffi::OsStr], dir: &Path, expected: &[&str]) {
    let run = dir.join("run");
    let out = hoi()
        .args(["train", "--quiet"])
        .args(args)
        .arg("--out")
        .arg(&run)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{args:?}: {stderr}");
    assert!(!stderr.contains("panicked"), "{stderr}");
    for e in expected {
        assert!(stderr.contains(e), "{args:?}: expected {e:?} in {stderr}");
    }
    assert!(!run.exists(), "{args:?}: a run directory was written");
}

const HEADER: &str = "sample,label,object,x,y,z\n";

#[test]
fn bad_input_missing_column() {
    expect_train_error(
        "d.csv",
        "sample,label,object,x,y\ns,a,face,0,0\n",
        &["d.csv:1:", "missing column `z`"],
    );
}

#[test]
fn bad_input_non_numeric_and_non_finite_coordinates() {
    expect_train_error(
        "d.csv",
        &format!("{HEADER}s,a,face,0,0,1\ns,a,cup,0,abc,1\n"),
        &["d.csv:3:5:", "`y`", "finite number"],
    );
    expect_train_error(
        "d.csv",
        &format!("{HEADER}s,a,face,0,0,1\ns,a,cup,NaN,0,1\n"),
        &["d.csv:3:4:", "`x`"],
    );
}

#[test]
fn bad_input_label_change_inside_a_sample() {
    expect_train_error(
        "d.csv",
        &format!("{HEADER}s,a,face,0,0,1\ns,b,cup,0,0,1\n"),
        &["d.csv:3:2:", "differs", "line 2"],
    );
}

#[test]
fn bad_input_too_few_nodes() {
    expect_train_error(
        "d.csv",
        &format!("{HEADER}s,a,face,0,0,1\nt,b,face,0,0,1\nt,b,cup,0,0,1\n"),
        &["d.csv:2:", "1 node", "data.min_nodes"],
    );
}

#[test]
fn bad_input_empty_file() {
    expect_train_error("d.csv", "", &["d.csv", "empty"]);
    expect_train_error("d.csv", HEADER, &["d.csv", "no data rows"]);
}

#[test]
fn bad_input_ragged_wide_row() {
    let dir = common::tempdir();
    let wide = dir.path().join("wide");
    std::fs::create_dir(&wide).unwrap();
    std::fs::write(
        wide.join("pattern0.csv"),
        "1.0,0.0,0.1,0.2,1.0,5.0,0.1,0.3,0.9\n2.0,0.0,0.1,0.2,1.0,5.0,0.1,0.3\n",
    )
    .unwrap();
    expect_train_failure(
        &["--data".as_ref(), wide.as_os_str()],
        dir.path(),
        &["pattern0.csv:2:", "ragged"],
    );
}

#[test]
fn bad_input_unknown_object_at_eval_time() {
    let dir = common::tempdir();
    let (data, config) = tiny_setup(dir.path(), 6);
    let run = dir.path().join("run");
    run_ok(&mut train(&config, &data, &run, &["--epochs", "1"]));
    let bad = dir.path().join("new.csv");
    std::fs::write(
        &bad,
        format!("{HEADER}s,eating,face,0,0,1\ns,eating,chopsticks,0,0.2,0.8\n"),
    )
    .unwrap();
    for cmd in ["eval", "infer"] {
        let flag = if cmd == "eval" { "--data" } else { "--input" };
        let out = hoi()
            .args([cmd, "--run"])
            .arg(&run)
            .arg(flag)
            .arg(&bad)
            .output()
            .unwrap();
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(1), "{stderr}");
        assert!(
            stderr.contains("new.csv:3:") && stderr.contains("unknown object class \"chopsticks\""),
            "{stderr}"
        );
    }
    assert!(
        !run.join("eval/new").exists(),
        "eval wrote a report for bad data"
    );
}

#[test]
fn bad_config_is_rejected_before_any_work() {
    let dir = common::tempdir();
    let config = dir.path().join("c.toml");
    std::fs::write(&config, "[train]\nlearnig_rate = 0.1\n").unwrap();
    expect_train_failure(
        &["--config".as_ref(), config.as_os_str()],
        dir.path(),
        &["`train.learnig_rate`: did you mean `train.learning_rate`?"],
    );
}

#[test]
fn seed_wide_format_with_japanese_labels() {
    let dir = common::tempdir();
    let run = dir.path().join("run");
    let fixture = repo().join("tests/fixtures/wide");
    let config = dir.path().join("tiny.toml");
    std::fs::write(&config, TINY.replace("epochs = 3", "epochs = 2")).unwrap();
    let out = run_ok(
        hoi()
            .args(["train", "--config"])
            .arg(&config)
            .arg("--data")
            .arg(&fixture)
            .arg("--out")
            .arg(&run),
    );
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("2 wide-format rows skipped"), "{stderr}");
    let out = run_ok(
        hoi()
            .args(["eval", "--json", "--run"])
            .arg(&run)
            .arg("--data")
            .arg(&fixture),
    );
    let report: serde_json::Value = serde_json::from_str(&stdout(&out)).unwrap();
    let labels: Vec<&str> = report["labels"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_str().unwrap())
        .collect();
    assert_eq!(labels, ["仕事", "読書", "食事"]);
    let svg = std::fs::read_to_string(run.join("eval/wide/confusion.svg")).unwrap();
    assert!(svg.contains(">読書</text>"), "labels are text in the image");
    let table = stdout(&run_ok(
        hoi()
            .args(["eval", "--run"])
            .arg(&run)
            .arg("--data")
            .arg(&fixture),
    ));
    assert!(table.contains("読書"));
}

#[test]
fn wgpu_is_selectable_and_fails_clearly_without_an_adapter() {
    let dir = common::tempdir();
    let (data, config) = tiny_setup(dir.path(), 4);
    let out = hoi()
        .args([
            "train", "--quiet", "--epochs", "1", "--device", "wgpu", "--config",
        ])
        .arg(&config)
        .arg("--data")
        .arg(&data)
        .arg("--out")
        .arg(dir.path().join("run"))
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    // On a machine with a working GPU this trains; elsewhere it must say why, cleanly.
    let why = if cfg!(feature = "wgpu") {
        "no usable GPU adapter"
    } else {
        "built without the `wgpu` feature"
    };
    if !out.status.success() {
        assert_eq!(out.status.code(), Some(1), "{stderr}");
        assert!(stderr.contains(why), "{stderr}");
    } else {
        // It trained: the adapter is named, and a CPU one is warned about.
        let line = stderr
            .lines()
            .find(|l| l.starts_with("--device wgpu: "))
            .unwrap_or_else(|| panic!("no adapter named: {stderr}"));
        if line.to_lowercase().contains("llvmpipe") {
            assert!(line.contains("software adapter"), "{line}");
        }
        // And the GPU answers as the CPU does: the same run's predictions on
        // wgpu and flex agree to 1e-4 (f32 sums reduced in another order; the
        // probabilities are O(1), so 1e-4 is far above f32 rounding and far
        // below any real difference).
        let infer = |device: &str| -> Vec<serde_json::Value> {
            let out = run_ok(
                hoi()
                    .args(["infer", "--format", "jsonl", "--device", device, "--run"])
                    .arg(dir.path().join("run"))
                    .arg("--input")
                    .arg(&data),
            );
            stdout(&out)
                .lines()
                .map(|l| serde_json::from_str(l).unwrap())
                .collect()
        };
        let (gpu, cpu) = (infer("wgpu"), infer("flex"));
        assert_eq!(gpu.len(), cpu.len());
        for (g, c) in gpu.iter().zip(&cpu) {
            for (label, p) in c["probabilities"].as_object().unwrap() {
                let q = g["probabilities"][label].as_f64().unwrap();
                assert!(
                    (q - p.as_f64().unwrap()).abs() < 1e-4,
                    "{label}: {g} vs {c}"
                );
            }
        }
    }
    assert!(cfg!(feature = "wgpu") || !out.status.success());
}

/// `hoi bench` times the training path `hoi train` takes on the device it
/// names, and says which: the fused CPU step on flex, burn's autodiff on
/// wgpu (it once kept its config's default device, so `--device wgpu`
/// timed the CPU's fused step under the GPU's name).
#[test]
fn bench_times_the_training_path_of_its_device_and_names_it() {
    let dir = common::tempdir();
    let (data, _) = tiny_setup(dir.path(), 6);
    let bench = |device: &str| {
        hoi()
            .args(["bench", "--threads", "2", "--train", "18", "--epochs", "1"])
            .args(["--calls", "2", "--batch", "6", "--device", device, "--data"])
            .arg(&data)
            .output()
            .unwrap()
    };
    let line = |out: &std::process::Output| -> serde_json::Value {
        serde_json::from_str(stdout(out).lines().next().unwrap()).unwrap()
    };
    let cpu = bench("flex");
    assert!(
        cpu.status.success(),
        "{}",
        String::from_utf8_lossy(&cpu.stderr)
    );
    let cpu = line(&cpu);
    assert_eq!(cpu["device"], "flex", "{cpu}");
    assert_eq!(cpu["training"], "fused step", "{cpu}");
    assert_eq!(cpu["train_graphs"], 18, "{cpu}");
    let gpu = bench("wgpu");
    let stderr = String::from_utf8_lossy(&gpu.stderr);
    if gpu.status.success() {
        let gpu = line(&gpu);
        assert_eq!(gpu["device"], "wgpu", "{gpu}");
        assert_eq!(gpu["training"], "burn autodiff", "{gpu}");
    } else {
        // No adapter (or a build without wgpu): a clean error, not a panic.
        assert_eq!(gpu.status.code(), Some(1), "{stderr}");
        assert!(
            stderr.contains("no usable GPU adapter")
                || stderr.contains("built without the `wgpu` feature"),
            "{stderr}"
        );
    }
}

#[test]
fn word_vectors_give_unseen_classes_a_vector() {
    let dir = common::tempdir();
    let (data, _) = tiny_setup(dir.path(), 8);
    // A tiny "fastText" file: a header, 4-d vectors, and one class never trained on.
    let classes = [
        "face",
        "laptop",
        "tvmonitor",
        "keyboard",
        "mouse",
        "book",
        "salad",
        "sandwich",
        "soup",
        "chopsticks",
    ];
    let mut vec_file = format!("{} 4\n", classes.len());
    for (i, c) in classes.iter().enumerate() {
        vec_file += &format!(
            "{c} {} {} {} {}\n",
            i as f32 * 0.1,
            1.0 - i as f32 * 0.05,
            (i % 3) as f32,
            0.5
        );
    }
    let vectors = dir.path().join("words.vec");
    std::fs::write(&vectors, vec_file).unwrap();
    let config = dir.path().join("wv.toml");
    std::fs::write(
        &config,
        TINY.replace(
            "embedding_dim = 12",
            &format!(
                "embedding_dim = 4\nword_vectors = {:?}",
                vectors.display().to_string()
            ),
        ),
    )
    .unwrap();
    let run = dir.path().join("run");
    run_ok(&mut train(&config, &data, &run, &["--epochs", "2"]));
    let new = dir.path().join("new.csv");
    std::fs::write(
        &new,
        format!(
            "{HEADER}s,eating,face,0,0,1\ns,eating,chopsticks,0,0.2,0.8\ns,eating,salad,0,0.3,0.8\n"
        ),
    )
    .unwrap();
    assert_eq!(infer_jsonl(&run, &new).len(), 1);
    // The embedding stayed the word vectors: training did not move them.
    let export = dir.path().join("export");
    let card = export_card(&run, &export);
    let book = card["objects"]
        .as_array()
        .unwrap()
        .iter()
        .position(|v| v == "book")
        .unwrap();
    let bytes = std::fs::read(export.join("model.safetensors")).unwrap();
    let n = u64::from_le_bytes(bytes[..8].try_into().unwrap()) as usize;
    let header: serde_json::Value = serde_json::from_slice(&bytes[8..8 + n]).unwrap();
    let start =
        header["emb.weight"]["data_offsets"][0].as_u64().unwrap() as usize + 8 + n + book * 16;
    let row: Vec<f32> = bytes[start..start + 16]
        .chunks(4)
        .map(|c| f32::from_le_bytes(c.try_into().unwrap()))
        .collect();
    assert_eq!(row, vec![0.5, 0.75, 2.0, 0.5]);
}

#[test]
fn canonical_csv_written_by_another_program() {
    // Python's csv module: CRLF line ends, another column order, an extra column,
    // quoted fields with spaces.
    let dir = common::tempdir();
    let (data, config) = tiny_setup(dir.path(), 10);
    let other = dir.path().join("other.csv");
    let script = r#"
import csv, sys
rows = list(csv.DictReader(open(sys.argv[1])))
with open(sys.argv[2], "w", newline="") as f:
    w = csv.writer(f, quoting=csv.QUOTE_NONNUMERIC)
    w.writerow(["confidence", "z", "object", "y", "x", "label", "sample"])
    for r in rows:
        w.writerow([0.9, float(r["z"]), r["object"], float(r["y"]), float(r["x"]), r["label"], "id " + r["sample"]])
"#;
    run_ok(
        Command::new("python3")
            .arg("-c")
            .arg(script)
            .arg(&data)
            .arg(&other),
    );
    assert!(std::fs::read_to_string(&other).unwrap().contains("\r\n"));
    let run = dir.path().join("run");
    run_ok(&mut train(&config, &other, &run, &["--epochs", "1"]));
    let out = run_ok(
        hoi()
            .args(["eval", "--json", "--run"])
            .arg(&run)
            .arg("--data")
            .arg(&other),
    );
    let report: serde_json::Value = serde_json::from_str(&stdout(&out)).unwrap();
    assert_eq!(report["graphs"], 60);
}

#[test]
fn pixel_and_depth_rows_are_lifted_with_the_camera() {
    let dir = common::tempdir();
    let (data, _) = tiny_setup(dir.path(), 8);
    // The same scenes as a camera sees them: pixel centre and depth, with a camera
    // rotated 90° about its optical axis and moved (1, 2, 3) in the world frame.
    let camera = "[camera]\nfx = 525.0\nfy = 520.0\ncx = 319.5\ncy = 239.5\ntranslation = [1.0, 2.0, 3.0]\nrotation = [0.0, 0.0, 0.7071067811865476, 0.7071067811865476]\n";
    let config = dir.path().join("cam.toml");
    std::fs::write(&config, format!("{TINY}{camera}")).unwrap();
    let pixels = dir.path().join("pixels.csv");
    let world = dir.path().join("world.csv");
    let script = r#"
import csv, math, sys
fx, fy, cx, cy = 525.0, 520.0, 319.5, 239.5
rows = list(csv.DictReader(open(sys.argv[1])))
with open(sys.argv[2], "w", newline="") as p, open(sys.argv[3], "w", newline="") as w:
    pw, ww = csv.writer(p), csv.writer(w)
    pw.writerow(["sample", "label", "object", "u", "v", "depth"])
    ww.writerow(["sample", "label", "object", "x", "y", "z"])
    for r in rows:
        x, y, z = float(r["x"]), float(r["y"]), float(r["z"])
        pw.writerow([r["sample"], r["label"], r["object"], fx * x / z + cx, fy * y / z + cy, z])
        # world = R_z(90) (x, y, z) + t: (-y + 1, x + 2, z + 3)
        ww.writerow([r["sample"], r["label"], r["object"], -y + 1.0, x + 2.0, z + 3.0])
"#;
    run_ok(
        Command::new("python3")
            .arg("-c")
            .arg(script)
            .arg(&data)
            .arg(&pixels)
            .arg(&world),
    );
    let run = dir.path().join("run");
    run_ok(&mut train(&config, &pixels, &run, &["--epochs", "2"]));
    let probs = |input: &Path| -> Vec<f64> {
        infer_jsonl(&run, input)
            .iter()
            .flat_map(|v| {
                ["eating", "reading", "working"].map(|k| v["probabilities"][k].as_f64().unwrap())
            })
            .collect()
    };
    let (a, b) = (probs(&pixels), probs(&world));
    assert_eq!(a.len(), 48 * 3);
    assert!(
        a.iter().zip(&b).all(|(x, y)| (x - y).abs() < 1e-3),
        "lifted pixels and world points disagree"
    );
    // Without a [camera] section, pixel rows are an error that says what is missing.
    let out = hoi()
        .args(["train", "--quiet", "--data"])
        .arg(&pixels)
        .arg("--out")
        .arg(dir.path().join("no"))
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains("pixels.csv:1:") && stderr.contains("[camera]"),
        "{stderr}"
    );
}

#[test]
fn explain_effects_match_inference_without_each_object() {
    let dir = common::tempdir();
    let (data, config) = tiny_setup(dir.path(), 8);
    let run = dir.path().join("run");
    run_ok(&mut train(&config, &data, &run, &["--epochs", "2"]));
    let csv = std::fs::read_to_string(&data).unwrap();
    // The first sample of at least 3 nodes: removing any one leaves a graph
    // that infer answers, so every effect is checked.
    let rows: Vec<&str> = csv.lines().skip(1).collect();
    let sample_of = |l: &str| l.split(',').next().unwrap().to_string();
    let name = rows
        .iter()
        .map(|l| sample_of(l))
        .find(|s| rows.iter().filter(|l| sample_of(l) == *s).count() >= 3)
        .expect("a graph of 3 nodes or more");
    let first: Vec<&str> = rows
        .iter()
        .copied()
        .filter(|l| sample_of(l) == name)
        .collect();
    assert!(first.len() >= 3);
    let one = dir.path().join("one.csv");
    std::fs::write(&one, format!("{HEADER}{}\n", first.join("\n"))).unwrap();
    let out = run_ok(
        hoi()
            .args(["explain", "--json", "--image", &name, "--run"])
            .arg(&run)
            .arg("--input")
            .arg(&one),
    );
    let e: serde_json::Value = serde_json::from_str(stdout(&out).lines().next().unwrap()).unwrap();
    let effects = e["effects"].as_array().unwrap();
    assert_eq!(effects.len(), first.len());
    let values: Vec<f64> = effects
        .iter()
        .map(|f| f["effect"].as_f64().unwrap())
        .collect();
    assert!(
        values.windows(2).all(|w| w[0] >= w[1]),
        "sorted, largest first: {values:?}"
    );
    let label = e["label"].as_str().unwrap();
    // Each "probability without" equals what `hoi infer` says of the graph with
    // that row removed.
    let mut checked = 0;
    for f in effects {
        let k = f["index"].as_u64().unwrap() as usize;
        let rest: Vec<&str> = first
            .iter()
            .enumerate()
            .filter(|(i, _)| *i != k)
            .map(|(_, l)| *l)
            .collect();
        let without = dir.path().join("without.csv");
        std::fs::write(&without, format!("{HEADER}{}\n", rest.join("\n"))).unwrap();
        let all = infer_jsonl(&run, &without);
        assert_eq!(all.len(), 1);
        let v = &all[0];
        let p = v["probabilities"][label].as_f64().unwrap();
        assert!(
            (p - f["probability_without"].as_f64().unwrap()).abs() < 1e-6,
            "{f}: infer says {p}"
        );
        checked += 1;
    }
    assert_eq!(checked, first.len(), "every effect checked against infer");
    let svg = std::fs::read_to_string(run.join(format!("explain/{name}.svg"))).unwrap();
    assert!(svg.contains("<circle") && svg.contains(">face "));
}

#[test]
fn augment_writes_every_combination_and_training_removal_is_seeded() {
    let dir = common::tempdir();
    let small = dir.path().join("small.csv");
    std::fs::write(&small, format!("{HEADER}a,eat,face,0,0,1\na,eat,cup,0,0.2,0.8\na,eat,salad,0.1,0.3,0.8\nb,read,face,0,0,1\nb,read,book,0,0.1,0.7\n")).unwrap();
    let out_csv = dir.path().join("aug.csv");
    let out = run_ok(
        hoi()
            .args(["augment", "--input"])
            .arg(&small)
            .arg("--out")
            .arg(&out_csv),
    );
    // a: face + 2 removable -> 1 + 2 = 3 graphs; b: face + book -> 1 (never below 2 nodes).
    assert!(
        String::from_utf8_lossy(&out.stderr)
            .contains("wrote 4 graphs (2 originals and 2 variants)")
    );
    let text = std::fs::read_to_string(&out_csv).unwrap();
    let variants: std::collections::BTreeSet<&str> = text
        .lines()
        .filter_map(|l| l.split(',').next())
        .filter(|s| s.starts_with("a~"))
        .collect();
    assert_eq!(variants.len(), 2, "{text}");
    assert_eq!(
        text.lines().count(),
        1 + 5 + 2 + 2,
        "originals, then the two 2-node variants"
    );

    let (data, config) = tiny_setup(dir.path(), 10);
    let aug = dir.path().join("aug.toml");
    std::fs::write(&aug, format!("{TINY}[augment]\nremove_probability = 0.3\n")).unwrap();
    for r in ["r1", "r2"] {
        run_ok(&mut train(
            &aug,
            &data,
            &dir.path().join(r),
            &["--epochs", "2"],
        ));
    }
    run_ok(&mut train(
        &config,
        &data,
        &dir.path().join("plain"),
        &["--epochs", "2"],
    ));
    let m = |r: &str| metrics_without_seconds(&dir.path().join(r));
    assert_eq!(m("r1"), m("r2"));
    assert_ne!(m("r1"), m("plain"));
}

#[test]
fn teaching_a_new_activity_grows_the_head_and_keeps_the_graph_layers() {
    let dir = common::tempdir();
    let (data, config) = tiny_setup(dir.path(), 15);
    // First only reading and working; then the data with eating too.
    let csv = std::fs::read_to_string(&data).unwrap();
    let old = dir.path().join("read_work.csv");
    std::fs::write(
        &old,
        csv.lines()
            .filter(|l| !l.contains(",eating,"))
            .collect::<Vec<_>>()
            .join("\n")
            + "\n",
    )
    .unwrap();
    let first = dir.path().join("first");
    run_ok(&mut train(&config, &old, &first, &[]));
    let taught = dir.path().join("first-taught");
    run_ok(
        hoi()
            .args(["train", "--quiet", "--epochs", "3", "--from"])
            .arg(&first)
            .arg("--data")
            .arg(&data),
    );
    assert!(
        taught.join("checkpoints/best.safetensors").is_file(),
        "default --out is DIR-taught"
    );
    let labels = |run: &Path| -> Vec<String> {
        let out = run_ok(
            hoi()
                .args(["export", "--run"])
                .arg(run)
                .arg("--out")
                .arg(run.join("export")),
        );
        drop(out);
        let card: serde_json::Value = serde_json::from_str(
            &std::fs::read_to_string(run.join("export/model_card.json")).unwrap(),
        )
        .unwrap();
        card["labels"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_str().unwrap().to_string())
            .collect()
    };
    assert_eq!(labels(&first), ["reading", "working"]);
    // A label the model never saw is no error for inference: labels are ignored there.
    let out = run_ok(
        hoi()
            .args(["infer", "--run"])
            .arg(&first)
            .arg("--input")
            .arg(&data),
    );
    assert_eq!(stdout(&out).lines().count(), 91);
    // Old labels keep their indices; the new one is appended.
    assert_eq!(labels(&taught), ["reading", "working", "eating"]);
    let out = run_ok(
        hoi()
            .args(["eval", "--json", "--run"])
            .arg(&taught)
            .arg("--data")
            .arg(&data),
    );
    let report: serde_json::Value = serde_json::from_str(&stdout(&out)).unwrap();
    assert_eq!(report["per_class"].as_object().unwrap().len(), 3);
    assert!(
        report["per_class"]["eating"]["recall"].as_f64().unwrap() > 0.0,
        "the new activity is learned: {report}"
    );
}

#[test]
fn calibrated_confidence_answers_unknown_below_the_threshold() {
    hoi::models::install();
    let dir = common::tempdir();
    let (data, _) = tiny_setup(dir.path(), 40);
    let config = dir.path().join("conf.toml");
    std::fs::write(
        &config,
        format!("{TINY}[confidence]\nthreshold = 0.65\ncalibrate = true\n"),
    )
    .unwrap();
    let run = dir.path().join("run");
    run_ok(&mut train(&config, &data, &run, &["--epochs", "15"]));
    let export = dir.path().join("export");
    let card = export_card(&run, &export);
    let t = card["temperature"].as_f64().unwrap();
    assert!(
        t > 0.0 && (t - 1.0).abs() > 1e-6,
        "a temperature was fitted: {t}"
    );
    // `last` is calibrated too, so `--checkpoint last` is not silently T = 1.
    let last = hoi::checkpoint::load(
        &hoi::checkpoint::path(&run, "last"),
        hoi::models::check_architecture,
    )
    .unwrap();
    assert!(
        (last.card.temperature - 1.0).abs() > 1e-6,
        "last: {}",
        last.card.temperature
    );
    let lines = infer_jsonl(&run, &data);
    for l in &lines {
        let top = l["probabilities"]
            .as_object()
            .unwrap()
            .values()
            .map(|v| v.as_f64().unwrap())
            .fold(0.0, f64::max);
        assert_eq!(l["label"] == "unknown", top < 0.65, "{l}");
    }
    let unknown = lines.iter().filter(|l| l["label"] == "unknown").count();
    assert!(
        unknown > 0 && unknown < lines.len(),
        "{unknown} of {}",
        lines.len()
    );
    let out = run_ok(
        hoi()
            .args(["eval", "--json", "--run"])
            .arg(&run)
            .arg("--data")
            .arg(&data),
    );
    let report: serde_json::Value = serde_json::from_str(&stdout(&out)).unwrap();
    let at = report["coverage"]
        .as_array()
        .unwrap()
        .iter()
        .find(|c| c["threshold"] == 0.65)
        .unwrap()
        .clone();
    assert!(
        (at["coverage"].as_f64().unwrap() - (1.0 - unknown as f64 / lines.len() as f64)).abs()
            < 1e-9
    );
    assert_eq!(report["threshold"], 0.65);
    assert!(
        run.join("eval/homecare/coverage.svg").is_file() && run.join("test/coverage.csv").is_file()
    );
    // explain answers by the same rule, and still explains the top class.
    let out = run_ok(
        hoi()
            .args(["explain", "--json", "--run"])
            .arg(&run)
            .arg("--input")
            .arg(&data),
    );
    let explained: Vec<serde_json::Value> = stdout(&out)
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(explained.len(), lines.len());
    for (e, l) in explained.iter().zip(&lines) {
        assert_eq!(
            (&e["sample"], &e["answer"]),
            (&l["sample"], &l["label"]),
            "{e}"
        );
        assert_ne!(e["label"], "unknown");
    }
}

/// On data a correct model separates (each activity has its own object, at
/// its own place), accuracy on fresh data is near 1: a floor that a broken
/// encoder, network or report cannot reach.
#[test]
fn eval_accuracy_is_high_where_the_classes_are_separable() {
    let dir = common::tempdir();
    let write = |name: &str, seed: u64| {
        // A tiny LCG for the jitter: deterministic, no dependency.
        let mut state = seed;
        let mut jitter = move || {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((state >> 33) as f64 / (1u64 << 31) as f64 - 0.5) * 0.1
        };
        let mut text = String::from(HEADER);
        for i in 0..90 {
            let (label, object, x) = [
                ("eating", "salad", -0.3),
                ("reading", "book", 0.0),
                ("working", "laptop", 0.3),
            ][i % 3];
            text.push_str(&format!(
                "s{i},{label},face,{:.3},{:.3},1\n",
                jitter(),
                jitter()
            ));
            text.push_str(&format!(
                "s{i},{label},{object},{:.3},{:.3},0.7\n",
                x + jitter(),
                0.3 + jitter()
            ));
        }
        let path = dir.path().join(name);
        std::fs::write(&path, text).unwrap();
        path
    };
    let (train_file, fresh) = (write("train.csv", 1), write("fresh.csv", 2));
    let config = dir.path().join("tiny.toml");
    std::fs::write(&config, TINY).unwrap();
    let run = dir.path().join("run");
    run_ok(&mut train(&config, &train_file, &run, &["--epochs", "30"]));
    let out = run_ok(
        hoi()
            .args(["eval", "--json", "--run"])
            .arg(&run)
            .arg("--data")
            .arg(&fresh),
    );
    let report: serde_json::Value = serde_json::from_str(&stdout(&out)).unwrap();
    let acc = report["accuracy"].as_f64().unwrap();
    assert!(acc >= 0.95, "accuracy {acc} on separable data: {report}");
}

/// `--set` overrides a key as the file would (the run stores the resolved
/// config), `hoi config show` prints the same resolution, and a bad `--set`
/// fails before any work, naming itself.
#[test]
fn set_overrides_reach_the_run_and_config_show() {
    hoi::models::install();
    let dir = common::tempdir();
    let (data, config) = tiny_setup(dir.path(), 8);
    let run = dir.path().join("run");
    let sets = ["--set", "train.epochs=1", "--set", "ecc.widths=[6, 7]"];
    run_ok(&mut train(&config, &data, &run, &sets));
    let stored = hoi::config::Config::load(&run.join("config.toml")).unwrap();
    assert_eq!(stored.train.epochs, 1);
    assert_eq!(stored.section::<EccConfig>().widths, vec![6, 7]);
    assert_eq!(
        stored.section::<EccConfig>().fc,
        vec![12],
        "the file's other keys stay"
    );
    let metrics = std::fs::read_to_string(run.join("metrics.csv")).unwrap();
    assert_eq!(metrics.lines().count(), 2, "one epoch: {metrics}");
    let shown = run_ok(
        hoi()
            .args(["config", "show", "--config"])
            .arg(&config)
            .args(sets),
    );
    let shown = hoi::config::Config::parse(&stdout(&shown)).unwrap();
    assert_eq!(
        (shown.section::<EccConfig>(), &shown.train),
        (stored.section::<EccConfig>(), &stored.train)
    );
    let bad = hoi()
        .args(["train", "--config"])
        .arg(&config)
        .arg("--data")
        .arg(&data)
        .arg("--out")
        .arg(dir.path().join("bad"))
        .args(["--set", "ecc.width=[6]"])
        .output()
        .unwrap();
    assert!(!bad.status.success());
    let err = String::from_utf8_lossy(&bad.stderr);
    assert!(
        err.contains("--set ecc.width=[6]: unknown key `ecc.width`: did you mean `ecc.widths`?"),
        "{err}"
    );
    assert!(!dir.path().join("bad").exists(), "nothing written");
}

/// Shell ergonomics: completions for each shell, a man page, an example at
/// the end of every subcommand's help, and plain epoch lines off a terminal.
#[test]
fn completions_man_page_examples_and_plain_progress() {
    for (shell, marker) in [
        ("bash", "_hoi()"),
        ("zsh", "#compdef hoi"),
        ("fish", "complete -c hoi"),
    ] {
        let out = stdout(&run_ok(hoi().args(["completions", shell])));
        assert!(
            out.contains(marker) && out.contains("train"),
            "{shell}: {out:.200}"
        );
    }
    let man = stdout(&run_ok(hoi().arg("man")));
    assert!(
        man.contains(".TH hoi 1") && man.contains("train"),
        "{man:.200}"
    );
    for command in [
        "train",
        "cv",
        "baseline",
        "config",
        "eval",
        "infer",
        "explain",
        "augment",
        "export",
        "import",
        "synth",
        "ablate",
        "bench",
        "completions",
        "man",
    ] {
        let help = stdout(&run_ok(hoi().args([command, "--help"])));
        assert!(
            help.contains("Example:\n  hoi "),
            "hoi {command} --help has no example:\n{help}"
        );
    }
    // stderr is a pipe here: no bar, no carriage returns or escapes.
    let dir = common::tempdir();
    let (data, config) = tiny_setup(dir.path(), 8);
    let out = hoi()
        .args(["train", "--config"])
        .arg(&config)
        .arg("--data")
        .arg(&data)
        .arg("--out")
        .arg(dir.path().join("run"))
        .output()
        .unwrap();
    assert!(out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("epoch    1  train_loss"), "{err}");
    assert!(!err.contains('\r') && !err.contains('\u{1b}'), "{err:?}");
}

/// Early stopping ends the run `patience` epochs after the last improvement
/// (here none can count: min_delta is above any change of accuracy), says so,
/// and a resumed stopped run trains no further.
#[test]
fn early_stopping_stops_and_stays_stopped() {
    let dir = common::tempdir();
    let (data, config) = tiny_setup(dir.path(), 8);
    let run = dir.path().join("run");
    let sets = [
        "--set",
        "train.epochs=30",
        "--set",
        "train.patience=2",
        "--set",
        "train.min_delta=1.0",
        "--set",
        "train.schedule=\"cosine\"",
    ];
    let out = hoi()
        .args(["train", "--config"])
        .arg(&config)
        .arg("--data")
        .arg(&data)
        .arg("--out")
        .arg(&run)
        .args(sets)
        .output()
        .unwrap();
    assert!(out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("early stopping after epoch 3: val_acc has not improved by more than 1 for 2 epochs (best: epoch"),
        "{err}"
    );
    let metrics = std::fs::read_to_string(run.join("metrics.csv")).unwrap();
    assert_eq!(metrics.lines().count(), 1 + 3, "{metrics}");
    // The cosine schedule's rates over 30 epochs, as metrics.csv records them.
    let lr: Vec<f64> = metrics
        .lines()
        .skip(1)
        .map(|l| l.split(',').nth(6).unwrap().parse().unwrap())
        .collect();
    for (e, got) in lr.iter().enumerate() {
        let want = 0.5 * 0.005 * (1.0 + (std::f64::consts::PI * e as f64 / 30.0).cos());
        assert!((got - want).abs() < 1e-12, "{lr:?}");
    }
    run_ok(hoi().args(["train", "--quiet", "--resume"]).arg(&run));
    let again = std::fs::read_to_string(run.join("metrics.csv")).unwrap();
    assert_eq!(again.lines().count(), 4, "{again}");
}

/// `save_top_k` keeps the checkpoints of the k best epochs by the monitored
/// metric, as metrics.csv ranks them (ties to the earlier epoch), and each
/// one evaluates like `best`.
#[test]
fn the_top_k_epochs_keep_their_checkpoints() {
    hoi::models::install();
    let dir = common::tempdir();
    let (data, config) = tiny_setup(dir.path(), 10);
    let run = dir.path().join("run");
    let sets = ["--set", "train.epochs=7", "--set", "train.save_top_k=3"];
    run_ok(&mut train(&config, &data, &run, &sets));
    let metrics = std::fs::read_to_string(run.join("metrics.csv")).unwrap();
    let mut ranked: Vec<(usize, f64)> = metrics
        .lines()
        .skip(1)
        .map(|l| {
            let c: Vec<&str> = l.split(',').collect();
            (c[0].parse().unwrap(), c[4].parse().unwrap())
        })
        .collect();
    ranked.sort_by(|a, b| b.1.total_cmp(&a.1).then(a.0.cmp(&b.0)));
    let mut want: Vec<String> = ranked[..3]
        .iter()
        .map(|(e, _)| format!("epoch-{e:04}.safetensors"))
        .collect();
    want.sort();
    let mut kept: Vec<String> = std::fs::read_dir(run.join("checkpoints"))
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.starts_with("epoch-"))
        .collect();
    kept.sort();
    assert_eq!(kept, want, "{metrics}");
    let best = hoi::checkpoint::load(
        &hoi::checkpoint::path(&run, "best"),
        hoi::models::check_architecture,
    )
    .unwrap();
    assert_eq!(best.card.best_epoch, Some(ranked[0].0));
    let top = run.join("checkpoints").join(&want[0]);
    run_ok(
        hoi()
            .args(["eval", "--json", "--run"])
            .arg(&run)
            .arg("--data")
            .arg(&data)
            .arg("--checkpoint")
            .arg(&top),
    );
}

/// A run with a separate test file reports on that file: the explained
/// graphs are its samples, not same-named samples of the training file.
#[test]
fn the_report_explains_the_test_file_of_a_run_that_has_one() {
    let dir = common::tempdir();
    let (data, config) = tiny_setup(dir.path(), 8);
    let test = dir.path().join("test.csv");
    std::fs::write(
        &test,
        format!("{HEADER}only-in-test,eating,face,0,0,1\nonly-in-test,eating,soup,0.1,0.1,0.8\nonly-in-test,eating,salad,0,0.2,0.7\n"),
    )
    .unwrap();
    let run = dir.path().join("run");
    run_ok(&mut train(
        &config,
        &data,
        &run,
        &["--test-data", test.to_str().unwrap()],
    ));
    run_ok(hoi().args(["report", "--run"]).arg(&run));
    let html = std::fs::read_to_string(run.join("report.html")).unwrap();
    let explained = &html[html
        .find("<section id=\"explained\">")
        .expect("explained graphs")..];
    assert!(
        explained.contains("<h3>only-in-test (true: eating)"),
        "{explained:.400}"
    );
    assert!(
        !explained.contains("<h3>s0"),
        "a training sample under the test heading"
    );
}

/// Issue 33: `--threads N` sets the threads hoi computes on, says so in the
/// run's `time:` line, and changes no weight: the fused passes sum in chunk
/// order whatever the thread count, so 1 and 2 threads write the same
/// checkpoint bytes. `hoi bench --compare` refuses a reference measured on
/// another thread count, batch or data file, before measuring anything.
#[test]
fn threads_change_the_time_not_the_weights() {
    let dir = common::tempdir();
    let (data, config) = tiny_setup(dir.path(), 8);
    let mut bytes = Vec::new();
    for n in ["1", "2"] {
        let out = dir.path().join(format!("run{n}"));
        let o = run_ok(
            hoi()
                .args(["--threads", n, "train", "--config"])
                .arg(&config)
                .arg("--data")
                .arg(&data)
                .arg("--out")
                .arg(&out),
        );
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(err.contains(&format!("({n} CPU threads)")), "{err}");
        bytes.push(std::fs::read(out.join("checkpoints/last.safetensors")).unwrap());
    }
    assert!(
        bytes[0] == bytes[1],
        "1 and 2 threads trained different weights"
    );
    let reference = dir.path().join("torch.json");
    std::fs::write(
        &reference,
        r#"{"impl": "torch", "threads": 3, "batch": 1000, "train_graphs": 4000, "epochs": 3, "train_s": 1.0}"#,
    )
    .unwrap();
    let err = support::run_fails(
        hoi()
            .args(["bench", "--threads", "2", "--compare"])
            .arg(&reference),
    );
    assert!(
        err.contains("the reference ran with threads = 3, this run with 2: ratios between them would compare unlike with unlike; pass --threads 3"),
        "{err}"
    );
    let err = support::run_fails(
        hoi()
            .args(["bench", "--threads", "3", "--batch", "500", "--compare"])
            .arg(&reference),
    );
    assert!(err.contains("batch = 1000, this run with 500"), "{err}");
    // The references print their data file's hash: another file, or none,
    // is refused too.
    let hashed = dir.path().join("torch-data.json");
    std::fs::write(
        &hashed,
        r#"{"impl": "torch", "threads": 2, "batch": 1000, "train_graphs": 4000, "data_sha256": "00ab"}"#,
    )
    .unwrap();
    let err = support::run_fails(
        hoi()
            .args(["bench", "--threads", "2", "--compare"])
            .arg(&hashed),
    );
    assert!(
        err.contains("the reference ran on a data file (sha256 00ab), this run on generated graphs: pass --data"),
        "{err}"
    );
    let err = support::run_fails(
        hoi()
            .args(["bench", "--threads", "2", "--data"])
            .arg(&data)
            .arg("--compare")
            .arg(&hashed),
    );
    assert!(
        err.contains(
            "the reference ran on a data file with sha256 00ab, this run's --data has sha256 "
        ),
        "{err}"
    );
    let zero = hoi().args(["train", "--threads", "0"]).output().unwrap();
    assert!(!zero.status.success());
    let err = String::from_utf8_lossy(&zero.stderr);
    assert!(err.contains("invalid value '0' for '--threads"), "{err}");
}

/// Issue 33: the fused training step is held to burn's autodiff over a
/// whole run, not one step at the initial weights (whose biases are zero):
/// the same config trained for 54 steps (6 epochs of 9 batches) by each path
/// ends with the same parameters. Both paths compute the same sums in
/// another order, so each step differs by f32 rounding (about 1e-7 of a
/// value), which Adam's normalised updates carry forward: 3.6e-7 at most
/// after 54 steps here, and the bound is 1e-5; a wrong bias or weight
/// gradient moves a parameter by up to a learning-rate step (5e-3) a step.
#[test]
fn the_fused_step_trains_as_burn_autodiff_does_over_a_run() {
    hoi::models::install();
    let dir = common::tempdir();
    let (data, config) = tiny_setup(dir.path(), 40);
    let mut params = Vec::new();
    for fused in ["true", "false"] {
        let out = dir.path().join(format!("fused-{fused}"));
        run_ok(&mut train(
            &config,
            &data,
            &out,
            &[
                "--set",
                &format!("train.fused={fused}"),
                "--set",
                "train.batch_size=16",
                "--set",
                "train.epochs=6",
            ],
        ));
        let ck = hoi::checkpoint::load(
            &out.join("checkpoints/last.safetensors"),
            hoi::models::check_architecture,
        )
        .unwrap();
        assert!(ck.card.adam_step >= 50, "{} steps", ck.card.adam_step);
        params.push(ck.model);
    }
    let (a, b) = (&params[0], &params[1]);
    assert_eq!(a.len(), b.len());
    let mut worst = 0f32;
    let mut biases_moved = 0;
    for (x, y) in a.iter().zip(b) {
        assert_eq!((&x.name, &x.shape), (&y.name, &y.shape));
        for (p, q) in x.values.iter().zip(&y.values) {
            worst = worst.max((p - q).abs());
        }
        if x.name.ends_with("bias") && x.values.iter().any(|v| v.abs() > 1e-3) {
            biases_moved += 1;
        }
    }
    assert!(
        biases_moved >= 3,
        "the run moved {biases_moved} bias tensors"
    );
    assert!(
        worst < 1e-3,
        "the paths' parameters differ by up to {worst}"
    );
    eprintln!("fused vs autodiff after a run: largest parameter difference {worst:e}");
}

/// `synth homecare` without `--skeleton` writes what the binary before
/// keypoints wrote (the fixture, from 9291c9d), byte for byte; `--skeleton`
/// adds a scored body to every scene and the two confusable pairs.
#[test]
fn synth_homecare_default_output_is_unchanged_and_skeleton_adds_a_body() {
    let dir = common::tempdir();
    let plain = dir.path().join("plain.csv");
    support::synth_homecare(&plain, 10, 7);
    let fixture = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures/synth/homecare-per-scenario-10-seed-7.csv");
    assert!(
        std::fs::read(&plain).unwrap() == std::fs::read(&fixture).unwrap(),
        "synth homecare --per-scenario 10 --seed 7 differs from {}",
        fixture.display()
    );
    let body = dir.path().join("body.csv");
    run_ok(
        hoi()
            .args([
                "synth",
                "homecare",
                "--skeleton",
                "--per-scenario",
                "5",
                "--out",
            ])
            .arg(&body),
    );
    let text = std::fs::read_to_string(&body).unwrap();
    assert!(
        text.starts_with("sample,label,object,x,y,z,confidence\n"),
        "{}",
        &text[..80]
    );
    for word in [
        "arranging_books",
        "clearing_table",
        "bookshelf",
        "left_wrist",
        "right_ankle",
    ] {
        assert!(text.contains(word), "no {word}");
    }
    let help = stdout(&run_ok(hoi().args(["synth", "homecare", "--help"])));
    assert!(
        help.contains("--skeleton") && help.contains("COCO-17"),
        "{help}"
    );
}

/// Issue 32: `hoi ablate --case skeleton` trains one config on four inputs
/// of the same generated scenes and split (objects only, + face, + skeleton,
/// all three) and says what the body adds. On `synth homecare --skeleton`
/// scenes the objects of each confusable pair share one layout: without the
/// body a pair stays near chance; with it, far above. (Measured with this
/// test's 60 scenes a scenario and 15 epochs: 47.9 % and 44.7 % on the two
/// pairs from objects alone, 93.8 % and 100 % with the skeleton.) A
/// sequence model's config is refused.
#[test]
fn ablate_skeleton_shows_what_the_body_adds() {
    let dir = common::tempdir();
    let out = dir.path().join("abl");
    let o = run_ok(
        hoi()
            .args(["ablate", "--case", "skeleton", "--config"])
            .arg(repo().join("configs/ecc-skeleton.toml"))
            .args(["--per-scenario", "60", "--epochs", "15", "--quiet", "--out"])
            .arg(&out),
    );
    let table = stdout(&o);
    let csv = std::fs::read_to_string(out.join("skeleton.csv")).unwrap();
    assert!(out.join("skeleton.md").is_file());
    let cell = |input: &str, pair: &str| -> f64 {
        csv.lines()
            .find(|l| l.starts_with(&format!("{input},{pair},")))
            .unwrap_or_else(|| panic!("no {input} / {pair} in {csv}"))
            .split(',')
            .nth(2)
            .unwrap()
            .parse()
            .unwrap()
    };
    for pair in ["reading / arranging_books", "eating / clearing_table"] {
        assert!(
            cell("objects", pair) < 0.7,
            "{pair} from objects alone: {table}"
        );
        assert!(
            cell("objects+face", pair) < 0.7,
            "{pair} from objects + face: {table}"
        );
        assert!(
            cell("objects+skeleton", pair) > 0.85,
            "{pair} with the body: {table}"
        );
    }
    assert!(cell("objects+face+skeleton", "overall") > 0.9, "{table}");
    let err = support::run_fails(
        hoi()
            .args(["ablate", "--case", "skeleton", "--config"])
            .arg(repo().join("configs/gcn_gru.toml"))
            .arg("--out")
            .arg(dir.path().join("no")),
    );
    assert!(
        err.contains(
            "hoi ablate --case skeleton compares inputs of a scene-graph model (ecc, gat)"
        ),
        "{err}"
    );
}
