//! One pattern file of the seed's wide format (`data::read_wide`): any bytes
//! give graphs of at least two nodes or a `DataError`, never a panic.
#![no_main]

use std::collections::HashMap;
use std::path::Path;

use hoi::data::{self, Dataset, Limits, SEED_ID_MAP, WideFile};
use libfuzzer_sys::fuzz_target;

const LIMITS: Limits = Limits {
    max_line_bytes: 4096,
    max_rows: 2000,
    max_nodes: 64,
    max_position: 1000.0,
    min_confidence: 0.3,
};

fuzz_target!(|input: &[u8]| {
    let names: HashMap<u64, String> = SEED_ID_MAP
        .iter()
        .enumerate()
        .map(|(i, s)| (i as u64, s.to_string()))
        .collect();
    let file = WideFile {
        path: Path::new("pattern1.csv"),
        stem: "pattern1",
        label: "eating",
        names: &names,
    };
    let mut data = Dataset::default();
    let _ = data::read_wide(input, &file, LIMITS, &mut data);
    assert!(data.graphs.len() <= LIMITS.max_rows);
    for g in &data.graphs {
        assert!(g.nodes.len() >= 2);
        assert!(g.nodes.iter().all(|n| n.pos.iter().all(|v| v.is_finite())));
    }
});
