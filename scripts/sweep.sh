#!/usr/bin/env bash
# How training and inference cost grows with graph size and dataset size, for
# hoi and both PyTorch references (BENCHMARKS.md, "How cost grows"):
#   graph size:   3 nodes (the first 6000 graphs of exactly 3 nodes of a larger
#                 `synth homecare` file), then `hoi synth homecare --extra-objects K`,
#                 K = 0, 5, 15, 35 (5.1, 10.1, 20.1 and 40.1 nodes a graph);
#                 4000 train / 2000 test;
#   dataset size: 1 000, 10 000 and 100 000 graphs of plain scenes, 2/3 train.
# Each point: `scripts/bench/torch_ecc.py` and `hoi bench` for EPOCHS epochs, and
# `scripts/bench/pyg_ecc.py`
# reference for one epoch where its per-edge weights fit in memory (NNConv
# holds in × out floats per edge: at 20 nodes a batch of 1 000 graphs needs
# ~50 GB, so PyG runs at 5 and 10 nodes and up to 10 000 graphs).
# Writes target/sweep/results.jsonl, then the table and plot
# (scripts/sweep_report.py → target/sweep/sweep.md, target/sweep/sweep.svg).
# usage: scripts/sweep.sh [EPOCHS]   (needs torch + torch-geometric: PYTHON=path,
# default target/torch/bin/python when it exists, as scripts/benchmarks.sh)
set -euo pipefail
cd "$(dirname "$0")/.."
epochs=${1:-3}
hoi=target/release/hoi
bench=scripts/bench
python=${PYTHON:-python3}
[ -n "${PYTHON:-}" ] || [ ! -x target/torch/bin/python ] || python=target/torch/bin/python
out=target/sweep
mkdir -p "$out"
: >"$out/results.jsonl"
cargo build --release --locked -q

point() { # axis value data train pyg?
    local axis=$1 value=$2 data=$3 train=$4 pyg=$5
    local tag="\"axis\":\"$axis\",\"value\":$value"
    "$python" "$bench/torch_ecc.py" "$data" --threads 2 --epochs "$epochs" --train "$train" 2>/dev/null |
        sed "s/^{/{$tag,/" >>"$out/results.jsonl"
    if [ "$pyg" = yes ]; then
        "$python" "$bench/pyg_ecc.py" "$data" --threads 2 --epochs 1 --train "$train" 2>/dev/null |
            sed "s/^{/{$tag,/" >>"$out/results.jsonl"
    fi
    "$hoi" bench --data "$data" --epochs "$epochs" --train "$train" 2>/dev/null |
        sed "s/^{/{$tag,/" >>"$out/results.jsonl"
    echo "measured $axis = $value" >&2
}

data="$out/nodes-3.csv"
"$hoi" synth homecare --out "$out/many.csv" --per-scenario 12000 2>/dev/null
python3 - "$out/many.csv" "$data" <<'PY'
import csv, sys
from collections import defaultdict
rows = defaultdict(list)
reader = csv.DictReader(open(sys.argv[1]))
for r in reader:
    rows[r["sample"]].append(r)
keep = [s for s, rs in rows.items() if len(rs) == 3][:6000]
assert len(keep) == 6000, f"only {len(keep)} graphs of 3 nodes"
w = csv.DictWriter(open(sys.argv[2], "w", newline=""), reader.fieldnames, lineterminator="\n")
w.writeheader()
for s in keep:
    w.writerows(rows[s])
PY
point nodes 3 "$data" 4000 yes
for k in 0 5 15 35; do
    data="$out/nodes-$k.csv"
    "$hoi" synth homecare --out "$data" --extra-objects "$k" 2>/dev/null
    point nodes "$((k + 5))" "$data" 4000 "$([ "$k" -le 5 ] && echo yes || echo no)"
done
for graphs in 1000 10000 100000; do
    per=$(((graphs + 5) / 6))
    data="$out/graphs-$graphs.csv"
    "$hoi" synth homecare --out "$data" --per-scenario "$per" 2>/dev/null
    point graphs "$graphs" "$data" "$((per * 6 * 2 / 3))" "$([ "$graphs" -le 10000 ] && echo yes || echo no)"
done
python3 scripts/sweep_report.py "$out/results.jsonl" "$out"
