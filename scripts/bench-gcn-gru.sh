#!/usr/bin/env bash
# GCN-GRU training speed, hoi against the same network written the fast way in
# PyTorch (scripts/bench/torch_gcn_gru.py: dense batched star graphs,
# torch.nn.GRU), on the same windows of the same file, the same threads
# (default 2), batch 64 (BENCHMARKS.md). The PyTorch model loads hoi's export and
# must give `hoi infer`'s probabilities on every window to 1e-5 before it is
# timed. Both also time one frame answered from every robot's view (hoi: its
# tracker; PyTorch: the frame's views embedded once and cached, the answering
# windows in one batch).
#
# usage: scripts/bench-gcn-gru.sh [--no-build] [EPOCHS] [SEQUENCES] [THREADS]   (needs torch)
#   HOI=path/to/hoi      the binary to measure (implies --no-build)
#   PYTHON=python        with torch (default target/torch/bin/python if there, else python3)
#   OUT=dir              where the files and JSON lines go (default target/bench-gcn-gru)
set -euo pipefail
cd "$(dirname "$0")/.."
build=1
if [ "${1:-}" = "--no-build" ]; then build=0; shift; fi
epochs=${1:-3}
sequences=${2:-100}
threads=${3:-2}
if [ -n "${HOI:-}" ]; then build=0; hoi=$HOI; else hoi=target/release/hoi; fi
if [ -z "${PYTHON:-}" ]; then
  if [ -x target/torch/bin/python ]; then PYTHON=target/torch/bin/python; else PYTHON=python3; fi
fi
dir=${OUT:-target/bench-gcn-gru}
rm -rf "$dir" && mkdir -p "$dir"
if [ "$build" = 1 ]; then cargo build --release --locked -q; fi
"$hoi" synth factory --sequences "$sequences" --out "$dir/f.csv" 2>/dev/null
# hoi: every window trains, through hoi train's learner and loop.
"$hoi" --threads "$threads" bench --case gcn-gru --data "$dir/f.csv" --epochs "$epochs" | tee "$dir/hoi.json"
# The weights PyTorch starts from: a run of configs/gcn_gru.toml's architecture.
"$hoi" --threads "$threads" train --quiet --config configs/gcn_gru.toml --data "$dir/f.csv" --epochs 1 --out "$dir/run"
"$hoi" export --run "$dir/run" --format safetensors --out "$dir/export" >/dev/null
"$hoi" --threads "$threads" infer --format jsonl --run "$dir/run" --input "$dir/f.csv" >"$dir/windows.jsonl"
"$PYTHON" -W ignore scripts/bench/torch_gcn_gru.py "$dir/export" "$dir/f.csv" "$dir/windows.jsonl" \
    --epochs "$epochs" --threads "$threads" | tee "$dir/torch.json"
python3 - "$dir/hoi.json" "$dir/torch.json" <<'PY' | tee "$dir/ratio.json"
import json, sys
h, t = (json.loads(open(p).readline()) for p in sys.argv[1:3])
assert h["threads"] == t["threads"], f"hoi ran on {h['threads']} threads, PyTorch on {t['threads']}"
print(json.dumps({"impl": "ratio hoi vs torch-dense-gcn-gru (>1 = hoi faster)",
                  "train_windows_per_s_ratio": round(h["train_windows_per_s"] / t["train_windows_per_s"], 2),
                  "frame_p50_speedup": round(t["frame_us_p50"] / h["frame_us_p50"], 2)}))
PY
