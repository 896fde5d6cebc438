//! Splits that cannot leak (issue 13), through the real binary: a wide
//! folder's neighbouring frames, augmented variants and recordings never sit
//! on two sides, and `hoi cv` tests every part once.

#[path = "../src/testutil.rs"]
mod common;
mod support;

use std::collections::{HashMap, HashSet};
use std::path::Path;

use support::{hoi, run_ok, stdout, synth_homecare};

const SMALL: &str = "[data]\ntest_fraction = 0.2\nval_fraction = 0.1\n\
                     [ecc]\nembedding_dim = 4\nwidths = [4]\nfc = [4]\n[train]\nepochs = 1\n";

fn split_json(run: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(run.join("split.json")).unwrap()).unwrap()
}

fn names(v: &serde_json::Value, side: &str) -> Vec<String> {
    v[side]
        .as_array()
        .unwrap()
        .iter()
        .map(|s| s.as_str().unwrap().to_string())
        .collect()
}

fn wide_folder(dir: &Path) -> std::path::PathBuf {
    let wide = dir.join("wide");
    run_ok(
        hoi()
            .args(["synth", "homecare", "--wide", "--per-scenario", "6"])
            .args(["--frames", "10", "--seed", "5", "--out"])
            .arg(&wide),
    );
    wide
}

fn train(dir: &Path, data: &Path, config: &str, out: &str) -> std::process::Output {
    let c = dir.join(format!("{out}.toml"));
    std::fs::write(&c, config).unwrap();
    run_ok(
        hoi()
            .args(["train", "--config"])
            .arg(&c)
            .arg("--data")
            .arg(data)
            .arg("--out")
            .arg(dir.join(out)),
    )
}

#[test]
fn a_wide_recording_is_cut_in_time_blocks_with_no_neighbours_across() {
    let dir = common::tempdir();
    let wide = wide_folder(dir.path());
    let o = train(dir.path(), &wide, SMALL, "run");
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("split by time: contiguous blocks within each of 3 recordings"),
        "{err}"
    );
    let split = split_json(&dir.path().join("run"));
    assert!(split["rule"].as_str().unwrap().starts_with("time:"));
    let mut side: HashMap<String, usize> = HashMap::new();
    for (k, s) in ["train", "val", "test", "left_out"].iter().enumerate() {
        for n in names(&split, s) {
            side.insert(n, k);
        }
    }
    // 3 recordings × 60 frames (6 scenes × 10), every frame somewhere.
    assert_eq!(side.len(), 180);
    for p in 0..3 {
        for line in 1..60 {
            let a = side[&format!("pattern{p}:{line}")];
            let b = side[&format!("pattern{p}:{}", line + 1)];
            assert!(
                a == b || a == 3 || b == 3,
                "pattern{p} lines {line}, {} on two sides",
                line + 1
            );
        }
        // The test block is the end of each recording.
        let tested: Vec<usize> = (1..=60)
            .filter(|l| side[&format!("pattern{p}:{l}")] == 2)
            .collect();
        assert!(
            !tested.is_empty() && tested.iter().all(|&l| l > 45),
            "{tested:?}"
        );
    }
}

#[test]
fn a_sample_split_of_recordings_is_allowed_with_a_warning() {
    let dir = common::tempdir();
    let wide = wide_folder(dir.path());
    let config = dir.path().join("c.toml");
    std::fs::write(&config, SMALL).unwrap();
    // As the README runs it: the flag overrides the config's data.split.
    let o = run_ok(
        hoi()
            .args(["train", "--split", "sample", "--config"])
            .arg(&config)
            .arg("--data")
            .arg(&wide)
            .arg("--out")
            .arg(dir.path().join("run")),
    );
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("warning: data.split = \"sample\" on data with recordings")
            && err.contains("overstates accuracy"),
        "{err}"
    );
    assert!(
        err.contains("split by sample: 180 samples at random"),
        "{err}"
    );
}

#[test]
fn augmented_variants_stay_on_their_scenes_side() {
    let dir = common::tempdir();
    let data = dir.path().join("d.csv");
    synth_homecare(&data, 8, 2);
    let augmented = dir.path().join("aug.csv");
    let o = run_ok(
        hoi()
            .args(["augment", "--input"])
            .arg(&data)
            .arg("--out")
            .arg(&augmented),
    );
    let header = std::fs::read_to_string(&augmented)
        .unwrap()
        .lines()
        .next()
        .unwrap()
        .to_string();
    assert!(header.contains(",group,"), "{header}");
    assert!(String::from_utf8_lossy(&o.stderr).contains("variants"));
    train(dir.path(), &augmented, SMALL, "run");
    let split = split_json(&dir.path().join("run"));
    let scenes = |side: &str| -> HashSet<String> {
        names(&split, side)
            .into_iter()
            .map(|n| n.split('~').next().unwrap().to_string())
            .collect()
    };
    let (tr, va, te) = (scenes("train"), scenes("val"), scenes("test"));
    assert!(!te.is_empty());
    assert!(tr.is_disjoint(&te) && tr.is_disjoint(&va) && va.is_disjoint(&te));
    assert!(
        split["rule"].as_str().unwrap().starts_with("group:"),
        "{}",
        split["rule"]
    );
}

#[test]
fn a_group_column_keeps_recordings_whole() {
    let dir = common::tempdir();
    // 2 labels × 10 recordings × 3 samples; the group names the recording.
    let mut text = String::from("sample,label,group,object,x,y,z\n");
    for l in 0..2 {
        for r in 0..10 {
            for k in 0..3 {
                let s = format!("l{l}r{r}k{k}");
                let x = 0.1 * l as f32 + 0.01 * k as f32;
                text.push_str(&format!(
                    "{s},act{l},rec{l}-{r},face,0,0,1\n{s},act{l},rec{l}-{r},book,{x},0.2,0.8\n"
                ));
            }
        }
    }
    let data = dir.path().join("g.csv");
    std::fs::write(&data, text).unwrap();
    let o = train(dir.path(), &data, SMALL, "run");
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("split by group: 20 recordings at random, stratified by label"),
        "{err}"
    );
    let split = split_json(&dir.path().join("run"));
    let recs = |side: &str| -> HashSet<String> {
        names(&split, side)
            .into_iter()
            .map(|n| n[..n.find('k').unwrap()].to_string())
            .collect()
    };
    assert!(recs("train").is_disjoint(&recs("test")));
    // Stratified: 2 of each label's 10 recordings in test.
    let test: Vec<String> = recs("test").into_iter().collect();
    assert_eq!(test.len(), 4, "{test:?}");
    assert_eq!(
        test.iter().filter(|r| r.starts_with("l0")).count(),
        2,
        "{test:?}"
    );
    // A sample whose rows disagree on the group is an error at its line.
    std::fs::write(
        &data,
        "sample,label,group,object,x,y,z\ns,a,g1,face,0,0,1\ns,a,g2,book,0,0,1\n",
    )
    .unwrap();
    let err = support::run_fails(
        hoi()
            .args(["train", "--data"])
            .arg(&data)
            .arg("--out")
            .arg(dir.path().join("bad")),
    );
    assert!(
        err.contains("g.csv:3:3:") && err.contains("all rows of a sample share one group"),
        "{err}"
    );
}

#[test]
fn cv_tests_every_part_once_and_summarises() {
    let dir = common::tempdir();
    let data = dir.path().join("d.csv");
    synth_homecare(&data, 10, 1);
    let config = dir.path().join("c.toml");
    std::fs::write(&config, SMALL).unwrap();
    for (input, name) in [(data.clone(), "cv"), (wide_folder(dir.path()), "wide-cv")] {
        let out = dir.path().join(name);
        let o = run_ok(
            hoi()
                .args(["cv", "--folds", "3", "--config"])
                .arg(&config)
                .arg("--data")
                .arg(&input)
                .arg("--out")
                .arg(&out),
        );
        let md = stdout(&o);
        assert!(md.starts_with("3-fold cross-validation (split by "), "{md}");
        assert!(md.contains("| mean ± sd |"), "{md}");
        assert_eq!(md, std::fs::read_to_string(out.join("cv.md")).unwrap());
        let csv = std::fs::read_to_string(out.join("cv.csv")).unwrap();
        let rows: Vec<&str> = csv.lines().collect();
        assert_eq!(rows.len(), 1 + 3 + 2, "{csv}");
        // Every fold's test samples are disjoint from the others' and from its
        // own training side.
        let mut tested: HashSet<String> = HashSet::new();
        for k in 1..=3 {
            let split = split_json(&out.join(format!("fold-{k}")));
            let test = names(&split, "test");
            let train: HashSet<String> = names(&split, "train").into_iter().collect();
            assert!(!test.is_empty());
            for t in test {
                assert!(!train.contains(&t));
                assert!(tested.insert(t), "tested twice");
            }
        }
        // The fold accuracies in the table are the runs' own test reports.
        let acc: f64 = rows[1].split(',').nth(2).unwrap().parse().unwrap();
        let report: serde_json::Value = serde_json::from_str(
            &std::fs::read_to_string(out.join("fold-1/test/report.json")).unwrap(),
        )
        .unwrap();
        assert!((acc - report["accuracy"].as_f64().unwrap()).abs() < 1e-6);
    }
}
