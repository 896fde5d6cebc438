#!/usr/bin/env python3
"""The homecare seed's ECC network written the way the seed writes it, in PyTorch
Geometric: hoi's reference for what a PyG user runs.

  node input   x = emb(class of the object)                  (nn.Embedding, 300-d)
  layer l      NNConv(d, w, nn=Linear(3, d*w), aggr="mean", root_weight=True):
               x_i' = lin(x_i) + mean_{j -> i} x_j @ nn(e_ji).view(d, w) + bias, then ReLU
  graph        every ordered pair (src, dst), src != dst; e = pos[src] - pos[dst]
  readout      global_max_pool, then fc1 -> ReLU -> ... -> fcK (logits)

NNConv builds one d x w matrix per edge: that is the cost this file measures.
The parameter names are those `hoi export` writes (emb.weight, convs.{l}.nn.weight,
convs.{l}.nn.bias, convs.{l}.lin.weight, convs.{l}.bias, fc{i}.weight, fc{i}.bias),
so tests/reference/ecc_torch.py loads an export into `SeedEcc` with a strict
load_state_dict.

Benchmark mode trains as `hoi bench` does: the first --train graphs of the file
(in file order) train, the rest are the test set; batch --batch, Adam 1e-3, cross
entropy, reshuffled every epoch. It prints one JSON line (see common.py) that
`hoi bench --compare` reads.

usage: pyg_ecc.py DATA.csv [--train 4000] [--epochs 3] [--batch 1000] [--threads 2] [--seed 0]
"""
import argparse
import json
import os
import sys
import time

import torch
import torch.nn as nn
import torch.nn.functional as F
from torch_geometric.data import Data
from torch_geometric.loader import DataLoader
from torch_geometric.nn import NNConv, global_max_pool

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import common  # noqa: E402
from common import load  # noqa: E402,F401  (tests/reference/ecc_torch.py imports it from here)


def to_graphs(samples, vocab, labels, edge_dim=3):
    """One PyG Data per sample: ids (class indices), edge_index over every ordered
    pair src != dst, edge_attr pos[src] - pos[dst] (and its length with edge_dim 4),
    y when the sample has a label in `labels`."""
    graphs = []
    for s in samples:
        n = len(s["nodes"])
        pos = torch.tensor([p for _, *p in s["nodes"]], dtype=torch.float)
        pairs = [(a, b) for a in range(n) for b in range(n) if a != b]
        ei = torch.tensor(pairs, dtype=torch.long).t().reshape(2, -1)
        attr = pos[ei[0]] - pos[ei[1]]
        if edge_dim == 4:
            attr = torch.cat([attr, attr.norm(dim=1, keepdim=True)], 1)
        g = Data(ids=torch.tensor([vocab[o] for o, *_ in s["nodes"]], dtype=torch.long),
                 edge_index=ei, edge_attr=attr, num_nodes=n)
        if s.get("label") in labels:
            g.y = torch.tensor([labels[s["label"]]])
        graphs.append(g)
    return graphs


class SeedEcc(nn.Module):
    def __init__(self, vocab, classes, dim=300, widths=(32, 48, 64, 128), fc=(64,), edge_dim=3):
        super().__init__()
        self.emb = nn.Embedding(vocab, dim)
        self.convs = nn.ModuleList()
        d = dim
        for w in widths:
            self.convs.append(NNConv(d, w, nn.Linear(edge_dim, d * w), aggr="mean", root_weight=True))
            d = w
        self.head = len(fc) + 1
        for i, w in enumerate(list(fc) + [classes]):
            setattr(self, f"fc{i + 1}", nn.Linear(d, w))
            d = w

    def forward(self, b):
        x = self.emb(b.ids)
        for conv in self.convs:
            x = F.relu(conv(x, b.edge_index, b.edge_attr))
        x = global_max_pool(x, b.batch)
        for i in range(1, self.head):
            x = F.relu(getattr(self, f"fc{i}")(x))
        return getattr(self, f"fc{self.head}")(x)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("data")
    ap.add_argument("--train", type=int, default=4000)
    ap.add_argument("--epochs", type=int, default=3)
    ap.add_argument("--batch", type=int, default=1000)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--calls", type=int, default=500, help="single-graph inference calls to time")
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args()
    torch.set_num_threads(a.threads)
    torch.manual_seed(a.seed)
    samples = common.load(a.data)
    vocab, labels = common.vocabulary(samples)
    graphs = to_graphs(samples, vocab, labels)
    train, test = graphs[: a.train], graphs[a.train:]
    model = SeedEcc(len(vocab), len(labels))
    opt = torch.optim.Adam(model.parameters(), lr=1e-3)
    loader = DataLoader(train, batch_size=a.batch, shuffle=True,
                        generator=torch.Generator().manual_seed(a.seed))
    epoch_s = []
    for _ in range(a.epochs):
        t0 = time.perf_counter()
        model.train()
        for b in loader:
            opt.zero_grad()
            F.cross_entropy(model(b), b.y).backward()
            opt.step()
        epoch_s.append(time.perf_counter() - t0)
    model.eval()
    with torch.no_grad():
        big = next(iter(DataLoader(test, batch_size=len(test))))
        test_acc = float((model(big).argmax(1) == big.y).float().mean())
        lat = []
        for b in DataLoader(test[: a.calls], batch_size=1):
            t = time.perf_counter()
            torch.softmax(model(b), 1)
            lat.append((time.perf_counter() - t) * 1e6)
        t = time.perf_counter()
        for _ in range(3):
            torch.softmax(model(big), 1)
        gps = 3 * len(test) / (time.perf_counter() - t)
    print(json.dumps(common.line("pyg", torch.__version__, a, len(train), len(test), epoch_s,
                                 test_acc, lat, gps)))


if __name__ == "__main__":
    main()
