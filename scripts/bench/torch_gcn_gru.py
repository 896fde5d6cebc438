#!/usr/bin/env python3
"""The GCN-GRU of a `hoi export` written the fast way in PyTorch, for `scripts/bench-gcn-gru.sh`:
the star graphs of a batch's views in one dense batched GCN (a view's normalised adjacency
is a (m+1) × (m+1) matrix, so every layer is one `bmm`; the last layer computes the centre
row only, as the readout needs nothing else), each distinct view embedded once per batch and
gathered into the windows' step inputs, `torch.nn.GRU` over the steps, one Linear.

It loads the export (weights and card), checks that its probabilities equal
`hoi infer --format jsonl` on every window infer answers to 1e-5, then trains from those
weights with Adam (lr 1e-3), batch 64, on the windows `hoi train` trains on (per sequence,
ends f ≥ first + (steps − 1)·stride with (f − first − (steps − 1)·stride) a multiple of
`--every`, once per robot; `Sequences::windows`), and prints one JSON line: windows/s and
seconds per epoch. Concat fusion with fixed robot slots, `distance` edge weights, centre
readout and node positions (configs/gcn_gru.toml) only.

What was tried, and kept where faster (3 epochs of the 8535 windows of `scripts/bench-gcn-gru.sh`,
2 threads, 2026-12-24 13:50-14:00 UTC on the 2-core AVX2 machine, one run each; `bash
scripts/benchmarks.sh` measures every alternative again in its sitting):
  - Adam: `fused=True` 2.16 s an epoch against the default foreach 2.53 s: fused kept (--adam).
    In the benchmarks.sh sitting of 14:04 the order swapped (foreach 2.98 s, fused 3.35 s): the
    two are within this shared machine's drift, which is why that script measures both and
    BENCHMARKS.md quotes the ratio to the faster.
  - the GRU's input projection per view slot (each slot's block of W_ih meets the views once,
    a step's input gates the sum of the rows its slots pick; a hand-written recurrence):
    3.04-3.27 s an epoch, frame 1 620 µs against 1 004: `torch.nn.GRU` on the concatenated
    input kept (--gru). A shuffled batch of 64 windows shares few views (windows of one frame
    and robot set rarely meet), so there is little to project once, and nn.GRU's recurrence
    is one C++ call.
  - `torch.compile` (dynamic shapes): first epoch 22.6 s, later ones 5.47 s: eager kept.
  - padding: every view is padded to the largest view of the file; a shuffled batch of 64
    windows embeds some 1 300 views, which reach that size anyway.

usage: torch_gcn_gru.py EXPORT_DIR DATA.csv WINDOWS.jsonl [--epochs 3] [--batch 64] [--threads 2]
"""
import argparse
import csv
import json
import os
import random
import resource
import statistics
import sys
import time

import torch
import torch.nn as nn
import torch.nn.functional as F

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..", "tests", "reference"))
from ecc_reference import read_safetensors  # noqa: E402


class DenseGcnGru(nn.Module):
    def __init__(self, t, a, classes):
        super().__init__()
        self.emb = nn.Embedding.from_pretrained(t["emb.weight"].clone(), freeze=False)
        self.convs = nn.ModuleList()
        for l, w in enumerate(a["gcn_widths"]):
            lin = nn.Linear(t[f"convs.{l}.lin.weight"].shape[1], w)
            lin.weight.data = t[f"convs.{l}.lin.weight"].clone()
            lin.bias.data = t[f"convs.{l}.bias"].clone()
            self.convs.append(lin)
        self.gru = nn.GRU(a["step_input_width"], a["gru_hidden"], batch_first=True)
        self.gru.load_state_dict({k[4:]: v.clone() for k, v in t.items() if k.startswith("gru.")})
        self.fc = nn.Linear(*t["fc1.weight"].shape[::-1])
        self.fc.weight.data, self.fc.bias.data = t["fc1.weight"].clone(), t["fc1.bias"].clone()
        self.robots, self.pose_dim, self.classes = len(a["robots"]), a["pose_dim"], classes
        self.per_slot = False

    def embed(self, ids, pos, w, mask):
        """Views [V, M+1] (centre first; mask marks real nodes), edge weights w [V, M] → [V, E]."""
        x = torch.cat([self.emb(ids), pos], 2) * mask[..., None]
        w = w * mask[:, 1:]
        d0 = 1.0 + w.sum(1, keepdim=True)                       # the centre's degree (self loop 1)
        dj = 1.0 + w                                             # each leaf's
        c = w / torch.sqrt(d0 * dj)                              # centre ↔ leaf, both ways
        for i, lin in enumerate(self.convs):
            y = F.linear(x, lin.weight)                          # x W; the bias after the sum, as GCNConv
            centre = y[:, 0] / d0 + torch.einsum("vj,vjo->vo", c, y[:, 1:])
            if i + 1 == len(self.convs):
                return F.relu(centre + lin.bias)
            leaves = y[:, 1:] / dj[..., None] + c[..., None] * y[:, :1]
            x = F.relu(torch.cat([centre[:, None], leaves], 1) + lin.bias) * mask[..., None]

    def forward(self, views, idx, pose, pose_flag, onehot):
        """idx [B, T, 1+R]: view rows (-1 = none) for the own view and each robot slot."""
        used, inverse = torch.unique(idx[idx >= 0], return_inverse=True)
        e = self.embed(*(v[used] for v in views))
        table = torch.cat([torch.zeros(1, e.shape[1]), e])        # row 0: no view
        slot = torch.zeros_like(idx)
        slot[idx >= 0] = inverse + 1
        return self.temporal(table, slot, pose, pose_flag, onehot)

    def temporal(self, table, slot, pose, pose_flag, onehot):
        """Embeddings `table` (row 0: no view), slot [B, T, 1+R] rows of it → logits."""
        g = table[slot]                                           # [B, T, 1+R, E]
        seen = (slot > 0).float()[..., None]
        parts = [g[:, :, 0], seen[:, :, 0]]
        if self.pose_dim > 0:
            parts += [pose, pose_flag[..., None]]
        if self.robots > 1:
            for r in range(self.robots):
                parts += [g[:, :, 1 + r], seen[:, :, 1 + r]]
            parts.append(onehot[:, None].expand(-1, slot.shape[1], -1))
        if not self.per_slot:
            out, _ = self.gru(torch.cat(parts, 2))
            return self.fc(out[:, -1])
        return self.fc(self.gru_per_slot(table, slot, parts))

    def gru_per_slot(self, table, slot, parts):
        """--gru per-slot: the GRU's input projection W_ih·x split by the
        blocks of x. Each view slot's block meets the view table once
        (table @ W_slot, row 0 the "no view" zero), and a step's input gates
        are the rows its slots pick, summed, plus the pose and one-hot
        blocks; then the recurrence, PyTorch's gate order (r, z, n)."""
        w_ih, w_hh = self.gru.weight_ih_l0, self.gru.weight_hh_l0
        b_ih, b_hh = self.gru.bias_ih_l0, self.gru.bias_hh_l0
        # Only the rows the slots pick (a frame's answers use a few of a
        # whole recording's cached views); `none` marks the "no view" row.
        used, slot = torch.unique(slot, return_inverse=True)
        table, none = table[used], (used == 0)[:, None]
        e = table.shape[1]
        gi = b_ih
        col = 0
        slots = [0] + ([1 + r for r in range(self.robots)] if self.robots > 1 else [])
        for k, s in enumerate(slots):
            w = w_ih[:, col : col + e + 1]                        # the view's E columns, then its seen flag
            proj = (table @ w[:, :e].T + w[:, e]).masked_fill(none, 0.0)  # no view: seen 0 too
            gi = gi + proj[slot[:, :, s]]
            col += e + 1
            if k == 0 and self.pose_dim > 0:                       # the pose block follows the own view
                pose, flag = parts[2], parts[3]
                gi = gi + F.linear(torch.cat([pose, flag], 2), w_ih[:, col : col + self.pose_dim + 1])
                col += self.pose_dim + 1
        if self.robots > 1:
            gi = gi + F.linear(parts[-1], w_ih[:, col:])
        h = torch.zeros(slot.shape[0], w_hh.shape[1])
        for t in range(slot.shape[1]):
            ir, iz, i_n = gi[:, t].chunk(3, 1)
            hr, hz, h_n = F.linear(h, w_hh, b_hh).chunk(3, 1)
            r, z = torch.sigmoid(ir + hr), torch.sigmoid(iz + hz)
            h = (1 - z) * torch.tanh(i_n + r * h_n) + z * h
        return h


def load_views(data, card, a):
    vocab = {o: i for i, o in enumerate(card["objects"])}
    anchor = card["input"]["anchor"]
    raw, labels = {}, {}
    for r in csv.DictReader(open(data)):
        labels[r["sample"]] = r["label"]
        nodes, pose = raw.setdefault((r["sample"], int(r["frame"]), r["robot"]), ([], [None]))
        node = (vocab[r["object"]], [float(r["x"]), float(r["y"]), float(r["z"])])
        if r["object"] == anchor:
            nodes.insert(0, node)
            if r.get("pose_0"):
                pose[0] = [float(r[f"pose_{i}"]) for i in range(a["pose_dim"])]
        else:
            nodes.append(node)
    keys = list(raw)
    m = max(len(raw[k][0]) for k in keys)
    ids, pos, w, mask = (torch.zeros(len(keys), m, dtype=torch.long), torch.zeros(len(keys), m, 3),
                         torch.zeros(len(keys), m - 1), torch.zeros(len(keys), m))
    for i, k in enumerate(keys):
        nodes = raw[k][0]
        ids[i, : len(nodes)] = torch.tensor([c for c, _ in nodes])
        p = torch.tensor([q for _, q in nodes])
        pos[i, : len(nodes)] = p
        w[i, : len(nodes) - 1] = torch.linalg.norm(p[1:] - p[0], dim=1)
        mask[i, : len(nodes)] = 1
    rows = {k: i for i, k in enumerate(keys)}
    poses = {k: raw[k][1][0] for k in keys}
    return (ids, pos, w, mask), rows, poses, labels


def windows(lines, a, rows, poses):
    robots, steps, stride = a["robots"], a["steps"], a["stride_frames"]
    idx = torch.full((len(lines), steps, 1 + len(robots)), -1, dtype=torch.long)
    pose = torch.zeros(len(lines), steps, max(a["pose_dim"], 1))[:, :, : a["pose_dim"]]
    flag = torch.zeros(len(lines), steps)
    onehot = torch.zeros(len(lines), len(robots))
    for b, p in enumerate(lines):
        onehot[b, robots.index(p["robot"])] = 1
        for s in range(steps):
            f = p["frame"] - (steps - 1 - s) * stride
            if f < 0:
                continue
            own = (p["sample"], f, p["robot"])
            if own in rows:
                idx[b, s, 0] = rows[own]
                if a["pose_dim"] > 0 and poses[own] is not None:
                    pose[b, s], flag[b, s] = torch.tensor(poses[own]), 1
            for r, rb in enumerate(robots):
                k = (p["sample"], f, rb)
                if rb != p["robot"] and k in rows:
                    idx[b, s, 1 + r] = rows[k]
    return idx, pose, flag, onehot


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("export")
    ap.add_argument("data")
    ap.add_argument("windows")
    ap.add_argument("--epochs", type=int, default=3)
    ap.add_argument("--batch", type=int, default=64)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--every", type=int, default=10, help="sequence.every of the run")
    ap.add_argument("--gru", choices=["nn", "per-slot"], default="nn",
                    help="torch.nn.GRU on the concatenated step input, or the input projection per view slot")
    ap.add_argument("--adam", choices=["foreach", "fused"], default="fused")
    ap.add_argument("--compile", action="store_true", help="train through torch.compile (dynamic shapes)")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    random.seed(0)
    card = json.load(open(os.path.join(args.export, "model_card.json")))
    a = card["architecture"]
    assert a["fusion"] == "concat" and a["robot_slots"] == "fixed", "concat fusion with fixed robot slots only"
    t = {k: torch.tensor(v[1]).reshape(v[0]) for k, v in read_safetensors(os.path.join(args.export, "model.safetensors")).items()}
    net = DenseGcnGru(t, a, card["labels"])
    net.per_slot = args.gru == "per-slot"
    views, rows, poses, labels = load_views(args.data, card, a)
    lines = [json.loads(l) for l in open(args.windows)]
    idx, pose, flag, onehot = windows(lines, a, rows, poses)
    with torch.no_grad():
        probs = torch.softmax(net(views, idx, pose, flag, onehot) / card["temperature"], 1)
    ours = torch.tensor([[p["probabilities"][l] for l in card["labels"]] for p in lines])
    worst = float((probs - ours).abs().max())
    assert worst <= 1e-5, f"not the exported network: max abs diff {worst} vs hoi infer"
    with torch.no_grad():
        logits = net(views, idx, pose, flag, onehot)
    frame_us, answers = frame_latency(net, views, rows, lines, (idx, pose, flag, onehot), logits)
    span = (a["steps"] - 1) * a["stride_frames"]
    frames = {}
    for sample, f, _ in rows:
        frames.setdefault(sample, set()).add(f)
    train = [{"sample": q, "frame": f, "robot": rb}
             for q, fs in frames.items() for f in sorted(fs)
             if f >= min(fs) + span and (f - min(fs) - span) % args.every == 0
             for rb in a["robots"]]
    idx, pose, flag, onehot = windows(train, a, rows, poses)
    y = torch.tensor([card["labels"].index(labels[p["sample"]]) for p in train])
    opt = torch.optim.Adam(net.parameters(), lr=1e-3, fused=args.adam == "fused")
    step = torch.compile(net, dynamic=True) if args.compile else net
    order = list(range(len(train)))
    epoch_s = []
    t0 = time.perf_counter()
    for _ in range(args.epochs):
        te = time.perf_counter()
        random.shuffle(order)
        for i in range(0, len(order), args.batch):
            b = torch.tensor(order[i : i + args.batch])
            opt.zero_grad()
            loss = F.cross_entropy(step(views, idx[b], pose[b], flag[b], onehot[b]), y[b])
            loss.backward()
            opt.step()
        epoch_s.append(time.perf_counter() - te)
    train_s = time.perf_counter() - t0
    print(json.dumps({"impl": "torch-dense-gcn-gru", "torch": torch.__version__, "windows": len(train),
                      "gru": args.gru, "adam": args.adam, "compile": args.compile,
                      "first_epoch_s": round(epoch_s[0], 3),
                      "later_epochs_median_s": round(statistics.median(epoch_s[1:]), 3) if len(epoch_s) > 1 else None,
                      "epochs": args.epochs, "batch": args.batch, "threads": args.threads,
                      "parity_max_abs_diff": worst, "train_s": round(train_s, 3),
                      "train_epoch_s": round(train_s / args.epochs, 3),
                      "train_windows_per_s": round(len(train) * args.epochs / train_s),
                      "frames_answered": len(frame_us), "answers_per_frame": round(answers / len(frame_us), 2),
                      "frame_us_p50": round(statistics.median(frame_us), 1),
                      "frame_us_p99": round(sorted(frame_us)[int(0.99 * (len(frame_us) - 1))], 1),
                      "peak_rss_mb": round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0, 1)}))


def frame_latency(net, views, rows, lines, inputs, logits, limit=3000):
    """Per-frame latency as `hoi bench --case gcn-gru` times hoi's tracker, the
    fast way: frame by frame in time order, the frame's views embedded once and
    kept for the frames after, then every robot answering it (the windows `hoi
    infer` answered) through the GRU and head in one batch. Timed for the first
    `limit` frames with an answer, each answer held to the batched forward's
    `logits`; returns µs per frame and the answers."""
    idx, pose, flag, onehot = inputs
    answering = {}
    for b, p in enumerate(lines):
        answering.setdefault((p["sample"], p["frame"]), []).append(b)
    frame_views = {}
    for (q, f, _), i in rows.items():
        frame_views.setdefault((q, f), []).append(i)
    width = net.convs[-1].weight.shape[0]
    cache = torch.zeros(len(rows) + 1, width)                    # row 0: no view
    slot = idx + 1
    us, answers = [], 0
    with torch.no_grad():
        for key in sorted(frame_views):
            t0 = time.perf_counter()
            r = torch.tensor(frame_views[key])
            cache[r + 1] = net.embed(*(v[r] for v in views))
            b = answering.get(key)
            if b is None:
                continue
            b = torch.tensor(b)
            out = net.temporal(cache, slot[b], pose[b], flag[b], onehot[b])
            out.softmax(1)
            us.append((time.perf_counter() - t0) * 1e6)
            worst = float((out - logits[b]).abs().max())
            assert worst <= 1e-4, f"the frame-by-frame answers are not the batched ones: {worst}"
            answers += len(b)
            if len(us) == limit:
                break
    return us, answers


if __name__ == "__main__":
    main()
