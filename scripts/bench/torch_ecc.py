#!/usr/bin/env python3
"""The homecare seed's ECC network (scripts/bench/pyg_ecc.py's SeedEcc: NNConv, mean
aggregation, root weight, a one-Linear edge network, ReLU, global max pool, the fc
head) written as fast as I can write it in plain PyTorch on a CPU. Same parameters
under the same names, so an export of hoi loads into it and its probabilities are
checked against `hoi infer` (--parity).

Sums before weights. With Theta(L) = sum_k L_k A_k + B (A_k, B: the edge network's
weight and bias viewed [in, out]) and L = p_j - p_i, a node's mean message is

    m_i = ( sum_k (P_k - p_ik S) A_k + (S - x_i) B ) / (n - 1),
    P_k = sum_j p_jk x_j,   S = sum_j x_j                      (per graph)

so a layer aggregates first (P_1..P_3 and S, 4 vectors a graph), meets the
stacked weights [A_1; A_2; A_3; B] in one matmul (U = [P_1 P_2 P_3 S] @ W), takes
V_k = S A_k in a second one, and each node pays only its root product, into which
x_i B / (n - 1) folds (W_root - B / (n - 1)): (7 + n) in*out multiply-adds a graph
where NNConv's per-edge matrices cost n (n - 1) in*out plus the edge network.
Positions are centred per graph first (L is translation invariant; it keeps the
sums small). Layer 1's input is a class embedding, so its products are one table
(emb.weight @ [A_1 A_2 A_3 B W_root^T], 9 rows a step) looked up per node.

Layout: --layout bucket (default) runs each batch as dense per-size buckets (every
graph of a bucket has the same n: no padding, no masks); --layout pad pads each
batch to its own largest graph, with masks. What was tried, 10 training epochs
each, on the 2-core AMD EPYC of BENCHMARKS.md (torch 2.15.0, 2 threads, 4000
graphs, batch 1000; its table "What torch_ecc.py tried" is that sitting's), median
of epochs 2-10:
  - bucket 0.230 s, pad 0.282 s (pad computes its padding in every layer): bucket kept;
  - Adam(fused=True) 0.230 s, the default foreach 0.261 s: fused kept;
  - torch.compile of the training model (inductor, dynamic shapes) 0.200 s, but
    its first epoch took 4.0 s with inductor's cache already warm (10-40 s cold,
    on a busy machine), so 10 epochs took 13.1 s for the command against 7.7 s,
    and repeated eager runs spread from 0.20 to 0.35 s on this shared machine:
    training is left eager (--compile turns it on);
  - inference through torch.compile (--infer compile, the default): one graph a
    call about 3.5x faster than eager (265 against 920 us in a trial on a busy
    machine); its compilation is a warm-up, reported apart (infer_warmup_s)
    and in no per-call figure.

Trains as `hoi bench` does: the first --train graphs of the file (in file order)
train, the rest test; batch --batch, Adam 1e-3, mean cross entropy over the
batch, reshuffled every epoch. Prints one JSON line (scripts/bench/common.py) that
`hoi bench --compare` reads.

usage: torch_ecc.py DATA.csv [--train 4000] [--epochs 10] [--batch 1000] [--threads 2]
                    [--layout bucket|pad] [--adam fused|foreach] [--compile] [--infer eager|compile]
                    [--train-only] [--parity EXPORT_DIR DATA.csv PREDICTIONS.jsonl [--parity-only]]
"""
import argparse
import json
import os
import statistics
import sys
import time

import torch
import torch.nn as nn
import torch.nn.functional as F

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import common  # noqa: E402


class SumsConv(nn.Module):
    """NNConv(aggr="mean", root_weight=True) with a Linear(3, in*out) edge network,
    under NNConv's parameter names (nn.weight, nn.bias, lin.weight, bias)."""

    def __init__(self, din, dout):
        super().__init__()
        self.din, self.dout = din, dout
        self.nn = nn.Linear(3, din * dout)
        self.lin = nn.Linear(din, dout, bias=False)
        self.bias = nn.Parameter(torch.zeros(dout))

    frozen = None

    def parts(self):
        """A_1..A_3 stacked with B ([4, in, out]) and W_root^T ([in, out])."""
        if self.frozen is not None:
            return self.frozen
        a = self.nn.weight.view(self.din, self.dout, 3).permute(2, 0, 1)
        return torch.cat([a, self.nn.bias.view(1, self.din, self.dout)], 0), self.lin.weight.t()

    def freeze(self):
        """For inference: the stacked weights once, not at every call."""
        self.frozen = None
        with torch.no_grad():
            w, root = self.parts()
            self.frozen = (w.contiguous(), root.contiguous())

    def first(self, table, ids, q, inv, mask):
        """Layer 1: Y = (emb @ [A_1 A_2 A_3 B W_root^T])[ids], [G, n, 5, out]."""
        w, root = self.parts()
        t = torch.cat([w.permute(1, 0, 2).reshape(self.din, 4 * self.dout), root], 1)
        y = (table @ t)[ids].view(*ids.shape, 5, self.dout)
        if mask is not None:
            y = y * mask[..., None]
        yk, yb, yr = y[:, :, :3], y[:, :, 3], y[:, :, 4]
        s = yk.sum(1)                                                 # [G, 3, out]  S A_k
        u = torch.einsum("gjk,gjko->go", q, yk) + yb.sum(1)          # [G, out]
        msg = u[:, None] - torch.einsum("gik,gko->gio", q, s) - yb
        return msg * inv + yr + self.bias

    def forward(self, x, q, inv, n):
        """x [G, n, in], q centred positions [G, n, 3] (zero on padding, x too),
        inv 1 / (n - 1) per graph ([G, 1, 1]) or a number when n is one size."""
        w, root = self.parts()
        g = x.shape[0]
        s = x.sum(1)                                                  # [G, in]
        p = torch.einsum("gjk,gjd->gkd", q, x)                        # [G, 3, in]
        u = torch.cat([p, s[:, None]], 1).reshape(g, 4 * self.din) @ w.reshape(4 * self.din, self.dout)
        v = (s @ w[:3].permute(1, 0, 2).reshape(self.din, 3 * self.dout)).view(g, 3, self.dout)
        msg = u[:, None] - torch.einsum("gik,gko->gio", q, v)
        if n is None:                                                 # padded: n differs per graph
            both = x @ torch.cat([root, w[3]], 1)
            return (msg - both[..., self.dout:]) * inv + both[..., : self.dout] + self.bias
        return msg * inv + x @ (root - w[3] * inv) + self.bias


class SumsEcc(nn.Module):
    def __init__(self, vocab, classes, dim=300, widths=(32, 48, 64, 128), fc=(64,)):
        super().__init__()
        self.emb = nn.Embedding(vocab, dim)
        self.convs = nn.ModuleList()
        d = dim
        for w in widths:
            self.convs.append(SumsConv(d, w))
            d = w
        self.head, self.classes = len(fc) + 1, classes
        for i, w in enumerate(list(fc) + [classes]):
            setattr(self, f"fc{i + 1}", nn.Linear(d, w))
            d = w

    def freeze(self):
        for conv in self.convs:
            conv.freeze()
        return self

    def forward(self, ids, pos, sizes=None):
        """ids [G, n], pos [G, n, 3]: one size (sizes None) or padded (sizes [G])."""
        g, n = ids.shape
        if sizes is None:
            mask, q = None, pos - pos.mean(1, keepdim=True)
            inv, nn_ = 1.0 / max(n - 1, 1), n
        else:
            mask = (torch.arange(n) < sizes[:, None]).to(pos.dtype)[..., None]   # [G, n, 1]
            q = (pos - (pos * mask).sum(1, keepdim=True) / sizes[:, None, None]) * mask
            inv, nn_ = 1.0 / (sizes - 1).clamp(min=1).to(pos.dtype)[:, None, None], None
        x = F.relu(self.convs[0].first(self.emb.weight, ids, q, inv, mask))
        for conv in self.convs[1:]:
            if mask is not None:
                x = x * mask
            x = F.relu(conv(x, q, inv, nn_))
        if mask is not None:
            x = x * mask                                   # >= 0 after ReLU: padding never wins the max
        x = x.max(1).values
        for i in range(1, self.head):
            x = F.relu(getattr(self, f"fc{i}")(x))
        return getattr(self, f"fc{self.head}")(x)


def tensors(samples, vocab, labels):
    """Every graph padded to the file's largest: ids, positions, sizes, labels."""
    top = max(len(s["nodes"]) for s in samples)
    ids = torch.zeros(len(samples), top, dtype=torch.long)
    pos = torch.zeros(len(samples), top, 3)
    for g, s in enumerate(samples):
        n = len(s["nodes"])
        ids[g, :n] = torch.tensor([vocab[o] for o, *_ in s["nodes"]])
        pos[g, :n] = torch.tensor([p for _, *p in s["nodes"]])
    sizes = torch.tensor([len(s["nodes"]) for s in samples])
    y = torch.tensor([labels.get(s["label"], -1) for s in samples])
    return ids, pos, sizes, y


def buckets(data, idx):
    """The graphs idx as dense per-size buckets: [(ids [G, n], pos [G, n, 3], y, idx)]."""
    ids, pos, sizes, y = data
    sz = sizes[idx]
    out = []
    for n in torch.unique(sz).tolist():
        sel = idx[sz == n]
        out.append((ids[sel, :n], pos[sel, :n], y[sel], sel))
    return out


def padded(data, idx):
    ids, pos, sizes, y = data
    n = int(sizes[idx].max())
    return ids[idx, :n], pos[idx, :n], sizes[idx], y[idx]


def logits_of(model, data, idx, layout):
    """Logits of the graphs idx, in idx's order."""
    if layout == "pad":
        ids, pos, sizes, _ = padded(data, idx)
        return model(ids, pos, sizes)
    out = torch.empty(len(idx), model.classes)
    where = {int(g): i for i, g in enumerate(idx)}
    for ids, pos, _, sel in buckets(data, idx):
        out[[where[int(g)] for g in sel]] = model(ids, pos)
    return out


def parity(export, data_path, predictions):
    """Loads a `hoi export` (strict) and returns the largest |p - hoi's p|."""
    sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..", "tests", "reference"))
    from ecc_reference import read_safetensors
    card = json.load(open(os.path.join(export, "model_card.json")))
    a = card["architecture"]
    assert a["aggregation"] == "mean" and a["readout"] == "max" and not a["edge_network_hidden"], a
    assert card["input"].get("edge_dim", 3) == 3, "edge distance is not in this reference"
    model = SumsEcc(len(card["objects"]), len(card["labels"]), a["embedding"]["embedding_dim"],
                    a["ecc_widths"], a["fc"])
    model.load_state_dict({k: torch.tensor(v[1]).reshape(v[0]) for k, v in
                           read_safetensors(os.path.join(export, "model.safetensors")).items()})
    vocab = {o: i for i, o in enumerate(card["objects"])}
    labels = {l: i for i, l in enumerate(card["labels"])}
    samples = common.load(data_path)
    data = tensors(samples, vocab, labels)
    idx = torch.arange(len(samples))
    worst = 0.0
    with torch.no_grad():
        for layout in ("bucket", "pad"):
            probs = torch.softmax(logits_of(model, data, idx, layout) / card["temperature"], 1)
            by = {s["name"]: probs[i] for i, s in enumerate(samples)}
            ours = [json.loads(l) for l in open(predictions)]
            assert len(ours) == len(samples), f"{len(ours)} predictions for {len(samples)} graphs"
            for o in ours:
                for label, i in labels.items():
                    worst = max(worst, abs(o["probabilities"][label] - float(by[o["sample"]][i])))
    return worst


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("data")
    ap.add_argument("--train", type=int, default=4000)
    ap.add_argument("--epochs", type=int, default=10)
    ap.add_argument("--batch", type=int, default=1000)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--calls", type=int, default=500, help="single-graph inference calls to time")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--layout", choices=["bucket", "pad"], default="bucket")
    ap.add_argument("--adam", choices=["fused", "foreach"], default="fused")
    ap.add_argument("--compile", action="store_true", help="torch.compile the training step's model (inductor, dynamic shapes)")
    ap.add_argument("--infer", choices=["eager", "compile"], default="compile",
                    help="inference eager or through torch.compile (its compilation is a warm-up, not timed)")
    ap.add_argument("--parity", nargs=3, metavar=("EXPORT_DIR", "DATA.csv", "PREDICTIONS.jsonl"),
                    help="first check the network against `hoi infer` on an export (1e-5), then benchmark")
    ap.add_argument("--parity-only", action="store_true", help="with --parity: check, print, and stop")
    ap.add_argument("--train-only", action="store_true",
                    help="train and report test accuracy, no inference timing (for a whole-command wall-clock)")
    a = ap.parse_args()
    torch.set_num_threads(a.threads)
    extra = {"layout": a.layout, "adam": a.adam, "compile": a.compile}
    if a.parity:
        worst = parity(*a.parity)
        extra["parity_max_abs_diff"] = worst
        print(f"torch_ecc: max abs diff vs hoi infer {worst:.2e} (bucket and pad layouts)", file=sys.stderr)
        if worst > 1e-5:
            sys.exit(f"torch_ecc: probabilities differ from hoi infer by {worst:.2e} > 1e-5")
        if a.parity_only:
            print(json.dumps({"impl": "torch-sums", "parity_max_abs_diff": worst}))
            return
    torch.manual_seed(a.seed)
    samples = common.load(a.data)
    vocab, labels = common.vocabulary(samples)
    data = tensors(samples, vocab, labels)
    n_train = min(a.train, len(samples) - 1)
    train_idx, test_idx = torch.arange(n_train), torch.arange(n_train, len(samples))
    model = SumsEcc(len(vocab), len(labels))
    opt = torch.optim.Adam(model.parameters(), lr=1e-3, **({"fused": True} if a.adam == "fused" else {"foreach": True}))
    step_model = torch.compile(model, dynamic=True) if a.compile else model
    gen = torch.Generator().manual_seed(a.seed)
    y_all = data[3]
    epoch_s = []
    for _ in range(a.epochs):
        t0 = time.perf_counter()
        model.train()
        perm = train_idx[torch.randperm(n_train, generator=gen)]
        for i in range(0, n_train, a.batch):
            idx = perm[i:i + a.batch]
            opt.zero_grad(set_to_none=True)
            if a.layout == "pad":
                ids, pos, sizes, y = padded(data, idx)
                loss = F.cross_entropy(step_model(ids, pos, sizes), y)
            else:
                loss = sum(F.cross_entropy(step_model(ids, pos), y, reduction="sum")
                           for ids, pos, y, _ in buckets(data, idx)) / len(idx)
            loss.backward()
            opt.step()
        epoch_s.append(time.perf_counter() - t0)
    model.eval()
    model.freeze()
    with torch.inference_mode():
        test_acc = float((logits_of(model, data, test_idx, a.layout).argmax(1) == y_all[test_idx]).float().mean())
        if a.train_only:
            print(json.dumps({"impl": "torch-sums", "torch": torch.__version__, "threads": a.threads,
                              "batch": a.batch, "train_graphs": n_train, "test_graphs": len(test_idx),
                              "epochs": len(epoch_s), "train_s": round(sum(epoch_s), 3),
                              "train_epoch_s": round(statistics.median(epoch_s), 4),
                              "first_epoch_s": round(epoch_s[0], 4),
                              "later_epochs_median_s": round(statistics.median(epoch_s[1:] or epoch_s), 4),
                              "test_acc": round(test_acc, 4), "peak_rss_mb": common.peak_rss_mb(), **extra}))
            return
        ids, pos, sizes, _ = data
        one = [(ids[g:g + 1, :int(sizes[g])], pos[g:g + 1, :int(sizes[g])])
               for g in test_idx[torch.arange(a.calls) % len(test_idx)].tolist()]
        tb = buckets(data, test_idx) if a.layout == "bucket" else [padded(data, test_idx)]

        def run(f, b):
            return torch.softmax(f(b[0], b[1]) if a.layout == "bucket" else f(b[0], b[1], b[2]), 1)

        # Warm-up, not timed: one graph of each size, one batched pass (and, with
        # --infer compile, the compilation, which it reports apart).
        t = time.perf_counter()
        f = torch.compile(model, dynamic=True) if a.infer == "compile" else model
        for n in torch.unique(sizes[test_idx]).tolist():
            g = int(test_idx[sizes[test_idx] == n][0])
            f(ids[g:g + 1, :n], pos[g:g + 1, :n])
        for b in tb:
            run(f, b)
        extra["infer_warmup_s"] = round(time.perf_counter() - t, 3)
        extra["infer"] = a.infer
        lat = []
        for gi, gp in one:
            t = time.perf_counter()
            torch.softmax(f(gi, gp), 1)
            lat.append((time.perf_counter() - t) * 1e6)
        passes = 10
        t = time.perf_counter()
        for _ in range(passes):
            for b in tb:
                run(f, b)
        gps = passes * len(test_idx) / (time.perf_counter() - t)
    print(json.dumps(common.line("torch-sums", torch.__version__, a, n_train, len(test_idx), epoch_s,
                                 test_acc, lat, gps, extra)))


if __name__ == "__main__":
    main()
