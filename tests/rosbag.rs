//! `hoi import rosbag` on bags written by independent ROS 2 writers:
//! `tests/peers/write_rosbag.py` (Foxglove's `mcap` + `mcap-ros2-support`,
//! zstd-compressed chunks as rosbag2 writes them, or lz4, or a whole file
//! compressed) and `tests/peers/write_rosbag2.py` (PyPI's `rosbags`: sqlite3
//! and MCAP storage, split bags, bags of camera images). Without those Python
//! packages the tests fail and say how to install them.

#[path = "../src/testutil.rs"]
mod common;
mod support;

use std::path::PathBuf;
use std::process::Command;

use support::{hoi, run_fails, run_ok};

#[test]
fn a_ros2_bag_becomes_canonical_rows_with_labels_and_counts() {
    let dir = common::tempdir();
    let bag = dir.path().join("kitchen");
    let peer = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/peers/write_rosbag.py");
    let out = Command::new("python3")
        .arg(&peer)
        .arg(&bag)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "the ROS 2 peer could not write the bag (pip install mcap mcap-ros2-support): {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let csv = dir.path().join("kitchen.csv");
    let run = run_ok(
        hoi()
            .args(["import", "rosbag"])
            .arg(&bag)
            .args(["--label-topic", "/activity", "--class", "47=cup", "--out"])
            .arg(&csv),
    );
    let err = String::from_utf8_lossy(&run.stderr);
    assert!(err.contains("wrote 3 graphs (7 detections)"), "{err}");
    for line in [
        "skipped 1: before the first usable label",
        "skipped 1: detections without a hypothesis",
        "skipped 1: no usable detection",
    ] {
        assert!(err.contains(line), "{line}: {err}");
    }
    let text = std::fs::read_to_string(&csv).unwrap();
    assert_eq!(
        text,
        "sample,label,group,object,x,y,z\n\
         kitchen:1.500000000,eating,kitchen,face,0.0000,0.1000,1.2000\n\
         kitchen:1.500000000,eating,kitchen,cup,0.2000,-0.1000,1.0000\n\
         kitchen:1.500000000,eating,kitchen,salad,0.1000,0.2000,0.9000\n\
         kitchen:2.500000000,eating,kitchen,face,0.0100,0.1000,1.2000\n\
         kitchen:2.500000000,eating,kitchen,cup,0.2100,-0.1000,1.0000\n\
         kitchen:3.500000000,reading,kitchen,face,0.0000,0.1200,1.2500\n\
         kitchen:3.500000000,reading,kitchen,book,0.0500,-0.2000,0.7000\n"
    );
    // The rows are hoi's canonical format: a model can be trained on them.
    let run_dir = dir.path().join("run");
    run_ok(
        hoi()
            .args(["train", "--quiet", "--data"])
            .arg(&csv)
            .arg("--out")
            .arg(&run_dir)
            .args(["--set", "train.epochs=1", "--set", "data.test_fraction=0.0"])
            .args([
                "--set",
                "data.val_fraction=0.0",
                "--set",
                "data.split=\"sample\"",
            ]),
    );
    // … and evaluated, as the README's commands do (on the imported rows
    // themselves: this checks the path, not a metric).
    let eval = run_ok(
        hoi()
            .args(["eval", "--json", "--run"])
            .arg(&run_dir)
            .arg("--data")
            .arg(&csv),
    );
    let report: serde_json::Value = serde_json::from_slice(&eval.stdout).unwrap();
    assert_eq!(report["graphs"], 3, "{report}");
    assert_eq!(report["labels"], serde_json::json!(["eating", "reading"]));
    // A topic that is not there, and a bag that is not a bag, say so.
    let e = run_fails(
        hoi()
            .args(["import", "rosbag"])
            .arg(&bag)
            .args(["--topic", "/nothing", "--out"])
            .arg(dir.path().join("none.csv")),
    );
    assert!(
        e.contains("no vision_msgs/msg/Detection3DArray message") || e.contains("on /nothing"),
        "{e}"
    );
    std::fs::write(dir.path().join("fake.mcap"), b"not mcap").unwrap();
    let e = run_fails(
        hoi()
            .args(["import", "rosbag"])
            .arg(dir.path().join("fake.mcap"))
            .arg("--out")
            .arg(dir.path().join("fake.csv")),
    );
    assert!(e.contains("not an MCAP file"), "{e}");
    assert!(!dir.path().join("fake.csv").exists());
}

/// Runs `tests/peers/write_rosbag2.py` (PyPI's `rosbags` writer) with `args`.
fn rosbags_writer(args: &[&std::ffi::OsStr]) {
    let peer = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/peers/write_rosbag2.py");
    let out = Command::new("python3")
        .arg(&peer)
        .args(args)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "the rosbags writer failed (pip install rosbags): {}",
        String::from_utf8_lossy(&out.stderr)
    );
}

fn import(bag: &std::path::Path, out: &std::path::Path, extra: &[&str]) -> String {
    let o = run_ok(
        hoi()
            .args(["import", "rosbag"])
            .arg(bag)
            .args(extra)
            .arg("--out")
            .arg(out),
    );
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// Issue 29: Humble's sqlite3 storage (`.db3`), written by `rosbags`, reads
/// as the same rows as its MCAP twin, from the bag folder or the file; the
/// camera images beside the detections are passed over. A label topic or a
/// detections topic the bag does not have is named with what it has.
#[test]
fn a_sqlite3_bag_imports_as_its_mcap_twin() {
    let dir = common::tempdir();
    rosbags_writer(&["twin".as_ref(), dir.path().as_os_str()]);
    let mut texts = Vec::new();
    for (i, bag) in [
        dir.path().join("sqlite3/kitchen"),
        dir.path().join("sqlite3/kitchen/kitchen.db3"),
        dir.path().join("mcap/kitchen"),
    ]
    .iter()
    .enumerate()
    {
        let csv = dir.path().join(format!("out-{i}.csv"));
        let err = import(bag, &csv, &["--label-topic", "/activity"]);
        assert!(err.contains("wrote 20 graphs (40 detections)"), "{err}");
        texts.push(std::fs::read_to_string(&csv).unwrap());
    }
    assert_eq!(texts[0], texts[1]);
    assert_eq!(texts[0], texts[2]);
    assert!(
        texts[0].starts_with(
            "sample,label,group,object,x,y,z\nkitchen:1.100000000,eating,kitchen,face,"
        ),
        "{}",
        &texts[0][..120]
    );
    for bag in ["sqlite3/kitchen", "mcap/kitchen"] {
        let e = run_fails(
            hoi()
                .args(["import", "rosbag"])
                .arg(dir.path().join(bag))
                .args(["--label-topic", "/nolabels", "--out"])
                .arg(dir.path().join("none.csv")),
        );
        assert!(
            e.contains("no topic /nolabels in the bag, so nothing can be labelled; its std_msgs/msg/String topics: /activity"),
            "{e}"
        );
        let e = run_fails(
            hoi()
                .args(["import", "rosbag"])
                .arg(dir.path().join(bag))
                .args(["--topic", "/wrong", "--out"])
                .arg(dir.path().join("none.csv")),
        );
        assert!(
            e.contains("no message on /wrong; the bag's vision_msgs/msg/Detection3DArray topics: /detections (every topic: /activity (std_msgs/msg/String), /camera/image (sensor_msgs/msg/Image), /detections (vision_msgs/msg/Detection3DArray))"),
            "{e}"
        );
        assert!(!dir.path().join("none.csv").exists());
    }
}

/// A bag split into 12 files is one recording read in file order: each
/// file's label labels its own graph (by name, `_10` would come before `_2`).
#[test]
fn a_split_bag_keeps_its_labels_in_file_order() {
    let dir = common::tempdir();
    rosbags_writer(&["split".as_ref(), dir.path().as_os_str(), "12".as_ref()]);
    let bag = dir.path().join("kitchen");
    let labels = |csv: &std::path::Path| -> Vec<String> {
        let text = std::fs::read_to_string(csv).unwrap();
        let mut out: Vec<String> = Vec::new();
        for line in text.lines().skip(1) {
            let label = line.split(',').nth(1).unwrap().to_string();
            if out.last() != Some(&label) {
                out.push(label);
            }
        }
        out
    };
    let want: Vec<String> = (0..12).map(|k| format!("label-{k}")).collect();
    let csv = dir.path().join("listed.csv");
    import(&bag, &csv, &["--label-topic", "/activity"]);
    assert_eq!(labels(&csv), want);
    // Without metadata.yaml: by the files' index numbers.
    std::fs::remove_file(bag.join("metadata.yaml")).unwrap();
    let csv = dir.path().join("numbered.csv");
    import(&bag, &csv, &["--label-topic", "/activity"]);
    assert_eq!(labels(&csv), want);
}

/// 1 GB of camera images beside 6000 detections: the import streams, so
/// its peak memory stays far below the bag's size.
#[test]
fn a_bag_of_images_imports_in_the_memory_of_its_detections() {
    let dir = common::tempdir();
    rosbags_writer(&[
        "big".as_ref(),
        dir.path().as_os_str(),
        "1000".as_ref(),
        "6000".as_ref(),
    ]);
    let bag = dir.path().join("kitchen");
    let size: u64 = std::fs::read_dir(&bag)
        .unwrap()
        .map(|e| e.unwrap().metadata().unwrap().len())
        .sum();
    assert!(size > 1000 << 20, "{size}");
    // Python's getrusage gives the child's peak resident set.
    let measure = "import resource, subprocess, sys\n\
                   r = subprocess.run(sys.argv[1:], capture_output=True)\n\
                   sys.stderr.write(r.stderr.decode())\n\
                   print(resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss)\n\
                   sys.exit(r.returncode)";
    let csv = dir.path().join("big.csv");
    let o = Command::new("python3")
        .args(["-c", measure])
        .arg(env!("CARGO_BIN_EXE_hoi"))
        .args(["import", "rosbag"])
        .arg(&bag)
        .args(["--label-topic", "/activity", "--out"])
        .arg(&csv)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{err}");
    assert!(
        err.contains("wrote 6000 graphs (12000 detections)"),
        "{err}"
    );
    let peak_kib: u64 = String::from_utf8_lossy(&o.stdout).trim().parse().unwrap();
    assert!(
        peak_kib < 200 * 1024,
        "peak RSS {peak_kib} KiB for a {size}-byte bag"
    );
}

/// lz4-compressed chunks and a file-compressed bag (`*.mcap.zstd`) read as
/// the zstd-chunked bag does.
#[test]
fn compressed_bags_read_as_the_plain_one() {
    let dir = common::tempdir();
    let peer = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/peers/write_rosbag.py");
    let mut texts = Vec::new();
    for mode in ["", "lz4", "file-zstd"] {
        let parent = dir
            .path()
            .join(if mode.is_empty() { "plain" } else { mode });
        let bag = parent.join("kitchen");
        let out = Command::new("python3")
            .arg(&peer)
            .arg(&bag)
            .args((!mode.is_empty()).then_some(mode))
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let csv = parent.join("kitchen.csv");
        import(
            &bag,
            &csv,
            &["--label-topic", "/activity", "--class", "47=cup"],
        );
        texts.push(std::fs::read_to_string(&csv).unwrap());
    }
    assert_eq!(texts[0], texts[1], "lz4");
    assert_eq!(texts[0], texts[2], "file-zstd");
    assert!(texts[0].lines().count() == 8, "{}", texts[0]);
}
