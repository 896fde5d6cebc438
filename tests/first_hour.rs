//! The rough edges of a new user's first hour (issue 18): each one a clear
//! message naming what was wrong and what to do, through the real binary.

#[path = "../src/testutil.rs"]
mod common;
mod support;

use std::path::Path;

use support::{hoi, run_fails, run_ok, stdout, synth_homecare};

const HEADER: &str = "sample,label,object,x,y,z\n";

/// `hoi train` on `text` written as `name`: the error, and no run directory.
fn train_error(name: &str, text: &str) -> String {
    let dir = common::tempdir();
    let data = dir.path().join(name);
    std::fs::write(&data, text).unwrap();
    let run = dir.path().join("run");
    let err = run_fails(
        hoi()
            .args(["train", "--quiet", "--data"])
            .arg(&data)
            .arg("--out")
            .arg(&run),
    );
    assert!(!run.exists(), "a run directory was written: {err}");
    err
}

#[test]
fn a_column_named_twice_is_refused() {
    let err = train_error("d.csv", "sample,label,object,x,y,z,x\ns,a,face,0,0,1,5\n");
    assert!(
        err.contains("d.csv:1:7:")
            && err.contains("column `x` appears twice in the header (columns 4 and 7)"),
        "{err}"
    );
}

#[test]
fn a_row_with_too_few_or_too_many_fields_says_how_many() {
    let err = train_error("d.csv", &format!("{HEADER}s,a,face,0,0,1\ns,a,cup,0,0\n"));
    assert!(
        err.contains("d.csv:3:") && err.contains("the row has 5 fields and the header 6"),
        "{err}"
    );
    let err = train_error("d.csv", &format!("{HEADER}s,a,face,0,0,1,7\n"));
    assert!(
        err.contains("the row has 7 fields and the header 6"),
        "{err}"
    );
}

#[test]
fn another_separator_is_named() {
    for (text, name) in [
        (
            "sample;label;object;x;y;z\ns;a;face;0;0;1\n",
            "`;`-separated",
        ),
        (
            "sample\tlabel\tobject\tx\ty\tz\ns\ta\tface\t0\t0\t1\n",
            "tab-separated",
        ),
    ] {
        let err = train_error("d.csv", text);
        assert!(
            err.contains(name) && err.contains("hoi reads comma-separated files"),
            "{err}"
        );
    }
}

#[test]
fn synth_refuses_empty_and_repeated_requests_and_reports_what_it_wrote() {
    let dir = common::tempdir();
    let out = dir.path().join("d.csv");
    let err = run_fails(
        hoi()
            .args(["synth", "homecare", "--per-scenario", "0", "--out"])
            .arg(&out),
    );
    assert!(err.contains("--per-scenario 0"), "{err}");
    let err = run_fails(
        hoi()
            .args([
                "synth",
                "homecare",
                "--activities",
                "eating,eating",
                "--out",
            ])
            .arg(&out),
    );
    assert!(err.contains("\"eating\" twice"), "{err}");
    assert!(!out.exists());
    // One sequence holds one goal: the message lists that one, in the singular.
    let o = run_ok(
        hoi()
            .args([
                "synth",
                "factory",
                "--sequences",
                "1",
                "--robots",
                "1",
                "--out",
            ])
            .arg(&out),
    );
    let err = String::from_utf8_lossy(&o.stderr);
    let data = std::fs::read_to_string(&out).unwrap();
    let label = data
        .lines()
        .nth(1)
        .unwrap()
        .split(',')
        .nth(1)
        .unwrap()
        .to_string();
    assert!(
        err.contains("wrote 1 sequence seen by 1 robot (")
            && err.contains(&format!("goals {label}) ")),
        "{err}"
    );
}

fn tiny_run(dir: &Path, per_scenario: usize, test_fraction: f64) -> std::process::Output {
    let data = dir.join("d.csv");
    run_ok(
        hoi()
            .args([
                "synth",
                "homecare",
                "--per-scenario",
                &per_scenario.to_string(),
                "--out",
            ])
            .arg(&data),
    );
    let config = dir.join("c.toml");
    std::fs::write(
        &config,
        format!("[data]\ntest_fraction = {test_fraction}\nval_fraction = 0.0\n[ecc]\nembedding_dim = 4\nwidths = [4]\nfc = [4]\n[train]\nepochs = 1\n"),
    )
    .unwrap();
    run_ok(
        hoi()
            .args(["train", "--config"])
            .arg(&config)
            .arg("--data")
            .arg(&data)
            .arg("--out")
            .arg(dir.join("run")),
    )
}

#[test]
fn too_small_for_a_test_split_blames_the_data_not_the_setting() {
    let dir = common::tempdir();
    // 6 samples at 0.05 round to no test sample.
    let o = tiny_run(dir.path(), 1, 0.05);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains(
            "data.test_fraction = 0.05 of 6 samples rounds to none: the data is too small"
        ),
        "{err}"
    );
}

#[test]
fn the_test_report_is_on_stdout_and_progress_on_stderr() {
    let dir = common::tempdir();
    let o = tiny_run(dir.path(), 10, 0.5);
    let out = stdout(&o);
    assert!(
        out.contains("test report (best checkpoint, epoch 1)"),
        "{out}"
    );
    assert!(out.contains("run directory:"), "{out}");
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("hoi train:"),
        "the summary stays on stderr: {err}"
    );
    assert!(!err.contains("test report"), "{err}");
}

#[test]
fn checkpoint_and_run_mistakes_say_what_to_do() {
    let dir = common::tempdir();
    tiny_run(dir.path(), 4, 0.5);
    let run = dir.path().join("run");
    let data = dir.path().join("d.csv");
    let infer = |run: &Path, which: &str| {
        let mut c = hoi();
        c.args(["infer", "--run"])
            .arg(run)
            .arg("--input")
            .arg(&data)
            .args(["--checkpoint", which]);
        c
    };
    let err = run_fails(&mut infer(&run, "runs/ecc/last"));
    assert!(
        err.contains("--checkpoint runs/ecc/last: expected best, last, or a checkpoint file"),
        "{err}"
    );
    let err = run_fails(&mut infer(&dir.path().join("nope"), "best"));
    assert!(err.contains("nope: no such folder"), "{err}");
    let empty = dir.path().join("empty");
    std::fs::create_dir(&empty).unwrap();
    let err = run_fails(&mut infer(&empty, "best"));
    assert!(err.contains("not a run directory"), "{err}");
    // A checkpoint file by path answers like `best` does.
    let best = run.join("checkpoints/best.safetensors");
    let by_name = run_ok(&mut infer(&run, "best"));
    let by_path = run_ok(&mut infer(&run, best.to_str().unwrap()));
    assert_eq!(stdout(&by_name), stdout(&by_path));
    // Without `best`, the message points at `last`.
    std::fs::remove_file(&best).unwrap();
    let err = run_fails(&mut infer(&run, "best"));
    assert!(err.contains("try --checkpoint last"), "{err}");
}

#[test]
fn explain_checks_its_image_options_before_any_output() {
    let dir = common::tempdir();
    tiny_run(dir.path(), 4, 0.5);
    let base = |extra: &[&str]| {
        let mut c = hoi();
        c.args(["explain", "--run"])
            .arg(dir.path().join("run"))
            .arg("--input")
            .arg(dir.path().join("d.csv"))
            .args(extra);
        c
    };
    let o = base(&["--image", "s99999"]).output().unwrap();
    assert_eq!(o.status.code(), Some(1));
    assert!(o.stdout.is_empty(), "nothing printed before the error");
    assert!(
        String::from_utf8_lossy(&o.stderr).contains("--image \"s99999\": no graph of that sample")
    );
    let o = base(&["--image-out", "x.svg"]).output().unwrap();
    assert_eq!(o.status.code(), Some(2), "a usage error");
    assert!(String::from_utf8_lossy(&o.stderr).contains("--image <SAMPLE>"));
    // An image path holding a file hoi did not write: refused before the
    // explanations are printed, and the file kept.
    let theirs = dir.path().join("theirs.svg");
    std::fs::write(&theirs, "mine").unwrap();
    let o = base(&["--image", "s00000", "--image-out", theirs.to_str().unwrap()])
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(1));
    assert!(o.stdout.is_empty(), "nothing printed before the error");
    assert!(
        String::from_utf8_lossy(&o.stderr).contains("was not written by hoi"),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    assert_eq!(std::fs::read_to_string(&theirs).unwrap(), "mine");
}

#[test]
fn resume_works_from_any_folder_and_says_what_it_does() {
    let dir = common::tempdir();
    let work = dir.path().join("work");
    std::fs::create_dir(&work).unwrap();
    run_ok(
        hoi()
            .args([
                "synth",
                "homecare",
                "--per-scenario",
                "4",
                "--out",
                "small.csv",
            ])
            .current_dir(&work),
    );
    std::fs::write(
        work.join("c.toml"),
        "[ecc]\nembedding_dim = 4\nwidths = [4]\nfc = [4]\n[train]\nepochs = 1\n",
    )
    .unwrap();
    run_ok(
        hoi()
            .args([
                "train",
                "--quiet",
                "--config",
                "c.toml",
                "--data",
                "small.csv",
                "--out",
                "run",
            ])
            .current_dir(&work),
    );
    let run = work.join("run");
    let config = std::fs::read_to_string(run.join("config.toml")).unwrap();
    let stored = work.join("small.csv");
    assert!(
        config.contains(&format!("{:?}", stored.to_str().unwrap())),
        "{config}"
    );
    // A finished run: a note, not a silent reprint.
    let o = run_ok(
        hoi()
            .arg("train")
            .arg("--resume")
            .arg(&run)
            .current_dir(dir.path()),
    );
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("already finished its 1 epochs: nothing to train"),
        "{err}"
    );
    // From another folder, one more epoch.
    run_ok(
        hoi()
            .args(["train", "--quiet", "--epochs", "2", "--resume"])
            .arg(&run)
            .current_dir(dir.path()),
    );
    let metrics = std::fs::read_to_string(run.join("metrics.csv")).unwrap();
    assert_eq!(metrics.lines().count(), 3, "{metrics}");
    // Without `last`, a note says the run starts over.
    std::fs::remove_file(run.join("checkpoints/last.safetensors")).unwrap();
    let o = run_ok(
        hoi()
            .arg("train")
            .arg("--resume")
            .arg(&run)
            .current_dir(dir.path()),
    );
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("has no `last` checkpoint"), "{err}");
}

/// Robot options are checked as they are parsed: one line naming the option
/// and the expected form, never zenoh's parser error or a panic.
#[cfg(feature = "robot")]
#[test]
fn robot_options_name_the_expected_form() {
    let robot = |extra: &[&str]| {
        let out = hoi()
            .args(["robot", "--run", "nope", "--robot", "r0", "--input", "-"])
            .args(extra)
            .output()
            .unwrap();
        assert_eq!(out.status.code(), Some(2), "a usage error: {extra:?}");
        String::from_utf8_lossy(&out.stderr).into_owned()
    };
    let err = robot(&["--listen", "127.0.0.1:7447"]);
    assert!(
        err.contains("--listen <ENDPOINT>") && err.contains("such as tcp/127.0.0.1:7447"),
        "{err}"
    );
    assert!(!err.contains("Json5") && !err.contains(".cargo"), "{err}");
    let err = robot(&["--connect", "tcpx/127.0.0.1:7447"]);
    assert!(err.contains("unknown protocol \"tcpx\""), "{err}");
    let err = robot(&["--mode", "bogus"]);
    assert!(
        err.contains("[possible values: peer, client, router]"),
        "{err}"
    );
    for fps in ["1e-300", "-1", "inf"] {
        let err = robot(&[&format!("--fps={fps}")]);
        assert!(err.contains("or 0.01 to 1000 frames per second"), "{err}");
    }
}

#[test]
fn bench_checks_its_inputs_before_measuring() {
    let dir = common::tempdir();
    // Counts are checked by the argument parser: a usage error (status 2)
    // that names the flag and the range, before any work.
    for flag in ["--epochs", "--batch", "--calls", "--train", "--sequences"] {
        let o = hoi().args(["bench", flag, "0"]).output().unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{err}");
        assert!(
            err.contains(&format!("invalid value '0' for '{flag} <"))
                && err.contains("expected a whole number of at least 1"),
            "{err}"
        );
    }
    let mut cases = vec![&["train", "--epochs", "0"][..], &["cv", "--folds", "1"]];
    if cfg!(feature = "robot") {
        cases.push(&[
            "robot",
            "--run",
            "r",
            "--robot",
            "r0",
            "--input",
            "-",
            "--timeout-ms",
            "0",
        ]);
    }
    for args in cases {
        let o = hoi().args(args).output().unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {err}");
        assert!(err.contains("expected a whole number of at least"), "{err}");
    }
    let o = hoi()
        .args(["bench", "--compare"])
        .arg(dir.path().join("nope.json"))
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(1));
    assert!(o.stdout.is_empty(), "no measurement before the error");
    assert!(String::from_utf8_lossy(&o.stderr).contains("nope.json"));
    let one = dir.path().join("one.csv");
    std::fs::write(&one, format!("{HEADER}s,a,face,0,0,1\ns,a,cup,0,1,1\n")).unwrap();
    let err = run_fails(hoi().args(["bench", "--data"]).arg(&one));
    assert!(
        err.contains("1 graph(s): the benchmark needs at least 2"),
        "{err}"
    );
}

#[test]
fn augment_warns_when_the_anchor_is_absent() {
    let dir = common::tempdir();
    let data = dir.path().join("f.csv");
    let text = format!("{HEADER}s,goal,person,0,0,1\ns,goal,crate,1,0,1\n");
    std::fs::write(&data, text).unwrap();
    let o = run_ok(
        hoi()
            .args(["augment", "--input"])
            .arg(&data)
            .arg("--out")
            .arg(dir.path().join("aug.csv")),
    );
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("is the anchor \"face\"") && err.contains("data.anchor = \"person\""),
        "{err}"
    );
}

#[test]
fn ablate_says_when_its_training_data_is_too_small_for_every_goal() {
    let dir = common::tempdir();
    let config = std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("configs/ablate.toml");
    let err = run_fails(
        hoi()
            .args(["ablate", "--quiet", "--config"])
            .arg(&config)
            .args(["--sequences", "2", "--test-sequences", "8", "--out"])
            .arg(dir.path().join("ablate")),
    );
    assert!(
        err.contains("--sequences 2: the generated training sequences never walk to"),
        "{err}"
    );
}

#[test]
fn jsonl_keys_come_in_the_documented_order() {
    let dir = common::tempdir();
    tiny_run(dir.path(), 4, 0.5);
    let o = run_ok(
        hoi()
            .args(["infer", "--format", "jsonl", "--run"])
            .arg(dir.path().join("run"))
            .arg("--input")
            .arg(dir.path().join("d.csv")),
    );
    let first = stdout(&o).lines().next().unwrap().to_string();
    assert!(first.starts_with("{\"sample\":\"s0"), "{first}");
    let label = first.find("\"label\"").unwrap();
    let probs = first.find("\"probabilities\"").unwrap();
    assert!(label < probs, "{first}");
    let v: serde_json::Value = serde_json::from_str(&first).unwrap();
    assert_eq!(v["probabilities"].as_object().unwrap().len(), 3);
}

/// Homecare rows with objects the homecare runs never saw: a person twice
/// and a crate.
const UNSEEN: &str = "sample,object,x,y,z\n\
                      u1,face,0,0,1\nu1,person,0.2,0,1\nu1,book,0,0.3,0.9\n\
                      u2,face,0,0,1\nu2,person,0.1,0.1,1\nu2,crate,0.3,0,1\n";

#[test]
fn unknown_objects_are_counted_when_mapped_and_the_hint_names_a_training_setting() {
    let dir = common::tempdir();
    tiny_run(dir.path(), 4, 0.5);
    let input = dir.path().join("unseen.csv");
    std::fs::write(&input, UNSEEN).unwrap();
    let infer = |run: &str| {
        let mut c = hoi();
        c.args(["infer", "--run"])
            .arg(dir.path().join(run))
            .arg("--input")
            .arg(&input);
        c
    };
    let err = run_fails(&mut infer("run"));
    assert!(
        err.contains("unknown object class \"person\"")
            && err.contains("train with data.unknown_object set: it is a training setting"),
        "{err}"
    );
    // A run trained with the mapping says what it mapped, by name and count.
    let config = dir.path().join("mapped.toml");
    std::fs::write(
        &config,
        "[data]\nunknown_object = \"book\"\nval_fraction = 0.0\n[ecc]\nembedding_dim = 4\nwidths = [4]\nfc = [4]\n[train]\nepochs = 1\n",
    )
    .unwrap();
    run_ok(
        hoi()
            .args(["train", "--quiet", "--config"])
            .arg(&config)
            .arg("--data")
            .arg(dir.path().join("d.csv"))
            .arg("--out")
            .arg(dir.path().join("mapped")),
    );
    let o = run_ok(&mut infer("mapped"));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains(
            "note: data.unknown_object = \"book\": 3 nodes of objects the model never saw were read as book: crate ×1, person ×2"
        ),
        "{err}"
    );
    assert_eq!(stdout(&o).lines().count(), 3, "a header and two answers");
}

#[test]
fn an_ecc_run_fed_sequence_data_says_what_it_expects_before_any_output() {
    let dir = common::tempdir();
    tiny_run(dir.path(), 4, 0.5);
    let factory = dir.path().join("factory.csv");
    run_ok(
        hoi()
            .args([
                "synth",
                "factory",
                "--sequences",
                "2",
                "--seed",
                "3",
                "--out",
            ])
            .arg(&factory),
    );
    let expected = "this run is an ecc model: it answers single scene graphs of";
    let out = hoi()
        .args(["infer", "--run"])
        .arg(dir.path().join("run"))
        .arg("--input")
        .arg(&factory)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(err.contains(expected), "{err}");
    assert!(
        out.stdout.is_empty(),
        "{}",
        String::from_utf8_lossy(&out.stdout)
    );
    // Streamed on stdin: the same line, and not even a header on stdout.
    let mut child = hoi()
        .args(["infer", "--input", "-", "--run"])
        .arg(dir.path().join("run"))
        .stdin(std::process::Stdio::piped())
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let text = std::fs::read(&factory).unwrap();
    let mut stdin = child.stdin.take().unwrap();
    // The child may stop reading at the error: a broken pipe here is fine.
    let _ = std::io::Write::write_all(&mut stdin, &text);
    drop(stdin);
    let out = child.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(err.contains(expected), "{err}");
    assert!(
        out.stdout.is_empty(),
        "{}",
        String::from_utf8_lossy(&out.stdout)
    );
}

#[test]
fn teaching_a_run_unrelated_data_warns() {
    let dir = common::tempdir();
    tiny_run(dir.path(), 4, 0.5);
    // A warehouse task: nothing in common with homecare scenes.
    let other = dir.path().join("warehouse.csv");
    let mut text = String::from("sample,label,object,x,y,z\n");
    for i in 0..12 {
        let label = if i % 2 == 0 { "picking" } else { "packing" };
        text.push_str(&format!(
            "w{i},{label},person,0,0,1\nw{i},{label},crate,0.{i},0,1\n"
        ));
    }
    std::fs::write(&other, text).unwrap();
    let o = run_ok(
        hoi()
            .args(["train", "--quiet", "--epochs", "1", "--from"])
            .arg(dir.path().join("run"))
            .arg("--data")
            .arg(&other)
            .arg("--out")
            .arg(dir.path().join("taught")),
    );
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains(
            "warning: --from: the new data shares no object class and no label with the run"
        ),
        "{err}"
    );
    // Data of the same setting: no warning.
    let more = dir.path().join("more.csv");
    synth_homecare(&more, 3, 9);
    let o = run_ok(
        hoi()
            .args(["train", "--quiet", "--epochs", "1", "--from"])
            .arg(dir.path().join("run"))
            .arg("--data")
            .arg(&more)
            .arg("--out")
            .arg(dir.path().join("taught2")),
    );
    assert!(!String::from_utf8_lossy(&o.stderr).contains("warning"));
}

#[test]
fn eval_on_the_runs_own_training_file_warns_and_counts() {
    let dir = common::tempdir();
    tiny_run(dir.path(), 10, 0.5);
    let run = dir.path().join("run");
    let o = run_ok(
        hoi()
            .args(["eval", "--run"])
            .arg(&run)
            .arg("--data")
            .arg(dir.path().join("d.csv")),
    );
    let err = String::from_utf8_lossy(&o.stderr);
    let split: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(run.join("split.json")).unwrap()).unwrap();
    let n = |k: &str| split[k].as_array().unwrap().len();
    assert!(
        err.contains(&format!(
            "is this run's training data: {} of its {} samples were trained on ({}) or used to choose the checkpoint ({}); only {} are the run's test split",
            n("train") + n("val"),
            n("train") + n("val") + n("test"),
            n("train"),
            n("val"),
            n("test")
        )),
        "{err}"
    );
    // Other data: no warning.
    let other = dir.path().join("other.csv");
    synth_homecare(&other, 3, 9);
    let o = run_ok(
        hoi()
            .args(["eval", "--run"])
            .arg(&run)
            .arg("--data")
            .arg(&other),
    );
    assert!(!String::from_utf8_lossy(&o.stderr).contains("warning"));
}

#[test]
fn wide_folder_errors_name_the_pattern_file_or_state_csv() {
    let dir = common::tempdir();
    tiny_run(dir.path(), 4, 0.5);
    let wide = dir.path().join("wide");
    std::fs::create_dir(&wide).unwrap();
    // Seed ids: 0 face, 5 book, 2 laptop.
    std::fs::write(
        wide.join("pattern0.csv"),
        "1.0,0.0,0,0,1,5.0,0,0.3,0.9\n2.0,0.0,0,0,1,5.0,0,0.3,0.9\n",
    )
    .unwrap();
    std::fs::write(wide.join("pattern1.csv"), "1.0,0.0,0,0,1,2.0,0.2,0.3,0.9\n").unwrap();
    std::fs::write(wide.join("state.csv"), "state\nreading\ndancing\n").unwrap();
    let err = run_fails(
        hoi()
            .args(["eval", "--run"])
            .arg(dir.path().join("run"))
            .arg("--data")
            .arg(&wide),
    );
    assert!(
        err.contains(&format!("{}:", wide.join("state.csv").display()))
            && err.contains("unknown label \"dancing\" (sample \"pattern1:1\")"),
        "{err}"
    );
    // An object the run does not know: the pattern file and its line.
    std::fs::write(wide.join("state.csv"), "state\nreading\nworking\n").unwrap();
    std::fs::write(wide.join("pattern1.csv"), "1.0,0.0,0,0,1,9.0,0.2,0.3,0.9\n").unwrap();
    let err = run_fails(
        hoi()
            .args(["eval", "--run"])
            .arg(dir.path().join("run"))
            .arg("--data")
            .arg(&wide),
    );
    assert!(
        err.contains(&format!("{}:1:", wide.join("pattern1.csv").display()))
            && err.contains("unknown object class \"pizza\""),
        "{err}"
    );
}

/// `hoi augment` never writes a file `hoi train` could not load: the rows are
/// counted before the variants are built.
#[test]
fn augment_refuses_an_output_beyond_data_max_rows() {
    let dir = common::tempdir();
    let data = dir.path().join("d.csv");
    run_ok(
        hoi()
            .args(["synth", "homecare", "--per-scenario", "5", "--out"])
            .arg(&data),
    );
    let config = dir.path().join("c.toml");
    std::fs::write(&config, "[data]\nmax_rows = 200\n").unwrap();
    let out = dir.path().join("aug.csv");
    let err = run_fails(
        hoi()
            .args(["augment", "--config"])
            .arg(&config)
            .arg("--input")
            .arg(&data)
            .arg("--out")
            .arg(&out),
    );
    assert!(
        err.contains("the augmented file would hold more than 200 rows (data.max_rows)"),
        "{err}"
    );
    assert!(!out.exists());
}

// The second round of a new user's first hour (issue 34): what gave wrong
// figures or stopped work, each through the real binary.

const CV_CONFIG: &str = "[data]\nval_fraction = 0.1\n\
                         [ecc]\nembedding_dim = 4\nwidths = [4]\nfc = [4]\n[train]\nepochs = 1\n";

fn cv(config: &Path, data: &Path, out: &Path, extra: &[&str]) -> std::process::Command {
    let mut c = hoi();
    c.args(["cv", "--quiet", "--folds", "3", "--config"])
        .arg(config)
        .arg("--data")
        .arg(data)
        .arg("--out")
        .arg(out)
        .args(extra);
    c
}

fn split_of(run: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(run.join("split.json")).unwrap()).unwrap()
}

/// Items 1, 3 and 4: `hoi cv` keeps earlier results unless told, trains
/// each fold on the other K − 1 folds, and refuses more folds than units.
#[test]
fn cv_keeps_its_results_trains_on_the_other_folds_and_refuses_empty_folds() {
    let dir = common::tempdir();
    let data = dir.path().join("d.csv");
    synth_homecare(&data, 10, 1);
    let config = dir.path().join("c.toml");
    std::fs::write(&config, CV_CONFIG).unwrap();
    let out = dir.path().join("cv");
    let first = stdout(&run_ok(&mut cv(&config, &data, &out, &[])));
    assert!(
        first.contains("trained on the other 2, 10 % of them held out for validation"),
        "{first}"
    );
    // Each fold trains on what its test fold leaves, less a tenth for validation.
    for k in 1..=3 {
        let split = split_of(&out.join(format!("fold-{k}")));
        let n = |part: &str| split[part].as_array().unwrap().len();
        assert_eq!(n("train") + n("val") + n("test"), 60, "fold {k}: {split}");
        assert_eq!(n("test"), 20, "fold {k}");
        assert_eq!(n("val"), 4, "round(0.1 × 40): fold {k}");
    }
    let md = std::fs::read(out.join("cv.md")).unwrap();
    let best = std::fs::read(out.join("fold-2/checkpoints/best.safetensors")).unwrap();
    // Run again: refused, and nothing rewritten.
    let err = run_fails(&mut cv(&config, &data, &out, &[]));
    assert!(
        err.contains("already holds a cross-validation (fold-1, fold-2, fold-3, cv.csv, cv.md)")
            && err.contains("--resume")
            && err.contains("--force"),
        "{err}"
    );
    assert_eq!(std::fs::read(out.join("cv.md")).unwrap(), md);
    // --resume keeps the finished folds: the same table, the same weights.
    let resumed = stdout(&run_ok(&mut cv(&config, &data, &out, &["--resume"])));
    assert_eq!(resumed, first);
    assert_eq!(
        std::fs::read(out.join("fold-2/checkpoints/best.safetensors")).unwrap(),
        best
    );
    // --resume with other settings is refused, naming the fold.
    let err = run_fails(&mut cv(
        &config,
        &data,
        &out,
        &["--resume", "--set", "train.learning_rate=0.5"],
    ));
    assert!(err.contains("fold-1 was run with another config"), "{err}");
    // --force replaces it; the same seed gives the same table.
    let forced = stdout(&run_ok(&mut cv(&config, &data, &out, &["--force"])));
    assert_eq!(forced, first);
    // More folds than scenes: refused before any fold is written.
    let many = dir.path().join("many");
    let err = run_fails(
        hoi()
            .args(["cv", "--folds", "100000", "--config"])
            .arg(&config)
            .arg("--data")
            .arg(&data)
            .arg("--out")
            .arg(&many),
    );
    assert!(
        err.contains("data.folds = 100000: the data has only 60 scenes")
            && err.contains("choose at most 60 folds"),
        "{err}"
    );
    assert!(!many.exists());
}

/// Item 2: the leak warning follows the samples, not the path.
#[test]
fn eval_warns_on_a_copy_of_the_training_data_wherever_it_lives() {
    let dir = common::tempdir();
    tiny_run(dir.path(), 10, 0.5);
    let run = dir.path().join("run");
    let split = split_of(&run);
    let n = |k: &str| split[k].as_array().unwrap().len();
    let elsewhere = dir.path().join("elsewhere");
    std::fs::create_dir_all(&elsewhere).unwrap();
    let copy = elsewhere.join("copy.csv");
    std::fs::copy(dir.path().join("d.csv"), &copy).unwrap();
    let eval_err = |data: &Path| {
        let o = run_ok(
            hoi()
                .args(["eval", "--run"])
                .arg(&run)
                .arg("--data")
                .arg(data),
        );
        String::from_utf8_lossy(&o.stderr).into_owned()
    };
    let err = eval_err(&copy);
    assert!(
        err.contains(&format!(
            "is a copy of this run's training data (matched by sample id and content): {} of its {} samples were trained on ({}) or used to choose the checkpoint (0); only {} are the run's test split",
            n("train"),
            n("train") + n("test"),
            n("train"),
            n("test")
        )),
        "{err}"
    );
    // Three trained samples among new ones: counted as such.
    let text = std::fs::read_to_string(&copy).unwrap();
    let trained: Vec<&str> = split["train"]
        .as_array()
        .unwrap()
        .iter()
        .take(3)
        .map(|v| v.as_str().unwrap())
        .collect();
    let fresh = dir.path().join("fresh.csv");
    synth_homecare(&fresh, 2, 77);
    let mut mixed = std::fs::read_to_string(&fresh)
        .unwrap()
        .replace("\ns", "\nnew-s");
    for line in text.lines().skip(1) {
        if trained.contains(&line.split(',').next().unwrap()) {
            mixed.push_str(line);
            mixed.push('\n');
        }
    }
    let mixed_file = elsewhere.join("mixed.csv");
    std::fs::write(&mixed_file, mixed).unwrap();
    let err = eval_err(&mixed_file);
    assert!(
        err.contains("holds samples this run saw in training (matched by sample id and content): 3 of its 15 samples were trained on (3)"),
        "{err}"
    );
    // The same sample ids with other content (another seed): no warning.
    let other = elsewhere.join("other.csv");
    synth_homecare(&other, 10, 99);
    assert!(!eval_err(&other).contains("warning"));
}

const STREAM_ROWS: &str = "sample,object,x,y,z\n\
    good-1,face,0,-0.2,1.2\ngood-1,book,0,0.1,0.9\n\
    only-face,face,0,-0.2,1.2\n\
    unicorn,face,0,-0.2,1.2\nunicorn,unicorn,0,0.1,0.9\n\
    far,face,0,-0.2,1.2\nfar,book,3e38,0.1,0.9\n\
    good-2,face,0,-0.2,1.2\ngood-2,laptop,0.1,0.1,0.8\n";

/// Items 5 and 7: a live stream answers past graphs the model cannot read
/// (one node, an unknown object, a position far outside any room), says
/// why for each and counts them; a file with the same rows is refused.
#[test]
fn a_stream_serves_past_graphs_it_cannot_read_and_a_file_is_refused() {
    let dir = common::tempdir();
    tiny_run(dir.path(), 4, 0.5);
    let run = dir.path().join("run");
    let mut child = hoi()
        .args(["infer", "--format", "jsonl", "--input", "-", "--run"])
        .arg(&run)
        .stdin(std::process::Stdio::piped())
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    std::io::Write::write_all(&mut child.stdin.take().unwrap(), STREAM_ROWS.as_bytes()).unwrap();
    let out = child.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(0), "{err}");
    let answered: Vec<String> = String::from_utf8_lossy(&out.stdout)
        .lines()
        .map(|l| serde_json::from_str::<serde_json::Value>(l).unwrap()["sample"].to_string())
        .collect();
    assert_eq!(answered, ["\"good-1\"", "\"good-2\""], "{err}");
    for why in [
        "<stdin>:4: graph (sample \"only-face\") has 1 node(s)",
        "<stdin>:6:",
        "unknown object class \"unicorn\"",
        "<stdin>:8: x of \"book\" (sample \"far\") is 3e38 m, beyond data.max_position = 1000 m",
    ] {
        assert!(err.contains(why), "{why}: {err}");
    }
    assert!(err.contains("answered 2 graphs, skipped 3"), "{err}");
    // The same rows as a file: the first bad graph is an error, nothing printed.
    let file = dir.path().join("rows.csv");
    std::fs::write(&file, STREAM_ROWS).unwrap();
    let o = hoi()
        .args(["infer", "--run"])
        .arg(&run)
        .arg("--input")
        .arg(&file)
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(1));
    assert!(o.stdout.is_empty());
    // Training data with such a position is refused at its row; the bound is a setting.
    let far = dir.path().join("far.csv");
    std::fs::write(
        &far,
        format!("{HEADER}a,eating,face,0,0,1\na,eating,cup,1e20,0,1\nb,reading,face,0,0,1\nb,reading,book,0,0,1\n"),
    )
    .unwrap();
    let err = train_error("far.csv", &std::fs::read_to_string(&far).unwrap());
    assert!(
        err.contains("far.csv:3:") && err.contains("x of \"cup\" (sample \"a\") is 1e20 m"),
        "{err}"
    );
    let config = dir.path().join("wide-room.toml");
    std::fs::write(&config, "[data]\nmax_position = 1e21\ntest_fraction = 0.0\nval_fraction = 0.0\n[train]\nepochs = 1\n").unwrap();
    run_ok(
        hoi()
            .args(["train", "--quiet", "--config"])
            .arg(&config)
            .arg("--data")
            .arg(&far)
            .arg("--out")
            .arg(dir.path().join("wide-room")),
    );
}

/// Item 6: where the probability saturates, explanations still tell the
/// objects apart, on the log-odds: here each object's removal drops p from
/// 0.946 to about 0 (every effect +0.946 in p), while their log-odds effects
/// differ by tens.
#[test]
fn explain_measures_effects_on_log_odds_where_p_saturates() {
    let dir = common::tempdir();
    tiny_run(dir.path(), 10, 0.5);
    // Objects hundreds of metres apart: the logits grow with the positions.
    let input = dir.path().join("far.csv");
    std::fs::write(
        &input,
        format!("{HEADER}s,eating,face,0,0,1\ns,eating,book,400,-300,500\ns,eating,laptop,-500,300,-400\n"),
    )
    .unwrap();
    let o = run_ok(
        hoi()
            .args(["explain", "--json", "--run"])
            .arg(dir.path().join("run"))
            .arg("--input")
            .arg(&input),
    );
    let e: serde_json::Value = serde_json::from_str(stdout(&o).lines().next().unwrap()).unwrap();
    // Item 17: data without frame / robot columns has none to print.
    assert!(e.get("frame").is_none() && e.get("robot").is_none(), "{e}");
    let p = e["probability"].as_f64().unwrap();
    let effects = e["effects"].as_array().unwrap();
    let in_p: Vec<f64> = effects
        .iter()
        .map(|f| f["effect"].as_f64().unwrap())
        .collect();
    let odds: Vec<f64> = effects
        .iter()
        .map(|f| f["log_odds"].as_f64().unwrap())
        .collect();
    assert!(
        in_p.iter().all(|d| (d - p).abs() < 1e-3),
        "saturated in p: {in_p:?} of {p}"
    );
    assert!(
        odds[0] - odds[odds.len() - 1] > 5.0,
        "log-odds apart: {odds:?}"
    );
    assert!(odds.windows(2).all(|w| w[0] >= w[1]), "sorted: {odds:?}");
    let text = stdout(&run_ok(
        hoi()
            .args(["explain", "--run"])
            .arg(dir.path().join("run"))
            .arg("--input")
            .arg(&input),
    ));
    assert!(
        text.contains(" log-odds ") && !text.contains("-0.00"),
        "{text}"
    );
}

/// Items 13, 15, 16 and 19: `--epochs` on resume is a total; both spellings
/// of a reliability; help for every flag a newcomer types; what `hoi eval
/// --html` wrote, in the singular for one graph.
#[test]
fn resume_totals_flag_spellings_help_and_eval_files_read_right() {
    let dir = common::tempdir();
    let data = dir.path().join("d.csv");
    synth_homecare(&data, 4, 1);
    let config = dir.path().join("c.toml");
    std::fs::write(
        &config,
        "[data]\ntest_fraction = 0.5\nval_fraction = 0.0\n[ecc]\nembedding_dim = 4\nwidths = [4]\nfc = [4]\n[train]\nepochs = 3\n",
    )
    .unwrap();
    let run = dir.path().join("run");
    run_ok(
        hoi()
            .args(["train", "--quiet", "--config"])
            .arg(&config)
            .arg("--data")
            .arg(&data)
            .arg("--out")
            .arg(&run),
    );
    let o = run_ok(hoi().args(["train", "--epochs", "2", "--resume"]).arg(&run));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("--epochs 2 is the run's total, and")
            && err.contains(
                "has done 3 epochs: nothing to train (pass --epochs above 3 to train on)"
            ),
        "{err}"
    );
    // `best_effort` on the command line as in a config: parsed, so the
    // error is about the run, not the flag.
    #[cfg(feature = "ros2")]
    {
        let err = run_fails(hoi().args(["ros2", "--run", "nope", "--reliability", "best_effort"]));
        assert!(err.contains("nope: no such folder"), "{err}");
    }
    let help = stdout(&run_ok(hoi().args(["train", "--help"])));
    assert!(
        help.contains("Epochs in all (train.epochs)") && help.contains("The seed of the split"),
        "{help}"
    );
    let help = stdout(&run_ok(hoi().args(["config", "show", "--help"])));
    assert!(help.contains("Config file (TOML)"), "{help}");
    // One graph, with --html: every file named, and "1 graph".
    let one = dir.path().join("one.csv");
    let text = std::fs::read_to_string(&data).unwrap();
    let first = text
        .lines()
        .nth(1)
        .unwrap()
        .split(',')
        .next()
        .unwrap()
        .to_string();
    let rows: Vec<&str> = text
        .lines()
        .filter(|l| l.starts_with("sample,") || l.split(',').next() == Some(first.as_str()))
        .collect();
    std::fs::write(&one, rows.join("\n") + "\n").unwrap();
    let o = run_ok(
        hoi()
            .args(["eval", "--html", "--run"])
            .arg(&run)
            .arg("--data")
            .arg(&one),
    );
    let (out, err) = (stdout(&o), String::from_utf8_lossy(&o.stderr).into_owned());
    assert!(out.contains(" on 1 graph\n"), "{out}");
    assert!(
        err.contains(
            "confusion.csv, report.json, confusion.svg, coverage.csv, coverage.svg, report.html"
        ),
        "{err}"
    );
}
