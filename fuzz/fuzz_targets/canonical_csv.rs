//! The canonical CSV reader, whole-file (`data::read_canonical`) and streaming
//! (`GraphStream`, what `hoi infer -` reads): any bytes give graphs or a
//! `DataError`, never a panic, and what it reads survives a write and a second
//! read (up to the writer's 4 decimals). The first byte picks the label policy and the camera.
#![no_main]

use std::path::Path;

use hoi::data::camera::{Camera, CameraConfig};
use hoi::data::{self, CanonicalReader, Graph, GraphStream, LabelPolicy, Limits};
use libfuzzer_sys::fuzz_target;

// Small limits, so that the fuzzer reaches them with small inputs.
const LIMITS: Limits = Limits {
    max_line_bytes: 4096,
    max_rows: 2000,
    max_nodes: 64,
    max_position: 1000.0,
    // A `confidence` column's low rows are dropped before their position is read.
    min_confidence: 0.3,
};

/// `write_canonical` prints numbers to 4 decimals (what `hoi synth` writes):
/// equal up to that rounding, and exactly in everything else.
fn assert_same(written: &[Graph], read: &[Graph]) {
    let close = |a: &[f32], b: &[f32]| {
        a.len() == b.len()
            && a.iter()
                .zip(b)
                .all(|(x, y)| (x - y).abs() <= 6e-5 + 1e-6 * x.abs())
    };
    assert_eq!(written.len(), read.len());
    for (w, r) in written.iter().zip(read) {
        assert_eq!(
            (&w.sample, w.frame, &w.robot, &w.label, w.nodes.len()),
            (&r.sample, r.frame, &r.robot, &r.label, r.nodes.len())
        );
        for (a, b) in w.nodes.iter().zip(&r.nodes) {
            assert_eq!(a.object, b.object);
            assert!(close(&a.pos, &b.pos), "{:?} vs {:?}", a.pos, b.pos);
            assert!(close(&a.pose, &b.pose), "{:?} vs {:?}", a.pose, b.pose);
            assert!(close(&a.feat, &b.feat), "{:?} vs {:?}", a.feat, b.feat);
        }
    }
}

fuzz_target!(|bytes: &[u8]| {
    let Some((&mode, input)) = bytes.split_first() else {
        return;
    };
    let labels = if mode & 1 == 0 {
        LabelPolicy::Required
    } else {
        LabelPolicy::Optional
    };
    let camera = (mode & 2 != 0).then(|| {
        Camera::new(&CameraConfig {
            fx: 500.0,
            fy: 500.0,
            cx: 320.0,
            cy: 240.0,
            translation: [0.1, 0.2, 0.3],
            rotation: [0.0, 0.0, 0.0, 1.0],
        })
        .expect("a valid camera")
    });
    let path = Path::new("fuzz.csv");
    if let Ok(reader) = CanonicalReader::new(input, path, labels, camera.as_ref(), LIMITS) {
        let mut stream = GraphStream::new(reader);
        while let Ok(Some(g)) = stream.next_graph() {
            assert!(!g.nodes.is_empty() && g.nodes.len() <= LIMITS.max_nodes);
        }
    }
    let Ok(dataset) = data::read_canonical(input, path, labels, camera.as_ref(), LIMITS) else {
        return;
    };
    let mut written = Vec::new();
    data::write_canonical(&mut written, &dataset.graphs).expect("writing to memory");
    // Numbers may print longer than they were typed: re-read with room.
    let roomy = Limits {
        max_line_bytes: 1 << 24,
        ..LIMITS
    };
    let again = data::read_canonical(&written[..], path, labels, None, roomy)
        .unwrap_or_else(|e| panic!("hoi must read what it writes: {e:#}"));
    assert_same(&dataset.graphs, &again.graphs);
});
