#!/usr/bin/env python3
"""An independent reference for hoi's GCN-GRU network, in plain Python (no numpy,
no torch), written from the definitions of PyTorch Geometric's GCNConv and
PyTorch's GRU rather than from hoi's code, and from the model card:

  star graph per (frame, robot): node 0 = the anchor, an edge anchor <-> each
      other detection with weight w(d);
  GCNConv(normalize=True, add_self_loops=True): X' = D^-1/2 (A + I) D^-1/2 X W^T + b,
      ReLU after every layer; the graph embedding is node 0's row (or the mean);
  torch.nn.GRU, gates stacked (r, z, n):
      r = s(W_ir x + b_ir + W_hr h + b_hr)    z = s(W_iz x + b_iz + W_hz h + b_hz)
      n = tanh(W_in x + b_in + r * (W_hn h + b_hn))    h = (1 - z) * n + z * h
  step input: own embedding ++ [seen] ++ pose ++ [pose seen] ++ (2+ robots,
      concat) every robot's embedding ++ [seen] in the card's `robots` order,
      the own robot's slot zeros, ++ a one-hot of the own robot;
  then fc1 ... on the last hidden state, softmax(logits / temperature).

usage: gcn_gru_reference.py EXPORT_DIR DATA.csv PREDICTIONS.jsonl
  PREDICTIONS.jsonl is `hoi infer --format jsonl` output; for each of its lines
  this prints {"sample", "frame", "robot", "probabilities": [...]} computed here.
"""
import csv
import json
import math
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from ecc_reference import linear, matrix, read_safetensors, relu  # noqa: E402


def sigmoid(v):
    return [1.0 / (1.0 + math.exp(-a)) for a in v]


def edge_weight(kind, sigma, d):
    if kind == "distance":
        return d
    if kind == "inverse":
        return 1.0 / max(d, 0.1)
    return math.exp(-(d * d) / (2.0 * sigma * sigma))


def gcn_embedding(nodes, a, t, vocab):
    """nodes: [(object, (x, y, z))] with the anchor first."""
    arch = a
    emb = matrix(t["emb.weight"])
    xs = []
    for obj, pos in nodes:
        x = list(emb[vocab[obj]])
        if arch["node_input"].find("position") >= 0:
            x += list(pos)
        xs.append(x)
    n = len(nodes)
    c = nodes[0][1]
    w = [edge_weight(arch["edge_weight"], arch["sigma"], math.dist(c, p)) for _, p in nodes[1:]]
    # A + I, symmetric star; degree = row sums.
    adj = [[0.0] * n for _ in range(n)]
    for i in range(n):
        adj[i][i] = 1.0
    for j in range(1, n):
        adj[0][j] = adj[j][0] = w[j - 1]
    deg = [sum(row) for row in adj]
    norm = [[adj[i][j] / math.sqrt(deg[i] * deg[j]) for j in range(n)] for i in range(n)]
    h = xs
    for layer in range(len(arch["gcn_widths"])):
        wt = matrix(t["convs.%d.lin.weight" % layer])
        b = t["convs.%d.bias" % layer][1]
        xw = [linear(wt, None, x) for x in h]
        h = [
            relu([sum(norm[i][j] * xw[j][o] for j in range(n)) + b[o] for o in range(len(b))])
            for i in range(n)
        ]
    if arch["graph_embedding"] == "centre":
        return h[0]
    return [sum(col) / n for col in zip(*h)]


def gru(steps, t, hidden):
    wih, whh = matrix(t["gru.weight_ih_l0"]), matrix(t["gru.weight_hh_l0"])
    bih, bhh = t["gru.bias_ih_l0"][1], t["gru.bias_hh_l0"][1]
    H = hidden
    h = [0.0] * H
    for x in steps:
        gi = linear(wih, bih, x)
        gh = linear(whh, bhh, h)
        r = sigmoid([gi[k] + gh[k] for k in range(H)])
        z = sigmoid([gi[H + k] + gh[H + k] for k in range(H)])
        n = [math.tanh(gi[2 * H + k] + r[k] * gh[2 * H + k]) for k in range(H)]
        h = [(1 - z[k]) * n[k] + z[k] * h[k] for k in range(H)]
    return h


def main():
    export, data, predictions = sys.argv[1:4]
    card = json.load(open(os.path.join(export, "model_card.json")))
    a = card["architecture"]
    t = read_safetensors(os.path.join(export, "model.safetensors"))
    vocab = {o: i for i, o in enumerate(card["objects"])}
    robots = a["robots"]
    anchor = card["input"]["anchor"]
    # (sample, frame, robot) -> (nodes with the anchor first, pose or None)
    views = {}
    with open(data, newline="") as f:
        rows = csv.DictReader(f)
        pose_cols = sorted(
            (c for c in rows.fieldnames if c.startswith("pose_")), key=lambda c: int(c[5:])
        )
        for r in rows:
            key = (r["sample"], int(r["frame"]), r["robot"])
            nodes, pose = views.setdefault(key, ([], None))
            node = (r["object"], (float(r["x"]), float(r["y"]), float(r["z"])))
            if r["object"] == anchor:
                nodes.insert(0, node)
                if pose_cols and r[pose_cols[0]] != "":
                    pose = [float(r[c]) for c in pose_cols]
                views[key] = (nodes, pose)
            else:
                nodes.append(node)
    E = a["gcn_widths"][-1]
    P = a["pose_dim"]
    for line in open(predictions):
        p = json.loads(line)
        sample, frame, own = p["sample"], p["frame"], p["robot"]
        steps = []
        for s in range(a["steps"]):
            f = frame - (a["steps"] - 1 - s) * a["stride_frames"]

            def view(robot):
                v = views.get((sample, f, robot)) if f >= 0 else None
                return v if v is not None and v[0] and v[0][0][0] == anchor else None

            # The own robot's view and pose first.
            v = view(own)
            x = gcn_embedding(v[0], a, t, vocab) if v else [0.0] * E
            x.append(1.0 if v else 0.0)
            if P > 0:
                pose = v[1] if v else None
                x += pose if pose else [0.0] * P
                x.append(1.0 if pose else 0.0)
            if len(robots) > 1:
                if a["fusion"] != "concat" or a["robot_slots"] != "fixed":
                    raise SystemExit("this reference implements concat fusion with fixed robot slots")
                # Every robot in its fixed slot, the own one's empty, then who is looking.
                for robot in robots:
                    v = view(robot) if robot != own else None
                    x += gcn_embedding(v[0], a, t, vocab) if v else [0.0] * E
                    x.append(1.0 if v else 0.0)
                x += [1.0 if robot == own else 0.0 for robot in robots]
            steps.append(x)
        h = gru(steps, t, a["gru_hidden"])
        k = 1
        while "fc%d.weight" % k in t:
            h = linear(matrix(t["fc%d.weight" % k]), t["fc%d.bias" % k][1], h)
            if "fc%d.weight" % (k + 1) in t:
                h = relu(h)
            k += 1
        h = [v / card.get("temperature", 1.0) for v in h]
        m = max(h)
        e = [math.exp(v - m) for v in h]
        s = sum(e)
        print(json.dumps({"sample": sample, "frame": frame, "robot": own,
                          "probabilities": [v / s for v in e]}))


if __name__ == "__main__":
    main()
