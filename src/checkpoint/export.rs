//! `hoi export`: the weights under PyTorch's names and shapes in a
//! safetensors file, and a JSON model card. Each model family gives its own
//! mapping ([`crate::models::Family::export`], called by
//! [`crate::models::export`]); this module writes what it gives.
//! `docs/export.md` shows how to load them. Linear weights as [out, in].

use std::collections::BTreeMap;
use std::path::Path;

use anyhow::Result;
use serde_json::json;

use crate::checkpoint::Card;
use crate::checkpoint::weights::{self, NamedTensor};

/// A model in PyTorch's terms: its tensors renamed and transposed, the
/// model's name, its architecture and what it takes as input, as the model
/// card says them to a PyTorch user.
pub struct Export {
    pub tensors: Vec<NamedTensor>,
    pub model: &'static str,
    pub architecture: serde_json::Value,
    pub input: serde_json::Value,
}

/// A [rows, cols] tensor as [cols, rows] under `name` (burn's Linear weight
/// is [in, out], PyTorch's [out, in]).
pub fn transposed(t: &NamedTensor, name: String) -> NamedTensor {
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

/// Writes `model.safetensors` and `model_card.json` into `out`: the family's
/// `export` of the checkpoint whose card is `card`.
pub fn write(card: &Card, export: Export, out: &Path) -> Result<()> {
    let Export {
        tensors,
        model,
        architecture,
        input,
    } = export;
    let meta = BTreeMap::from([("format".to_string(), "pt".to_string())]);
    let bytes = weights::to_safetensors(&tensors, meta)?;
    let sha = crate::files::sha256_hex(&bytes);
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::checkpoint;
    use crate::config::Config;
    use crate::data::Vocabulary;
    use crate::models::ecc::config::EccConfig;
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
            architecture: checkpoint::Architecture::of(&arch),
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
        let out = crate::models::family(card.config.model)
            .export(&card, &tensors)
            .unwrap()
            .tensors;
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
