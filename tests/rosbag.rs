//! `hoi import rosbag` on a bag written by an independent ROS 2 peer
//! (`tests/peers/write_rosbag.py`: Foxglove's `mcap` + `mcap-ros2-support`
//! writers, zstd-compressed chunks as rosbag2 writes them). Without those
//! Python packages the test fails and says how to install them.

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
