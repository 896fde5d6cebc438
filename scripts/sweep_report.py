#!/usr/bin/env python3
"""The table and plot of scripts/sweep.sh: reads its results.jsonl (one JSON line per
implementation and point, tagged with "axis" and "value") and writes sweep.md (markdown
tables) and sweep.svg (training seconds per epoch against graph size and dataset size,
log-log, one line per implementation). usage: sweep_report.py RESULTS.jsonl OUTDIR"""
import json
import math
import sys
from collections import defaultdict

NAMES = {"pyg": "PyG NNConv", "torch-sums": "PyTorch, sums first", "hoi": "hoi"}
COLOURS = {"pyg": "#d62728", "torch-sums": "#1f77b4", "hoi": "#2ca02c"}


def kind(row):
    impl = row.get("impl", "pyg")
    return impl if impl in NAMES else "pyg"


def epoch_s(row):
    if "train_epoch_s" in row:
        return row["train_epoch_s"]
    return row["train_s"] / row["epochs"]


def batched(row):
    return row.get("fused_graphs_per_s", row.get("batched_graphs_per_s"))


def single(row):
    return row.get("host_infer_us_p50", row.get("infer_us_p50"))


def table(points, axis, label):
    values = sorted(points)
    lines = [
        f"| {label} | PyG s/epoch | PyTorch s/epoch | hoi s/epoch | hoi vs PyTorch | "
        "PyTorch graphs/s | hoi graphs/s | hoi vs PyTorch | PyTorch p50 µs | hoi p50 µs |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for v in values:
        p = points[v]
        pyg, fact, hoi = p.get("pyg"), p.get("torch-sums"), p.get("hoi")
        cell = lambda r, f, fmt: (fmt.format(f(r)) if r else "not run")
        ratio = lambda a, b: f"**{a / b:.2f}×**" if a and b else ""
        lines.append(
            f"| {v:,} | {cell(pyg, epoch_s, '{:.2f}')} | {cell(fact, epoch_s, '{:.3f}')} | "
            f"{cell(hoi, epoch_s, '{:.4f}')} | {ratio(epoch_s(fact) if fact else 0, epoch_s(hoi) if hoi else 0)} | "
            f"{cell(fact, batched, '{:,.0f}')} | {cell(hoi, batched, '{:,.0f}')} | "
            f"{ratio(batched(hoi) if hoi else 0, batched(fact) if fact else 0)} | "
            f"{cell(fact, single, '{:.0f}')} | {cell(hoi, single, '{:.1f}')} |"
        )
    return "\n".join(lines)


def panel(points, x0, title, xlabel):
    """One log-log panel of s/epoch (a 300 × 200 plot area) at x0, as SVG elements."""
    w, h, left, top = 300, 200, x0 + 50, 30
    xs = sorted(points)
    ys = [epoch_s(r) for p in points.values() for r in p.values()]
    lx = (math.log10(min(xs)), math.log10(max(xs)))
    ly = (math.floor(math.log10(min(ys))), math.ceil(math.log10(max(ys))))
    px = lambda v: left + (math.log10(v) - lx[0]) / (lx[1] - lx[0] or 1) * w
    py = lambda v: top + h - (math.log10(v) - ly[0]) / (ly[1] - ly[0] or 1) * h
    out = [
        f'<text x="{left + w / 2}" y="18" text-anchor="middle" font-weight="bold">{title}</text>',
        f'<rect x="{left}" y="{top}" width="{w}" height="{h}" fill="none" stroke="#888"/>',
        f'<text x="{left + w / 2}" y="{top + h + 34}" text-anchor="middle">{xlabel}</text>',
    ]
    for e in range(ly[0], ly[1] + 1):
        y = py(10**e)
        out.append(f'<line x1="{left}" x2="{left + w}" y1="{y}" y2="{y}" stroke="#eee"/>')
        out.append(f'<text x="{left - 6}" y="{y + 4}" text-anchor="end">{10.0**e:g}</text>')
    for v in xs:
        out.append(f'<text x="{px(v)}" y="{top + h + 16}" text-anchor="middle">{v:,}</text>')
    for k in NAMES:
        pts = [(px(v), py(epoch_s(points[v][k]))) for v in xs if k in points[v]]
        if not pts:
            continue
        path = " ".join(f"{x:.1f},{y:.1f}" for x, y in pts)
        out.append(f'<polyline points="{path}" fill="none" stroke="{COLOURS[k]}" stroke-width="2"/>')
        out += [f'<circle cx="{x:.1f}" cy="{y:.1f}" r="3" fill="{COLOURS[k]}"/>' for x, y in pts]
    return out


def main():
    rows = [json.loads(l) for l in open(sys.argv[1]) if l.strip()]
    by = defaultdict(lambda: defaultdict(dict))
    for r in rows:
        by[r["axis"]][r["value"]][kind(r)] = r
    md = [
        "### Graph size (4 000 train / 2 000 test graphs)",
        "",
        table(by["nodes"], "nodes", "nodes / graph"),
        "",
        "### Dataset size (plain scenes, 2/3 train)",
        "",
        table(by["graphs"], "graphs", "graphs"),
        "",
    ]
    open(f"{sys.argv[2]}/sweep.md", "w").write("\n".join(md))
    svg = ['<svg xmlns="http://www.w3.org/2000/svg" width="760" height="300" font-family="sans-serif" font-size="11">']
    svg += panel(by["nodes"], 0, "training s / epoch vs nodes per graph", "nodes per graph")
    svg += panel(by["graphs"], 380, "training s / epoch vs graphs", "graphs in the file")
    for i, k in enumerate(NAMES):
        svg.append(f'<rect x="{70 + 150 * i}" y="284" width="10" height="10" fill="{COLOURS[k]}"/>')
        svg.append(f'<text x="{84 + 150 * i}" y="293">{NAMES[k]}</text>')
    svg.append("</svg>")
    open(f"{sys.argv[2]}/sweep.svg", "w").write("\n".join(svg))
    print("\n".join(md))


if __name__ == "__main__":
    main()
