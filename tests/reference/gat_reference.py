#!/usr/bin/env python3
"""An independent reference for hoi's GATv2 network, in plain Python (no numpy, no
torch), written from PyTorch Geometric's definition of GATv2Conv rather than from
hoi's code:

  GATv2Conv(in, C, heads=H, concat=True, edge_dim=K, add_self_loops=False,
            share_weights=False, bias=True, dropout=0):
      x_l = lin_l(x), x_r = lin_r(x)                      (both [N, H*C], with bias)
      for an edge j -> i:  m = x_l[j] + x_r[i] + lin_edge(e_ji)   (lin_edge: no bias)
      e_ij,h = sum_c att[0, h, c] * LeakyReLU(m_h,c, negative_slope)
      alpha_ij,h = softmax over the edges j -> i of e_ij,h
      x_i' = concat_h sum_j alpha_ij,h * x_l[j]_h + bias
  followed by ReLU after every layer, global max pool over the nodes, then the
  head fc1 -> ReLU -> ... -> fcK (no activation after the last).

Graphs: one per `sample` of the CSV, nodes in row order, node input
emb.weight[index of the object in the card's `objects`]; edges every ordered pair
(src, dst) including src == dst (the self loops are in the graph, not added by the
layer); edge_attr = pos[src] - pos[dst], and with input.edge_dim 4 also
|pos[src] - pos[dst]|.

It loads the weights `hoi export` writes (safetensors, PyTorch names and [out, in]
shapes: emb.weight, convs.{l}.lin_l.weight/.bias, convs.{l}.lin_r.weight/.bias,
convs.{l}.lin_edge.weight, convs.{l}.att, convs.{l}.bias, fc{i}.weight/.bias).

usage: gat_reference.py EXPORT_DIR DATA.csv   -> one JSON line per graph: sample, logits
"""
import csv
import json
import math
import os
import sys
from collections import OrderedDict

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from ecc_reference import linear, matrix, read_safetensors, relu  # noqa: E402


def edge_features(pi, pj, edge_dim):
    """The attribute of the edge j -> i: pos[src] - pos[dst] (+ the distance)."""
    d = [pj[k] - pi[k] for k in range(3)]
    if edge_dim == 4:
        d.append(math.sqrt(sum(v * v for v in d)))
    elif edge_dim != 3:
        raise SystemExit("gat_reference: edge_dim %r, expected 3 or 4" % edge_dim)
    return d


def gatv2_layer(t, l, heads, width, slope, x, pos, edge_dim):
    lin_l = matrix(t["convs.%d.lin_l.weight" % l])  # [H*C, in]
    lin_r = matrix(t["convs.%d.lin_r.weight" % l])
    b_l = t["convs.%d.lin_l.bias" % l][1]
    b_r = t["convs.%d.lin_r.bias" % l][1]
    lin_e = matrix(t["convs.%d.lin_edge.weight" % l])  # [H*C, K]
    att = t["convs.%d.att" % l][1]  # [1, H, C] flat: att[h*C + c]
    bias = t["convs.%d.bias" % l][1]
    hc = heads * width
    assert len(lin_l) == hc and len(att) == hc and len(bias) == hc, (len(lin_l), len(att), hc)
    xl = [linear(lin_l, b_l, v) for v in x]
    xr = [linear(lin_r, b_r, v) for v in x]
    n = len(x)
    out = []
    for i in range(n):
        # scores[j][h] for every edge j -> i (every j, i itself included)
        scores = []
        for j in range(n):
            e = linear(lin_e, None, edge_features(pos[i], pos[j], edge_dim))
            s = []
            for h in range(heads):
                acc = 0.0
                for c in range(width):
                    k = h * width + c
                    m = xl[j][k] + xr[i][k] + e[k]
                    acc += att[k] * (m if m > 0 else slope * m)
                s.append(acc)
            scores.append(s)
        y = [0.0] * hc
        for h in range(heads):
            top = max(scores[j][h] for j in range(n))
            w = [math.exp(scores[j][h] - top) for j in range(n)]
            z = sum(w)
            for j in range(n):
                a = w[j] / z
                for c in range(width):
                    k = h * width + c
                    y[k] += a * xl[j][k]
        out.append(relu([y[k] + bias[k] for k in range(hc)]))
    return out


def main():
    export_dir, data_path = sys.argv[1], sys.argv[2]
    card = json.load(open(os.path.join(export_dir, "model_card.json")))
    t = read_safetensors(os.path.join(export_dir, card.get("weights", "model.safetensors")))
    arch = card["architecture"]
    assert card.get("model", "gat") == "gat", card.get("model")
    assert arch["readout"] == "max", arch["readout"]
    heads, slope = arch["heads"], arch["negative_slope"]
    edge_dim = card["input"]["edge_dim"]
    vocab = {name: i for i, name in enumerate(card["objects"])}
    emb = matrix(t["emb.weight"])
    samples = OrderedDict()
    with open(data_path, newline="") as f:
        for row in csv.DictReader(f):
            samples.setdefault(row["sample"], []).append(
                (row["object"], float(row["x"]), float(row["y"]), float(row["z"]))
            )
    for sample, nodes in samples.items():
        x = [list(emb[vocab[o]]) for o, *_ in nodes]
        pos = [p for _, *p in nodes]
        for l, width in enumerate(arch["gat_widths"]):
            x = gatv2_layer(t, l, heads, width, slope, x, pos, edge_dim)
        h = [max(v[o] for v in x) for o in range(len(x[0]))]
        k = 1
        while "fc%d.weight" % (k + 1) in t:
            h = relu(linear(matrix(t["fc%d.weight" % k]), t["fc%d.bias" % k][1], h))
            k += 1
        logits = linear(matrix(t["fc%d.weight" % k]), t["fc%d.bias" % k][1], h)
        print(json.dumps({"sample": sample, "logits": logits}))


if __name__ == "__main__":
    main()
