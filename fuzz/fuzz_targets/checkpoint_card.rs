//! The checkpoint card behind its checksum: any text taken as the card of a
//! real tiny checkpoint and re-signed (`checkpoint::with_card`), so that
//! mutations reach the field checks, the networks built from what they accept,
//! and a forward pass on a tiny graph (ECC, GAT) or a short stream (GCN-GRU): an
//! answer or an error, never a panic or a probability row of the wrong width.
#![no_main]

use std::path::Path;

use hoi::checkpoint;
use hoi::config::Backend;
use hoi::data::{Graph, Node};
use hoi::models::Trained;
use libfuzzer_sys::fuzz_target;

const ECC: &[u8] = include_bytes!("../seeds/checkpoint/ecc.safetensors");
const GCN_GRU: &[u8] = include_bytes!("../seeds/checkpoint/gcn-gru.safetensors");
const GAT: &[u8] = include_bytes!("../seeds/checkpoint/gat.safetensors");

fn node(object: &str, x: f32) -> Node {
    Node {
        object: object.into(),
        pos: [x, 0.1, 1.0],
        line: 1,
        ..Node::default()
    }
}

fuzz_target!(|input: &[u8]| {
    hoi::models::install();
    let Some((&which, card)) = input.split_first() else {
        return;
    };
    let Ok(card) = std::str::from_utf8(card) else {
        return;
    };
    let file = Path::new("fuzz.safetensors");
    let base = [ECC, GCN_GRU, GAT][usize::from(which) % 3];
    let Ok(bytes) = checkpoint::with_card(base, file, card) else {
        return;
    };
    let Ok(ck) = checkpoint::from_bytes(&bytes, file, hoi::models::check_architecture) else {
        return;
    };
    let Ok(trained) = hoi::models::family(ck.card.config.model).load(ck, Backend::Flex) else {
        return;
    };
    if let Trained::Graphs(mut model) = trained {
        let objects: Vec<String> = model.checkpoint.card.objects.names().to_vec();
        let graph = Graph {
            sample: "s".into(),
            frame: 0,
            robot: "0".into(),
            label: None,
            nodes: objects
                .iter()
                .take(3)
                .enumerate()
                .map(|(i, o)| node(o, i as f32 * 0.2))
                .collect(),
        };
        let Ok(encoded) = model.encoder().encode_unlabelled(&graph, file) else {
            return;
        };
        let p = model.predict(std::slice::from_ref(&encoded));
        assert_eq!(p[0].len(), model.checkpoint.card.labels.len());
    } else if let Trained::Windows(model) = trained {
        let card = &model.checkpoint().card;
        let anchor = card.config.data.anchor.clone();
        let object = card.objects.names().first().cloned().unwrap_or_default();
        let robots: Vec<String> = model.robots().names().to_vec();
        let labels = card.labels.len();
        let mut tracker = model.tracker();
        for frame in 0..12u64 {
            for r in &robots {
                let g = Graph {
                    sample: "q".into(),
                    frame,
                    robot: r.clone(),
                    label: None,
                    nodes: vec![node(&anchor, 0.0), node(&object, 0.5)],
                };
                let Ok(answers) = tracker.push(g, file) else {
                    return;
                };
                for a in answers {
                    assert_eq!(a.probabilities.len(), labels);
                }
            }
        }
        let _ = tracker.finish(file);
    }
});
