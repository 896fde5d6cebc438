//! The GCN-GRU network in PyTorch's terms: `emb`, `convs.{l}.lin` /
//! `convs.{l}.bias` (`GCNConv`), `gru.*_l0` (`torch.nn.GRU`, gates stacked
//! r, z, n), `fc{i}`.

use anyhow::{Result, bail};
use serde_json::json;

use super::network::GcnGruArchitecture;
use crate::checkpoint::Card;
use crate::checkpoint::export::{Export, transposed};
use crate::checkpoint::weights::NamedTensor;

pub(crate) fn export(card: &Card, tensors: &[NamedTensor]) -> Result<Export> {
    let a = GcnGruArchitecture::of_card(card)?;
    Ok(Export {
        tensors: gcn_gru_to_pytorch(tensors)?,
        model: "gcn-gru",
        architecture: json!({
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
        input: json!({
            "anchor": card.config.data.anchor,
            "graph": "per (frame, robot): a star, node 0 = the anchor, an edge anchor <-> each other detection",
            "step": "own embedding ++ [own seen] ++ (pose ++ [pose seen] if pose_dim > 0) ++ fusion, when there are 2 robots or more: concat = for every robot in `robots` order its embedding ++ [seen], the own robot's slot zeros (its view came first), then a one-hot of the own robot over `robots`; mean = the mean of the other robots that saw the worker ++ [their count / (robots - 1)]; a robot that did not see the worker is zeros",
            "sequence": "steps frames end - (steps - 1) * stride_frames, ..., end; the GRU's last hidden state feeds fc",
            "output": "logits over `labels`; softmax(logits / temperature) gives hoi's probabilities",
        }),
    })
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
