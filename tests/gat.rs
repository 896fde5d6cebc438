//! The third model, GATv2 (`model = "gat"`), through the real binary: every
//! command a trained run meets, parity of its export with an independent
//! plain-Python GATv2Conv, that it learns the homecare activities on a
//! held-out split, and that checkpoints of every model written by earlier
//! hoi versions still load and answer as they did.

#[path = "../src/testutil.rs"]
mod common;
mod support;

use std::path::{Path, PathBuf};
use std::process::Command;

use support::{hoi, run_ok, stdout, synth_homecare, train_quietly};

fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// Two small GATv2 runs: several heads with positions only, and one head
/// with the distance as a fourth edge feature (edge_dim 4).
const CONFIGS: [&str; 2] = [
    "model = \"gat\"\nseed = 3\n[data]\nval_fraction = 0.0\ntest_fraction = 0.0\n[gat]\nembedding_dim = 8\nheads = 3\nwidths = [6, 5]\nfc = [8]\n[train]\nepochs = 3\nbatch_size = 16\n",
    "model = \"gat\"\nseed = 4\n[data]\nval_fraction = 0.0\ntest_fraction = 0.0\n[graph]\nedge_distance = true\n[gat]\nembedding_dim = 5\nheads = 1\nwidths = [7]\nfc = []\nnegative_slope = 0.1\n[train]\nepochs = 2\nbatch_size = 16\n",
];

fn json_lines(text: &str) -> Vec<serde_json::Value> {
    text.lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect()
}

fn infer_jsonl(checkpoint: &Path, input: &Path) -> Vec<serde_json::Value> {
    json_lines(&stdout(&run_ok(
        hoi()
            .args(["infer", "--format", "jsonl", "--run"])
            .arg(checkpoint.parent().unwrap())
            .arg("--checkpoint")
            .arg(checkpoint)
            .arg("--input")
            .arg(input),
    )))
}

fn softmax(logits: &[f64]) -> Vec<f64> {
    let m = logits.iter().cloned().fold(f64::MIN, f64::max);
    let z: f64 = logits.iter().map(|l| (l - m).exp()).sum();
    logits.iter().map(|l| (l - m).exp() / z).collect()
}

#[test]
fn a_gat_run_answers_explains_reports_and_exports_as_gatv2conv_does() {
    let dir = common::tempdir();
    let data = dir.path().join("homecare.csv");
    synth_homecare(&data, 8, 5);
    let labels = ["eating", "reading", "working"];
    for (k, config) in CONFIGS.iter().enumerate() {
        let run = dir.path().join(format!("gat{k}"));
        train_quietly(config, &data, &run);
        let best = run.join("checkpoints/best.safetensors");
        let ours = infer_jsonl(&best, &data);
        assert_eq!(ours.len(), 48);

        let eval = stdout(&run_ok(
            hoi()
                .args(["eval", "--run"])
                .arg(&run)
                .arg("--data")
                .arg(&data),
        ));
        assert!(eval.contains("on 48 graphs"), "{eval}");
        let explained = stdout(&run_ok(
            hoi()
                .args(["explain", "--run"])
                .arg(&run)
                .arg("--input")
                .arg(&data),
        ));
        assert!(explained.contains("log-odds"), "{explained}");
        run_ok(hoi().args(["report", "--run"]).arg(&run));
        let page = std::fs::read_to_string(run.join("report.html")).unwrap();
        assert!(page.contains("<svg"), "the report draws its charts");

        let export = dir.path().join(format!("export{k}"));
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
        assert_eq!(card["model"], "gat");
        assert_eq!(card["input"]["edge_dim"], if k == 0 { 3 } else { 4 });
        let heads = card["architecture"]["heads"].as_u64().unwrap();
        let width = card["architecture"]["gat_widths"][0].as_u64().unwrap();
        assert_eq!(
            card["tensors"]["convs.0.att"],
            serde_json::json!([1, heads, width])
        );

        // An independent GATv2Conv in plain Python, written from PyG's
        // definitions, on the exported weights. 1e-5: f32 sums of a few
        // dozen terms each against Python's f64.
        let reference = run_ok(
            Command::new("python3")
                .arg(repo().join("tests/reference/gat_reference.py"))
                .arg(&export)
                .arg(&data),
        );
        let theirs = json_lines(&stdout(&reference));
        assert_eq!(theirs.len(), ours.len());
        let mut worst = 0f64;
        for (a, b) in ours.iter().zip(&theirs) {
            assert_eq!(a["sample"], b["sample"]);
            let logits: Vec<f64> = b["logits"]
                .as_array()
                .unwrap()
                .iter()
                .map(|v| v.as_f64().unwrap())
                .collect();
            for (l, p_ref) in labels.iter().zip(softmax(&logits)) {
                let p = a["probabilities"][l].as_f64().unwrap();
                worst = worst.max((p - p_ref).abs());
            }
        }
        assert!(worst < 1e-5, "config {k}: {worst} from the reference");
    }
}

#[test]
fn gat_learns_the_homecare_activities_on_a_held_out_split() {
    let dir = common::tempdir();
    let data = dir.path().join("homecare.csv");
    synth_homecare(&data, 100, 7);
    let run = dir.path().join("gat");
    train_quietly(
        "model = \"gat\"\nseed = 1\n[data]\nval_fraction = 0.0\ntest_fraction = 0.25\n[gat]\nembedding_dim = 16\nheads = 2\nwidths = [8, 8]\nfc = [16]\n[train]\nepochs = 30\nbatch_size = 32\nlearning_rate = 3e-3\n",
        &data,
        &run,
    );
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(run.join("test/report.json")).unwrap())
            .unwrap();
    assert_eq!(report["graphs"], 150);
    // Chance is 1/3 and the object sets alone reach about 0.77 on this
    // generator (`hoi baseline`); positions must take it well past both.
    // (Seeds 1-4 of this config gave 0.91-0.93.)
    let accuracy = report["accuracy"].as_f64().unwrap();
    assert!(accuracy >= 0.85, "test accuracy {accuracy}");
}

#[test]
fn checkpoints_of_every_model_written_before_still_answer_as_they_did() {
    let fixtures = repo().join("tests/fixtures/checkpoints");
    for (model, input) in [
        ("ecc", "homecare.csv"),
        ("gcn-gru", "factory.csv"),
        ("gat", "homecare.csv"),
    ] {
        let ours = infer_jsonl(
            &fixtures.join(format!("{model}.safetensors")),
            &fixtures.join(input),
        );
        let then =
            json_lines(&std::fs::read_to_string(fixtures.join(format!("{model}.jsonl"))).unwrap());
        assert!(!then.is_empty());
        // The same code path on the same weights: the same f32 values.
        assert_eq!(
            ours, then,
            "{model}: today's answers differ from the recorded ones"
        );
    }
}
