#!/usr/bin/env python3
"""An independent reference for hoi's ECC network, in plain Python (no numpy, no
torch), written from PyTorch Geometric's definitions rather than from hoi's code:

  NNConv(aggr="mean", root_weight=True):
      x_i' = lin(x_i) + mean_{j: (j -> i)} x_j @ nn(edge_attr_ji).view(in, out) + bias
  followed by ReLU after every layer, global_max_pool, fc1 -> ReLU -> fc2.

It materialises one in x out matrix per edge, exactly as NNConv does, loading the
weights that `hoi export` writes (safetensors, PyTorch names and [out, in] shapes).

usage: ecc_reference.py EXPORT_DIR DATA.csv   -> one JSON line per graph: sample, logits
"""
import csv
import json
import math
import struct
import sys
from collections import OrderedDict


def read_safetensors(path):
    with open(path, "rb") as f:
        blob = f.read()
    (n,) = struct.unpack("<Q", blob[:8])
    header = json.loads(blob[8 : 8 + n])
    data = blob[8 + n :]
    tensors = {}
    for name, info in header.items():
        if name == "__metadata__":
            continue
        assert info["dtype"] == "F32", info
        a, b = info["data_offsets"]
        flat = list(struct.unpack("<%df" % ((b - a) // 4), data[a:b]))
        tensors[name] = (info["shape"], flat)
    return tensors


def matrix(t):
    shape, flat = t
    r, c = shape
    return [flat[i * c : (i + 1) * c] for i in range(r)]


def linear(w, b, x):
    # PyTorch: y = x @ W^T + b, W is [out, in]
    return [sum(wi * xi for wi, xi in zip(row, x)) + (b[o] if b else 0.0) for o, row in enumerate(w)]


def relu(v):
    return [max(0.0, a) for a in v]


def main():
    export_dir, data_path = sys.argv[1], sys.argv[2]
    card = json.load(open(export_dir + "/model_card.json"))
    t = read_safetensors(export_dir + "/model.safetensors")
    arch = card["architecture"]
    assert arch["aggregation"] == "mean" and arch["readout"] == "max" and not arch["edge_network_hidden"]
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
        n = len(nodes)
        for l, width in enumerate(arch["ecc_widths"]):
            din = len(x[0])
            nn_w = matrix(t["convs.%d.nn.weight" % l])  # [in*out, 3]
            nn_b = t["convs.%d.nn.bias" % l][1]
            root = matrix(t["convs.%d.lin.weight" % l])  # [out, in]
            bias = t["convs.%d.bias" % l][1]
            out = []
            for i in range(n):
                acc = [0.0] * width
                deg = 0
                for j in range(n):
                    if j == i:
                        continue
                    attr = [pos[j][k] - pos[i][k] for k in range(3)]  # pos[src] - pos[dst]
                    theta = linear(nn_w, nn_b, attr)  # in*out values, viewed [in, out]
                    for c in range(din):
                        xc = x[j][c]
                        base = c * width
                        for o in range(width):
                            acc[o] += xc * theta[base + o]
                    deg += 1
                if deg:
                    acc = [a / deg for a in acc]
                r = linear(root, None, x[i])
                out.append(relu([acc[o] + r[o] + bias[o] for o in range(width)]))
            x = out
        h = [max(x[i][o] for i in range(n)) for o in range(len(x[0]))]
        k = 1
        while "fc%d.weight" % (k + 1) in t:
            h = relu(linear(matrix(t["fc%d.weight" % k]), t["fc%d.bias" % k][1], h))
            k += 1
        logits = linear(matrix(t["fc%d.weight" % k]), t["fc%d.bias" % k][1], h)
        print(json.dumps({"sample": sample, "logits": logits}))


if __name__ == "__main__":
    main()
