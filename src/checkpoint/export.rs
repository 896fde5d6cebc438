//! `hoi export`: the weights under PyTorch Geometric's names and shapes in a
//! safetensors file, and a JSON model card. ECC: the seed's `NNConvNet` (`emb`,
//! `convs.{l}.nn`, `convs.{l}.lin`, `convs.{l}.bias`, `fc{i}`). GCN-GRU: `emb`,
//! `convs.{l}.lin` / `convs.{l}.bias` (`GCNConv`), `gru.*_l0` (`torch.nn.GRU`,
//! gates stacked r, z, n), `fc{i}`. Linear weights as [out, in].
//! `docs/export.md` shows how to load them.

use std::collections::BTreeMap;
use std::path::Path;

use anyhow::{Result, bail};
use serde_json::json;
use sha2::{Digest, Sha256};

use crate::checkpoint::weights::{self, NamedTensor};
use crate::checkpoint::{self, Architecture, Card};

/// Renames and transposes checkpoint tensors into PyTorch's layout.
pub fn to_pytorch(card: &Card, tensors: &[NamedTensor]) -> Result<Vec<NamedTensor>> {
    match &card.architecture {
        Architecture::Ecc(a) => ecc_to_pytorch(a.ecc.edge_hidden.len(), tensors),
        Architecture::GcnGru(_) => gcn_gru_to_pytorch(tensors),
    }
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

/// GCN-GRU tensors under PyTorch's names: burn's GRU keeps one Linear per gate
/// and input / hidden side; `torch.nn.GRU` stacks the gates as (r, z, n).
fn gcn_gru_to_pytorch(tensors: &[NamedTensor]) -> Result<Vec<NamedTensor>> {
    let get = |name: &str| {
        tensors
            .iter()
            .find(|t| t.name == name)
            .ok_or_else(|| anyhow::anyhow!("the checkpoint has no tensor {name:?}"))
    };
    let mut out = Vec::new();
    for t in tensors {
        let parts: Vec<&str> = t.name.split('.').collect();
        match parts.as_slice() {
            ["embedding"] => out.push(NamedTensor {
                name: "emb.weight".into(),
                ..t.clone()
            }),
            ["gcn", l, "weight"] => out.push(transposed(t, format!("convs.{l}.lin.weight"))),
            ["gcn", l, "bias"] => out.push(NamedTensor {
                name: format!("convs.{l}.bias"),
                ..t.clone()
            }),
            ["head", i, kind] => {
                let name = format!("fc{}.{kind}", i.parse::<usize>()? + 1);
                out.push(if *kind == "weight" {
                    transposed(t, name)
                } else {
                    NamedTensor { name, ..t.clone() }
                });
            }
            ["gru", ..] => {} // stacked below
            _ => bail!("no PyTorch name for tensor {:?}", t.name),
        }
    }
    for (side, torch) in [("input_transform", "ih"), ("hidden_transform", "hh")] {
        for kind in ["weight", "bias"] {
            let mut values = Vec::new();
            let mut shape = Vec::new();
            for gate in ["reset_gate", "update_gate", "new_gate"] {
                let t = get(&format!("gru.{gate}.{side}.{kind}"))?;
                let t = if kind == "weight" {
                    transposed(t, String::new())
                } else {
                    t.clone()
                };
                values.extend_from_slice(&t.values);
                shape = t.shape.clone();
            }
            shape[0] *= 3;
            out.push(NamedTensor {
                name: format!("gru.{kind}_{torch}_l0"),
                shape,
                values,
            });
        }
    }
    Ok(out)
}

fn transposed(t: &NamedTensor, name: String) -> NamedTensor {
    let (r, c) = (t.shape[0], t.shape[1]);
    let mut values = vec![0f32; r * c];
    for i in 0..r {
        for j in 0..c {
            values[j * r + i] = t.values[i * c + j];
        }
    }
    NamedTensor {
        name,
        shape: vec![c, r],
        values,
    }
}

pub fn run(run: &Path, which: &str, out: &Path) -> Result<()> {
    let ck = checkpoint::load(&checkpoint::resolve(run, which)?)?;
    let card = &ck.card;
    let tensors = to_pytorch(card, &ck.model)?;
    let meta = BTreeMap::from([("format".to_string(), "pt".to_string())]);
    let bytes = weights::to_safetensors(&tensors, meta)?;
    let sha: String = Sha256::digest(&bytes)
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect();
    let (model, architecture, input) = describe(card);
    let model_card = json!({
        "format": "hoi-model-card",
        "format_version": 1,
        "hoi_version": env!("CARGO_PKG_VERSION"),
        "model": model,
        "weights": "model.safetensors",
        "weights_sha256": sha,
        "architecture": architecture,
        "objects": card.objects.names(),
        "labels": card.labels.names(),
        "input": input,
        "trained": {"epochs": card.epoch, "best_epoch": card.best_epoch, "seed": card.config.seed},
        "temperature": card.temperature,
        "unknown_threshold": card.config.confidence.threshold,
        "tensors": tensors.iter().map(|t| (t.name.clone(), t.shape.clone())).collect::<BTreeMap<_, _>>(),
    });
    crate::files::write_atomic(&out.join("model.safetensors"), &bytes)?;
    crate::files::write_atomic(
        &out.join("model_card.json"),
        serde_json::to_string_pretty(&model_card)?.as_bytes(),
    )?;
    Ok(())
}

/// The model's name, its architecture and what it takes as input, as the
/// model card says them to a PyTorch user.
fn describe(card: &Card) -> (&'static str, serde_json::Value, serde_json::Value) {
    match &card.architecture {
        Architecture::Ecc(a) => (
            "ecc",
            json!({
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
            json!({
                "nodes": "one per detected object; node input = emb(index of the object class in `objects`)",
                "edges": "every ordered pair (src, dst) with src != dst; messages flow src -> dst",
                "edge_attr": if card.config.graph.edge_distance { "pos[src] - pos[dst], then |pos[src] - pos[dst]| (metres)" } else { "pos[src] - pos[dst] (metres)" },
                "edge_dim": a.edge_dim,
                "output": "logits over `labels`; softmax(logits / temperature) gives hoi's probabilities",
            }),
        ),
        Architecture::GcnGru(a) => (
            "gcn-gru",
            json!({
                "embedding": {"num_embeddings": a.vocabulary_size, "embedding_dim": a.gcn.embedding_dim},
                "node_input": format!("emb(class){}{}", if a.gcn.node_position { " ++ position (x, y, z in the robot's frame)" } else { "" }, if a.feat_dim > 0 { format!(" ++ feat_0..feat_{}", a.feat_dim - 1) } else { String::new() }),
                "node_position": a.gcn.node_position,
                "gcn_widths": a.gcn.widths,
                "gcn": "GCNConv with the given edge weights, normalize=True, add_self_loops=True; relu after every layer",
                "edge_weight": a.gcn.edge_weight,
                "sigma": a.gcn.sigma,
                "graph_embedding": a.gcn.readout,
                "robots": a.robots,
                "steps": a.steps,
                "stride_frames": a.stride,
                "pose_dim": a.pose_dim,
                "fusion": a.temporal.fusion,
                "robot_slots": a.robot_slots,
                "gru_hidden": a.temporal.hidden,
                "step_input_width": a.step_width(),
                "fc": a.temporal.fc,
                "classes": a.classes,
            }),
            json!({
                "anchor": card.config.data.anchor,
                "graph": "per (frame, robot): a star, node 0 = the anchor, an edge anchor <-> each other detection",
                "step": "own embedding ++ [own seen] ++ (pose ++ [pose seen] if pose_dim > 0) ++ fusion, when there are 2 robots or more: concat = for every robot in `robots` order its embedding ++ [seen], the own robot's slot zeros (its view came first), then a one-hot of the own robot over `robots`; mean = the mean of the other robots that saw the worker ++ [their count / (robots - 1)]; a robot that did not see the worker is zeros",
                "sequence": "steps frames end - (steps - 1) * stride_frames, ..., end; the GRU's last hidden state feeds fc",
                "output": "logits over `labels`; softmax(logits / temperature) gives hoi's probabilities",
            }),
        ),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::{Config, EccConfig};
    use crate::data::Vocabulary;
    use crate::models::ecc::network::EccNet;
    use burn::tensor::Device;

    #[test]
    fn pytorch_names_and_shapes() {
        let arch = crate::models::ecc::network::EccArchitecture {
            vocabulary_size: 4,
            classes: 3,
            edge_dim: 3,
            ecc: EccConfig {
                embedding_dim: 5,
                widths: vec![2, 6],
                fc: vec![7],
                ..EccConfig::default()
            },
        };
        let net = EccNet::init(&arch, 0, &Device::flex());
        let tensors = weights::collect(&net);
        let card = Card {
            format: "hoi-checkpoint".into(),
            format_version: 1,
            hoi_version: "test".into(),
            config: Config::default(),
            architecture: Architecture::Ecc(arch),
            objects: Vocabulary::from_names(["a", "b", "c", "d"]),
            labels: Vocabulary::from_names(["x", "y", "z"]),
            epoch: 0,
            adam_step: 0,
            history: vec![],
            best_epoch: None,
            tensors_sha256: String::new(),
            temperature: 1.0,
            feature_bound: None,
            card_sha256: None,
        };
        let out = to_pytorch(&card, &tensors).unwrap();
        let shape = |n: &str| {
            out.iter()
                .find(|t| t.name == n)
                .map(|t| t.shape.clone())
                .unwrap()
        };
        assert_eq!(shape("emb.weight"), [4, 5]);
        assert_eq!(shape("convs.0.nn.weight"), [10, 3]);
        assert_eq!(shape("convs.0.nn.bias"), [10]);
        assert_eq!(shape("convs.1.lin.weight"), [6, 2]);
        assert_eq!(shape("convs.1.bias"), [6]);
        assert_eq!(shape("fc1.weight"), [7, 6]);
        assert_eq!(shape("fc2.weight"), [3, 7]);
        // Transposition: PyTorch's [out, in] element (o, i) is hoi's [in, out] (i, o).
        let ours = tensors.iter().find(|t| t.name == "head.0.weight").unwrap();
        let theirs = out.iter().find(|t| t.name == "fc1.weight").unwrap();
        assert_eq!(theirs.values[3 * 6 + 2], ours.values[2 * 7 + 3]);
    }
}
