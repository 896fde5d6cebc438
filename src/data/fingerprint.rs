//! Content fingerprints of samples: what lets `hoi eval` recognise the data a
//! run trained on wherever its file lives (a copy, a renamed file, a file
//! that mixes trained and new samples), where comparing paths recognises only
//! the original.
//!
//! A sample's fingerprint is a 64-bit digest of everything of it that reaches
//! a model: each of its graphs in order, with frame, robot, label and every
//! node's class, position, pose and features (bit for bit), but not the line
//! numbers the rows came from. Two samples match when their ids and
//! fingerprints both do, so that another dataset reusing the ids `s00000…`
//! (as every `hoi synth` file does) is not taken for the training data.

use sha2::{Digest, Sha256};

use super::Graph;

/// Each sample's fingerprint, by sample id.
pub fn of_samples(graphs: &[Graph]) -> super::fasthash::FastMap<&str, u64> {
    let mut out = super::fasthash::FastMap::<&str, u64>::default();
    for g in graphs {
        let h = out.entry(g.sample.as_str()).or_insert(0);
        *h = chain(*h, of_graph(g));
    }
    out
}

/// A sample's fingerprint so far (0 before its first graph) with its next
/// graph's ([`of_graph`]).
pub fn chain(sample: u64, graph: u64) -> u64 {
    mix(sample ^ graph)
}

/// A fingerprint as the run stores it (`split.json`): 16 hex digits.
pub fn hex(h: u64) -> String {
    format!("{h:016x}")
}

/// One graph's part of its sample's fingerprint.
pub fn of_graph(g: &Graph) -> u64 {
    let mut d = Sha256::new();
    let text = |d: &mut Sha256, s: &str| {
        d.update((s.len() as u64).to_le_bytes());
        d.update(s.as_bytes());
    };
    let floats = |d: &mut Sha256, v: &[f32]| {
        d.update((v.len() as u64).to_le_bytes());
        for x in v {
            d.update(x.to_bits().to_le_bytes());
        }
    };
    d.update(g.frame.to_le_bytes());
    text(&mut d, &g.robot);
    match &g.label {
        Some(l) => {
            d.update([1]);
            text(&mut d, l);
        }
        None => d.update([0]),
    }
    d.update((g.nodes.len() as u64).to_le_bytes());
    for n in &g.nodes {
        text(&mut d, &n.object);
        floats(&mut d, &n.pos);
        floats(&mut d, &n.pose);
        floats(&mut d, &n.feat);
    }
    let bytes = d.finalize();
    u64::from_le_bytes(bytes[..8].try_into().expect("a digest has 32 bytes"))
}

/// splitmix64's finaliser: chaining graphs through it makes a sample's
/// fingerprint depend on their order.
fn mix(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9e37_79b9_7f4a_7c15);
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::data::Node;

    fn graph(sample: &str, frame: u64, x: f32) -> Graph {
        Graph {
            sample: sample.into(),
            frame,
            robot: String::new(),
            label: Some("eating".into()),
            nodes: vec![Node {
                object: "face".into(),
                pos: [x, 0.0, 1.0],
                line: 2,
                ..Default::default()
            }],
        }
    }

    #[test]
    fn a_fingerprint_follows_the_content_not_the_lines() {
        let a = of_samples(&[graph("s", 0, 0.5)])["s"];
        let mut moved = graph("s", 0, 0.5);
        moved.nodes[0].line = 90;
        assert_eq!(of_samples(&[moved])["s"], a);
        // One bit of one coordinate, another label, another frame order.
        assert_ne!(of_samples(&[graph("s", 0, 0.500_000_06)])["s"], a);
        let mut relabelled = graph("s", 0, 0.5);
        relabelled.label = Some("reading".into());
        assert_ne!(of_samples(&[relabelled])["s"], a);
        let two = [graph("s", 0, 0.5), graph("s", 1, 0.5)];
        let swapped = [graph("s", 1, 0.5), graph("s", 0, 0.5)];
        assert_ne!(of_samples(&two)["s"], of_samples(&swapped)["s"]);
    }
}
