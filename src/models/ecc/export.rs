//! The ECC network in PyTorch's terms: the seed's `NNConvNet` (`emb`,
//! `convs.{l}.nn`, `convs.{l}.lin`, `convs.{l}.bias`, `fc{i}`), as
//! `scripts/bench/pyg_ecc.py` builds it.

use anyhow::{Result, bail};
use serde_json::json;

use super::network::EccArchitecture;
use crate::checkpoint::Card;
use crate::checkpoint::export::{Export, transposed};
use crate::checkpoint::weights::NamedTensor;

pub(crate) fn export(card: &Card, tensors: &[NamedTensor]) -> Result<Export> {
    let a = EccArchitecture::of_card(card)?;
    Ok(Export {
        tensors: ecc_to_pytorch(a.ecc.edge_hidden.len(), tensors)?,
        model: "ecc",
        architecture: json!({
            "embedding": {"num_embeddings": a.vocabulary_size, "embedding_dim": a.ecc.embedding_dim},
            "ecc_widths": a.ecc.widths,
            "edge_network_hidden": a.ecc.edge_hidden,
            "edge_network_activation": "relu",
            "aggregation": a.ecc.aggregation,
            "root_weight": true,
            "activation": "relu after every ECC layer and every hidden FC layer",
            "readout": a.ecc.readout,
            "fc": a.ecc.fc,
            "classes": a.classes,
            "dropout": a.ecc.dropout,
        }),
        input: json!({
            "nodes": "one per detected object; node input = emb(index of the object class in `objects`)",
            "edges": "every ordered pair (src, dst) with src != dst; messages flow src -> dst",
            "edge_attr": if card.config.graph.edge_distance { "pos[src] - pos[dst], then |pos[src] - pos[dst]| (metres)" } else { "pos[src] - pos[dst] (metres)" },
            "edge_dim": a.edge_dim,
            "output": "logits over `labels`; softmax(logits / temperature) gives hoi's probabilities",
        }),
    })
}

fn ecc_to_pytorch(hidden: usize, tensors: &[NamedTensor]) -> Result<Vec<NamedTensor>> {
    let mut out = Vec::new();
    for t in tensors {
        let parts: Vec<&str> = t.name.split('.').collect();
        let (name, transpose) = match parts.as_slice() {
            ["embedding"] => ("emb.weight".to_string(), false),
            ["layers", l, "edge_net", i, kind] => {
                let i: usize = i.parse()?;
                // A single Linear edge network is `nn` itself; an MLP is a Sequential
                // with ReLU modules between, so its Linear layers sit at 0, 2, 4, ...
                let prefix = if hidden == 0 {
                    format!("convs.{l}.nn")
                } else {
                    format!("convs.{l}.nn.{}", 2 * i)
                };
                (format!("{prefix}.{kind}"), *kind == "weight")
            }
            ["layers", l, "root"] => (format!("convs.{l}.lin.weight"), true),
            ["layers", l, "bias"] => (format!("convs.{l}.bias"), false),
            ["head", i, kind] => (
                format!("fc{}.{kind}", i.parse::<usize>()? + 1),
                *kind == "weight",
            ),
            _ => bail!("no PyTorch name for tensor {:?}", t.name),
        };
        out.push(if transpose {
            transposed(t, name)
        } else {
            NamedTensor { name, ..t.clone() }
        });
    }
    Ok(out)
}
