//! hoi never removes or overwrites a file it did not create: `hoi train
//! --force` replaces only an earlier run's own files, and every command that
//! writes refuses to replace a file that is not hoi's. Each case of issue 18's
//! data-loss report, through the real binary.

#[path = "../src/testutil.rs"]
mod common;
mod support;

use std::path::{Path, PathBuf};

use support::{hoi, run_fails, run_ok};

const TINY: &str = r#"
seed = 3
[data]
test_fraction = 0.25
val_fraction = 0.2
[ecc]
embedding_dim = 8
widths = [6]
fc = [8]
[train]
epochs = 1
batch_size = 32
"#;

/// Writes generated data (hoi's) and the user's config (not hoi's) into `dir`.
fn setup(dir: &Path) -> (PathBuf, PathBuf) {
    let data = dir.join("data.csv");
    synth(&data);
    let config = dir.join("c.toml");
    std::fs::write(&config, TINY).unwrap();
    (data, config)
}

fn synth(out: &Path) {
    run_ok(
        hoi()
            .args(["synth", "homecare", "--per-scenario", "8", "--out"])
            .arg(out),
    );
}

fn train(config: &Path, data: &Path, out: &Path) -> std::process::Command {
    let mut c = hoi();
    c.args(["train", "--quiet", "--config"])
        .arg(config)
        .arg("--data")
        .arg(data)
        .arg("--out")
        .arg(out);
    c
}

/// Every file below `dir`, relative, with its bytes.
fn snapshot(dir: &Path) -> Vec<(PathBuf, Vec<u8>)> {
    fn walk(root: &Path, dir: &Path, out: &mut Vec<(PathBuf, Vec<u8>)>) {
        for e in std::fs::read_dir(dir).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                walk(root, &p, out);
            } else {
                let rel = p.strip_prefix(root).unwrap().to_path_buf();
                out.push((rel, std::fs::read(&p).unwrap()));
            }
        }
    }
    let mut v = Vec::new();
    walk(dir, dir, &mut v);
    v.sort();
    v
}

#[test]
fn force_into_the_working_folder_is_refused_and_removes_nothing() {
    let tmp = common::tempdir();
    let config = tmp.path().join("c.toml");
    std::fs::write(&config, TINY).unwrap();
    let work = tmp.path().join("mywork");
    let data = work.join("data.csv");
    synth(&data);
    run_ok(&mut train(&config, &data, &work));
    // The user's own files beside the run, and a subfolder.
    std::fs::copy(&data, work.join("mydata.csv")).unwrap();
    std::fs::write(work.join("important.txt"), "mine").unwrap();
    std::fs::create_dir(work.join("sub")).unwrap();
    std::fs::write(work.join("sub/notes.txt"), "mine too").unwrap();
    let before = snapshot(tmp.path());
    for out in [Path::new("."), Path::new(".."), &work] {
        let err = run_fails(
            train(&config, Path::new("mydata.csv"), out)
                .current_dir(&work)
                .arg("--force"),
        );
        assert!(err.contains("working folder"), "{out:?}: {err}");
        assert!(err.contains("--out runs/NAME"), "{err}");
    }
    assert_eq!(snapshot(tmp.path()), before, "nothing changed");
}

#[test]
fn force_refuses_a_run_folder_holding_the_users_files() {
    let tmp = common::tempdir();
    let (data, config) = setup(tmp.path());
    let run = tmp.path().join("r");
    run_ok(&mut train(&config, &data, &run));
    // The user puts their data and notes into the run folder.
    std::fs::copy(&data, run.join("d.csv")).unwrap();
    std::fs::write(run.join("notes.txt"), "mine").unwrap();
    let before = snapshot(&run);
    let err = run_fails(train(&config, &run.join("d.csv"), &run).arg("--force"));
    assert!(
        err.contains("files hoi did not write (d.csv, notes.txt)"),
        "{err}"
    );
    assert!(err.contains("choose another --out"), "{err}");
    assert_eq!(snapshot(&run), before);
}

#[test]
fn force_replaces_the_run_but_keeps_data_hoi_generated_there() {
    let tmp = common::tempdir();
    let config = tmp.path().join("c.toml");
    std::fs::write(&config, TINY).unwrap();
    let run = tmp.path().join("r");
    let data = run.join("d.csv");
    let other = run.join("other.csv");
    synth(&data);
    synth(&other);
    run_ok(&mut train(&config, &data, &run));
    let first_split = std::fs::read(run.join("split.json")).unwrap();
    // A report hoi wrote into the run, which the second run will not write.
    run_ok(
        hoi()
            .args(["eval", "--run"])
            .arg(&run)
            .arg("--data")
            .arg(&other),
    );
    assert!(run.join("eval/other/report.json").is_file());
    let data_before = std::fs::read(&data).unwrap();
    run_ok(
        train(&config, &data, &run)
            .args(["--force", "--seed", "9"])
            .arg("--test-data")
            .arg(&other),
    );
    assert_eq!(std::fs::read(&data).unwrap(), data_before, "data kept");
    assert!(other.is_file(), "test data kept");
    assert_ne!(std::fs::read(run.join("split.json")).unwrap(), first_split);
    assert!(run.join("checkpoints/best.safetensors").is_file());
    assert!(!run.join("eval").exists(), "the old run's report is gone");
    let config_text = std::fs::read_to_string(run.join("config.toml")).unwrap();
    assert!(config_text.contains("seed = 9"), "{config_text}");
}

#[test]
fn a_users_config_folder_is_not_taken_for_a_run() {
    let tmp = common::tempdir();
    let mine = tmp.path().join("project");
    std::fs::create_dir(&mine).unwrap();
    let (data, config) = setup(tmp.path());
    // The user's own config.toml and checkpoints/ folder: not a run of hoi's.
    std::fs::copy(&config, mine.join("config.toml")).unwrap();
    std::fs::create_dir(mine.join("checkpoints")).unwrap();
    std::fs::write(mine.join("checkpoints/best.safetensors"), "mine").unwrap();
    let before = snapshot(&mine);
    for extra in [&[][..], &["--force"][..]] {
        let err = run_fails(train(&config, &data, &mine).args(extra));
        assert!(
            err.contains("files hoi did not write (checkpoints/best.safetensors, config.toml)"),
            "{err}"
        );
        assert!(!err.contains("--force"), "must not suggest --force: {err}");
    }
    assert_eq!(snapshot(&mine), before);
}

#[test]
fn commands_that_write_files_never_overwrite_the_users() {
    let tmp = common::tempdir();
    let (data, config) = setup(tmp.path());
    let mine = tmp.path().join("mine.csv");
    std::fs::write(&mine, "the user's data").unwrap();
    // synth and augment over the user's file.
    let err = run_fails(
        hoi()
            .args(["synth", "homecare", "--per-scenario", "2", "--out"])
            .arg(&mine),
    );
    assert!(err.contains("was not written by hoi"), "{err}");
    let err = run_fails(
        hoi()
            .args(["augment", "--input"])
            .arg(&data)
            .arg("--out")
            .arg(&mine),
    );
    assert!(err.contains("was not written by hoi"), "{err}");
    assert_eq!(std::fs::read_to_string(&mine).unwrap(), "the user's data");
    // A file hoi generated is hoi's to replace: running the demo twice works.
    synth(&data);
    // eval and export over a folder holding the user's file of the same name.
    let run = tmp.path().join("run");
    run_ok(&mut train(&config, &data, &run));
    let report_dir = tmp.path().join("report");
    std::fs::create_dir(&report_dir).unwrap();
    std::fs::write(report_dir.join("confusion.csv"), "mine").unwrap();
    let err = run_fails(
        hoi()
            .args(["eval", "--run"])
            .arg(&run)
            .arg("--data")
            .arg(&data)
            .arg("--out")
            .arg(&report_dir),
    );
    assert!(
        err.contains("confusion.csv exists and was not written by hoi"),
        "{err}"
    );
    assert_eq!(
        std::fs::read_to_string(report_dir.join("confusion.csv")).unwrap(),
        "mine"
    );
    let export = tmp.path().join("export");
    std::fs::create_dir(&export).unwrap();
    std::fs::write(export.join("model.safetensors"), "mine").unwrap();
    let err = run_fails(
        hoi()
            .args(["export", "--run"])
            .arg(&run)
            .arg("--out")
            .arg(&export),
    );
    assert!(
        err.contains("model.safetensors exists and was not written by hoi"),
        "{err}"
    );
    assert_eq!(
        std::fs::read_to_string(export.join("model.safetensors")).unwrap(),
        "mine"
    );
}
