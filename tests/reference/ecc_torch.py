#!/usr/bin/env python3
"""Loads a `hoi export` of an ECC run into the seed's real PyTorch Geometric
model (`SeedEcc` of scripts/bench/pyg_ecc.py, strict load_state_dict) and
compares its softmax with `hoi infer --format jsonl` output on the same file.
Exits 1 when any probability differs by more than 1e-5. Needs torch and
torch_geometric; CI runs the plain-Python ecc_reference.py instead (see
scripts/parity-torch.sh, the release check).

usage: ecc_torch.py EXPORT_DIR DATA.csv PREDICTIONS.jsonl
"""
import json, os, sys

import torch
from torch_geometric.loader import DataLoader

here = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, here)
sys.path.insert(0, os.path.join(here, "..", "..", "scripts", "bench"))
from ecc_reference import read_safetensors
from pyg_ecc import SeedEcc, load, to_graphs

export, data, predictions = sys.argv[1:4]
card = json.load(open(os.path.join(export, "model_card.json")))
a = card["architecture"]
assert a["aggregation"] == "mean" and a["readout"] == "max" and not a["edge_network_hidden"], a
edge_dim = card["input"].get("edge_dim", 3)
model = SeedEcc(len(card["objects"]), len(card["labels"]), dim=a["embedding"]["embedding_dim"],
                widths=a["ecc_widths"], fc=a["fc"], edge_dim=edge_dim)
state = {k: torch.tensor(v[1]).reshape(v[0])
         for k, v in read_safetensors(os.path.join(export, "model.safetensors")).items()}
model.load_state_dict(state)  # strict: every name and shape matches
model.eval()
vocab = {o: i for i, o in enumerate(card["objects"])}
labels = {l: i for i, l in enumerate(card["labels"])}
samples = load(data)
graphs = to_graphs(samples, vocab, labels, edge_dim)
with torch.no_grad():
    logits = model(next(iter(DataLoader(graphs, batch_size=len(graphs)))))
probs = torch.softmax(logits / card['temperature'], 1).tolist()
ours = [json.loads(l) for l in open(predictions)]
assert len(ours) == len(probs), f"{len(ours)} predictions for {len(probs)} graphs"
worst = 0.0
for o, p in zip(ours, probs):
    for label, i in labels.items():
        worst = max(worst, abs(o["probabilities"][label] - p[i]))
print("max abs diff vs PyG NNConv (SeedEcc):", worst)
sys.exit(0 if worst <= 1e-5 else 1)
