#!/usr/bin/env python3
"""Loads a `hoi export` of a GATv2 run (`model = "gat"`) into a real PyTorch
Geometric model (nn.Embedding, a ModuleList of GATv2Conv, fc1..fcK; strict
load_state_dict, so every exported name and shape must be PyG's) and compares its
softmax with `hoi infer --format jsonl` output on the same file. Exits 1 when any
probability differs by more than 1e-5. Needs torch and torch_geometric; CI runs
the plain-Python gat_reference.py instead (see scripts/parity-torch.sh, the
release check).

Graphs as in gat_reference.py: every ordered pair of nodes including the self
loops, edge_attr = pos[src] - pos[dst] (+ |pos[src] - pos[dst]| when
input.edge_dim is 4), GATv2Conv(add_self_loops=False) so the layer adds none.

usage: gat_torch.py EXPORT_DIR DATA.csv PREDICTIONS.jsonl
"""
import json
import os
import sys
from collections import OrderedDict

import csv
import torch
import torch.nn as nn
import torch.nn.functional as F
from torch_geometric.data import Data
from torch_geometric.loader import DataLoader
from torch_geometric.nn import GATv2Conv, global_max_pool

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from ecc_reference import read_safetensors  # noqa: E402


class GatNet(nn.Module):
    """The exported network under the export's names: emb, convs.{l}, fc{i}."""

    def __init__(self, vocab, classes, dim, heads, widths, fc, edge_dim, slope):
        super().__init__()
        self.emb = nn.Embedding(vocab, dim)
        self.convs = nn.ModuleList()
        d = dim
        for w in widths:
            self.convs.append(GATv2Conv(d, w, heads=heads, concat=True, edge_dim=edge_dim,
                                        add_self_loops=False, negative_slope=slope,
                                        share_weights=False, bias=True, dropout=0.0))
            d = heads * w
        self.n_fc = len(fc) + 1
        for i, w in enumerate(list(fc) + [classes]):
            setattr(self, "fc%d" % (i + 1), nn.Linear(d, w))
            d = w

    def forward(self, b):
        x = self.emb(b.ids)
        for c in self.convs:
            x = F.relu(c(x, b.edge_index, b.edge_attr))
        x = global_max_pool(x, b.batch)
        for i in range(1, self.n_fc):
            x = F.relu(getattr(self, "fc%d" % i)(x))
        return getattr(self, "fc%d" % self.n_fc)(x)


def graphs_of(path, vocab, edge_dim):
    samples = OrderedDict()
    with open(path, newline="") as f:
        for row in csv.DictReader(f):
            samples.setdefault(row["sample"], []).append(
                (row["object"], float(row["x"]), float(row["y"]), float(row["z"])))
    out = []
    for name, nodes in samples.items():
        n = len(nodes)
        pos = torch.tensor([p for _, *p in nodes], dtype=torch.float)
        src = torch.arange(n).repeat_interleave(n)  # every ordered pair, self loops included
        dst = torch.arange(n).repeat(n)
        attr = pos[src] - pos[dst]
        if edge_dim == 4:
            attr = torch.cat([attr, attr.norm(dim=1, keepdim=True)], 1)
        elif edge_dim != 3:
            raise SystemExit("gat_torch: edge_dim %r, expected 3 or 4" % edge_dim)
        out.append(Data(ids=torch.tensor([vocab[o] for o, *_ in nodes]),
                        edge_index=torch.stack([src, dst]), edge_attr=attr, num_nodes=n))
    return list(samples), out


def main():
    export, data, predictions = sys.argv[1:4]
    card = json.load(open(os.path.join(export, "model_card.json")))
    a = card["architecture"]
    assert a["readout"] == "max", a["readout"]
    edge_dim = card["input"]["edge_dim"]
    model = GatNet(len(card["objects"]), len(card["labels"]), a["embedding"]["embedding_dim"],
                   a["heads"], a["gat_widths"], a["fc"], edge_dim, a["negative_slope"])
    state = {k: torch.tensor(v[1]).reshape(v[0])
             for k, v in read_safetensors(os.path.join(export, card.get("weights", "model.safetensors"))).items()}
    model.load_state_dict(state)  # strict: every name and shape matches
    model.eval()
    vocab = {o: i for i, o in enumerate(card["objects"])}
    labels = {l: i for i, l in enumerate(card["labels"])}
    names, graphs = graphs_of(data, vocab, edge_dim)
    with torch.no_grad():
        logits = model(next(iter(DataLoader(graphs, batch_size=len(graphs)))))
    probs = torch.softmax(logits / card.get("temperature", 1.0), 1).tolist()
    ours = [json.loads(l) for l in open(predictions)]
    assert len(ours) == len(probs), f"{len(ours)} predictions for {len(probs)} graphs"
    by_sample = dict(zip(names, probs))
    worst = 0.0
    for o in ours:
        p = by_sample[o["sample"]]
        for label, i in labels.items():
            worst = max(worst, abs(o["probabilities"][label] - p[i]))
    print("max abs diff vs PyG GATv2Conv:", worst)
    sys.exit(0 if worst <= 1e-5 else 1)


if __name__ == "__main__":
    main()
