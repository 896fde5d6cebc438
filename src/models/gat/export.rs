//! The GAT network in PyTorch Geometric's terms: `emb`, `convs.{l}` as
//! `GATv2Conv` (`lin_l`, `lin_r`, `lin_edge`, `att`, `bias`), `fc{i}`, as
//! `tests/reference/gat_torch.py` builds it.

use anyhow::{Result, bail};
use serde_json::json;

use super::network::GatArchitecture;
use crate::checkpoint::Card;
use crate::checkpoint::export::{Export, transposed};
use crate::checkpoint::weights::NamedTensor;

pub(crate) fn export(card: &Card, tensors: &[NamedTensor]) -> Result<Export> {
    let a = GatArchitecture::of_card(card)?;
    let g = &a.gat;
    let mut out = Vec::new();
    for t in tensors {
        let parts: Vec<&str> = t.name.split('.').collect();
        let (name, transpose) = match parts.as_slice() {
            ["embedding"] => ("emb.weight".to_string(), false),
            ["layers", l, lin @ ("lin_l" | "lin_r"), kind] => {
                (format!("convs.{l}.{lin}.{kind}"), *kind == "weight")
            }
            ["layers", l, "lin_edge"] => (format!("convs.{l}.lin_edge.weight"), true),
            ["layers", l, "bias"] => (format!("convs.{l}.bias"), false),
            ["layers", l, "att"] => {
                // PyG keeps a leading 1: att is [1, H, C].
                out.push(NamedTensor {
                    name: format!("convs.{l}.att"),
                    shape: [vec![1], t.shape.clone()].concat(),
                    values: t.values.clone(),
                });
                continue;
            }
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
    Ok(Export {
        tensors: out,
        model: "gat",
        architecture: json!({
            "embedding": {"num_embeddings": a.vocabulary_size, "embedding_dim": g.embedding_dim},
            "heads": g.heads,
            "gat_widths": g.widths,
            "conv": "GATv2Conv(in, width, heads, concat=True, edge_dim, add_self_loops=False, negative_slope, share_weights=False, bias=True)",
            "negative_slope": g.negative_slope,
            "activation": "relu after every GATv2 layer and every hidden FC layer",
            "readout": "max",
            "fc": g.fc,
            "classes": a.classes,
            "dropout": g.dropout,
        }),
        input: json!({
            "nodes": "one per detected object; node input = emb(index of the object class in `objects`)",
            "edges": "every ordered pair (src, dst), including src == dst (self loops); messages flow src -> dst",
            "edge_attr": if card.config.graph.edge_distance { "pos[src] - pos[dst], then |pos[src] - pos[dst]| (metres); zeros on self loops" } else { "pos[src] - pos[dst] (metres); zeros on self loops" },
            "edge_dim": a.edge_dim,
            "output": "logits over `labels`; softmax(logits / temperature) gives hoi's probabilities",
        }),
    })
}
