//! Kill safety and determinism of `hoi train`, on the CPU backend.

#[path = "../src/testutil.rs"]
mod common;

use std::path::Path;
use std::process::Command;
use std::time::{Duration, Instant};

fn hoi() -> Command {
    Command::new(env!("CARGO_BIN_EXE_hoi"))
}

fn ok(cmd: &mut Command) {
    let out = cmd.output().unwrap();
    assert!(
        out.status.success(),
        "{cmd:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
}

const CONFIG: &str = r#"
seed = 11
[data]
test_fraction = 0.2
val_fraction = 0.2
[ecc]
embedding_dim = 8
widths = [6, 8]
fc = [8]
dropout = 0.2
[train]
epochs = 12
batch_size = 16
learning_rate = 0.01
# Every training control, so that exact resume is held for each of them.
optimizer = "adamw"
weight_decay = 0.01
schedule = "cosine"
warmup_epochs = 2
min_learning_rate = 0.001
gradient_clip_norm = 1.0
class_weights = "balanced"
monitor = "val_macro_f1"
patience = 6
save_top_k = 3
"#;

fn setup(dir: &Path) {
    ok(hoi()
        .args([
            "synth",
            "homecare",
            "--per-scenario",
            "15",
            "--seed",
            "2",
            "--out",
        ])
        .arg(dir.join("d.csv")));
    std::fs::write(dir.join("c.toml"), CONFIG).unwrap();
}

fn train(dir: &Path, out: &str) -> Command {
    let mut c = hoi();
    c.args(["train", "--quiet", "--config"])
        .arg(dir.join("c.toml"))
        .arg("--data")
        .arg(dir.join("d.csv"))
        .arg("--out")
        .arg(dir.join(out));
    c
}

/// metrics.csv without the wall-time column.
/// Waits (up to 2 minutes) until `run`'s metrics.csv holds two epochs.
fn wait_for_two_saved_epochs(run: &Path) {
    let started = Instant::now();
    while std::fs::read_to_string(run.join("metrics.csv")).map_or(0, |t| t.lines().count()) < 3 {
        assert!(
            started.elapsed() < Duration::from_secs(120),
            "no epoch saved"
        );
        std::thread::sleep(Duration::from_millis(5));
    }
}

fn metrics(run: &Path) -> String {
    std::fs::read_to_string(run.join("metrics.csv"))
        .unwrap()
        .lines()
        .map(|l| {
            // Every column but `seconds` (the sixth) and `checkpoint_seconds`
            // (the ninth), which are measurements.
            let mut cols: Vec<&str> = l.split(',').collect();
            cols.truncate(8);
            cols.remove(5);
            cols.join(",") + "\n"
        })
        .collect()
}

/// Every file of a run directory is whole: it parses as what it claims to be.
fn assert_whole(run: &Path) {
    hoi::models::install();
    let walk = |dir: &Path| -> Vec<std::path::PathBuf> {
        let mut out = vec![];
        let mut stack = vec![dir.to_path_buf()];
        while let Some(d) = stack.pop() {
            for e in std::fs::read_dir(&d).into_iter().flatten().flatten() {
                let p = e.path();
                if p.is_dir() {
                    stack.push(p)
                } else {
                    out.push(p)
                }
            }
        }
        out
    };
    for f in walk(run) {
        let name = f.file_name().unwrap().to_str().unwrap().to_string();
        if name.starts_with('.') && name.contains(".tmp-") {
            continue; // a temporary a kill left behind; never read
        }
        let text = || std::fs::read_to_string(&f).unwrap();
        if name == ".hoi-files" {
            // The manifest of hoi's files: whole lines, each a role and a name.
            let t = text();
            assert!(t.ends_with('\n'), "{} torn: {t}", f.display());
            assert!(
                t.lines().all(|l| l.starts_with('#')
                    || l.strip_prefix("run ")
                        .or(l.strip_prefix("data "))
                        .is_some_and(|n| !n.is_empty())),
                "{} torn: {t}",
                f.display()
            );
            continue;
        }
        match f.extension().and_then(|e| e.to_str()) {
            Some("toml") => {
                hoi::config::Config::parse(&text()).unwrap_or_else(|e| panic!("{name}: {e}"));
            }
            Some("json") => {
                serde_json::from_str::<serde_json::Value>(&text())
                    .unwrap_or_else(|e| panic!("{name}: {e}"));
            }
            Some("csv") => {
                let t = text();
                let widths: Vec<usize> = t.lines().map(|l| l.split(',').count()).collect();
                assert!(
                    !widths.is_empty() && widths.iter().all(|w| *w == widths[0]),
                    "{name} torn: {t}"
                );
                assert!(t.ends_with('\n'), "{name} torn");
            }
            Some("svg") => assert!(text().ends_with("</svg>\n"), "{name} torn"),
            Some("safetensors") => {
                hoi::checkpoint::load(&f, hoi::models::check_architecture)
                    .unwrap_or_else(|e| panic!("{name}: {e:#}"));
            }
            _ => panic!("unexpected file {name} in the run directory"),
        }
    }
}

#[test]
fn sigkill_at_random_moments_never_tears_a_file_and_resume_finishes_the_same() {
    let dir = common::tempdir();
    setup(dir.path());
    let t = Instant::now();
    ok(&mut train(dir.path(), "reference"));
    // Kill times spread over the whole length of a run, on this machine.
    let span = t.elapsed().as_millis() as u64 + 1;
    let reference = metrics(&dir.path().join("reference"));
    let started = Instant::now();
    // A fixed pseudo-random schedule of kill times (xorshift), so failures reproduce.
    let mut x: u64 = 0x9E37_79B9_7F4A_7C15;
    let mut killed_mid_run = 0;
    for trial in 0..20 {
        x ^= x << 13;
        x ^= x >> 7;
        x ^= x << 17;
        let delay = Duration::from_millis(x % (span * 3 / 4 + 1));
        let name = format!("t{trial}");
        let run = dir.path().join(&name);
        let mut child = train(dir.path(), &name).spawn().unwrap();
        std::thread::sleep(delay);
        if child.try_wait().unwrap().is_none() {
            killed_mid_run += 1;
        }
        let _ = child.kill(); // SIGKILL on Unix
        let _ = child.wait();
        assert_whole(&run);
        if run.join("config.toml").exists() {
            // Resume until done (a run killed before its first checkpoint restarts).
            ok(hoi().args(["train", "--quiet", "--resume"]).arg(&run));
            assert_eq!(
                metrics(&run),
                reference,
                "trial {trial}, killed after {delay:?}"
            );
            assert_whole(&run);
        }
        assert!(
            started.elapsed() < Duration::from_secs(300),
            "the trials take too long"
        );
    }
    eprintln!("{killed_mid_run} of 20 kills landed while training ran");
    assert!(
        killed_mid_run >= 5,
        "only {killed_mid_run} kills landed during training"
    );
}

#[test]
fn same_seed_same_metrics_and_checkpoint_bytes_other_seed_other_ones() {
    let dir = common::tempdir();
    setup(dir.path());
    for r in ["a", "b", "c"] {
        ok(&mut train(dir.path(), r));
    }
    ok(train(dir.path(), "other").args(["--seed", "12"]));
    let bytes = |r: &str, which: &str| {
        std::fs::read(
            dir.path()
                .join(r)
                .join(format!("checkpoints/{which}.safetensors")),
        )
        .unwrap()
    };
    for which in ["last", "best"] {
        assert_eq!(bytes("a", which), bytes("b", which), "{which}");
        assert_eq!(bytes("a", which), bytes("c", which), "{which}");
        assert_ne!(bytes("a", which), bytes("other", which), "{which}");
    }
    let m = |r: &str| metrics(&dir.path().join(r));
    assert_eq!(m("a"), m("b"));
    assert_eq!(m("a"), m("c"));
    assert_ne!(m("a"), m("other"));
}

/// The kill window the random trials found once in CI: after `last` was saved
/// for the final epoch, before `metrics.csv` was rewritten.
#[test]
fn resume_after_the_last_checkpoint_rewrites_metrics_from_it() {
    let dir = common::tempdir();
    setup(dir.path());
    ok(&mut train(dir.path(), "run"));
    let run = dir.path().join("run");
    let full = metrics(&run);
    let text = std::fs::read_to_string(run.join("metrics.csv")).unwrap();
    let mut lines: Vec<&str> = text.lines().collect();
    lines.pop();
    std::fs::write(run.join("metrics.csv"), lines.join("\n") + "\n").unwrap();
    ok(hoi().args(["train", "--quiet", "--resume"]).arg(&run));
    assert_eq!(metrics(&run), full);
}

/// Ctrl-C (SIGINT) stops at a batch boundary: exit 130, a line naming the last
/// saved epoch and the command that continues, a run that is whole, and a
/// resume from it that finishes.
#[test]
fn sigint_stops_with_a_note_and_the_run_resumes() {
    let dir = common::tempdir();
    setup(dir.path());
    let run = dir.path().join("run");
    // A constant rate: the cosine's length is its epochs, which --resume
    // --epochs below must not change.
    let child = train(dir.path(), "run")
        .args(["--epochs", "100000", "--set", "train.schedule=\"constant\""])
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    // Two saved epochs, so the signal lands while training runs.
    wait_for_two_saved_epochs(&run);
    ok(Command::new("kill").args(["-INT", &child.id().to_string()]));
    let out = child.wait_with_output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(130), "{stderr}");
    let saved = std::fs::read_to_string(run.join("metrics.csv"))
        .unwrap()
        .lines()
        .count()
        - 1;
    assert!(
        stderr.contains(&format!(
            "interrupted after epoch {saved}; continue with `hoi train --resume {}`",
            run.display()
        )),
        "{stderr}"
    );
    assert!(!stderr.contains("error"), "{stderr}");
    assert_whole(&run);
    let more = (saved + 2).to_string();
    ok(hoi()
        .args(["train", "--quiet", "--epochs", &more, "--resume"])
        .arg(&run));
    assert_eq!(
        std::fs::read_to_string(run.join("metrics.csv"))
            .unwrap()
            .lines()
            .count(),
        saved + 3
    );
}

/// A write that fails in the background writer (here: the checkpoints folder
/// replaced by a file mid-run, so nothing can be created in it) ends
/// `hoi train` with exit 1 and an error naming the file and how to continue:
/// never a panic, never a run that goes on as if its checkpoints were saved.
#[test]
fn a_failed_background_write_stops_training_with_an_error() {
    let dir = common::tempdir();
    setup(dir.path());
    let run = dir.path().join("run");
    let mut child = train(dir.path(), "run")
        .args(["--epochs", "100000"])
        .args(["--set", "train.schedule=\"constant\""])
        .args(["--set", "train.patience=0"])
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let started = Instant::now();
    wait_for_two_saved_epochs(&run);
    let checkpoints = run.join("checkpoints");
    // Retried: the writer may create the folder again between the two steps.
    for n in 0.. {
        assert!(n < 1000, "the checkpoints folder could not be replaced");
        let _ = std::fs::rename(&checkpoints, dir.path().join(format!("moved-{n}")));
        if std::fs::File::create_new(&checkpoints).is_ok() {
            break;
        }
    }
    while child.try_wait().unwrap().is_none() {
        if started.elapsed() > Duration::from_secs(120) {
            let _ = child.kill();
            panic!("training went on after its checkpoints could not be written");
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    let out = child.wait_with_output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{stderr}");
    assert!(
        stderr.contains("writing the run's files failed")
            && stderr.contains(&format!("hoi train --resume {}", run.display()))
            && stderr.contains(&checkpoints.display().to_string()),
        "{stderr}"
    );
    assert!(!stderr.contains("panicked"), "{stderr}");
}
