#!/usr/bin/env bash
# Regenerates BENCHMARKS.md's tables in one sitting, on one machine, from files
# in this repository only: builds hoi, generates the data with `hoi synth`, runs
# `hoi bench` and the two PyTorch references (scripts/bench/pyg_ecc.py: the
# seed's network in PyTorch Geometric; scripts/bench/torch_ecc.py: the same
# network as fast as plain PyTorch goes) with the same threads, batch, split
# and file, checks that both references compute hoi's network (probabilities
# against `hoi infer` on an export, 1e-5), times whole training commands, runs
# the GCN-GRU comparison (scripts/bench-gcn-gru.sh), the fleet and the live
# pipe, the training set from 4 000 to 4 M graphs (scripts/scale.sh) and CSV
# parsing beside pandas and polars, and prints the tables as markdown (also
# in OUT/tables.md; every JSON line beside it). On a fresh clone (no
# target/release/hoi) it first times README's first command, scripts/demo.sh
# (its CPU-only build included), then the default build with --timings.
#
# usage: bash scripts/benchmarks.sh [--no-build] [--quick] [--threads N] [--epochs E] [--pyg-epochs E]
#                                   [--demo | --no-demo] [--no-scale] [--scale-rounds R]
#   --no-build      measure the binary as it is (HOI=path implies it)
#   --quick         a smoke run: 5 epochs, 1 PyG epoch, no autodiff run, no fleet,
#                   the scale sweep at 4 000 and 40 000 graphs in one round
#   --demo          time scripts/demo.sh first even if target/ holds a build
#                   (default: only on a fresh clone); --no-demo never
#   --no-scale      leave out scripts/scale.sh (3 rounds up to 4 M graphs: 10-15 minutes)
#   --scale-rounds R  its rounds (default 3)
#   --threads N     every program computes on N threads (default 2)
#   --epochs E      hoi and torch_ecc.py epochs, timed and whole-command (default 100)
#   --pyg-epochs E  PyG epochs (default 3: one takes 15-100 s on 2 cores)
# environment:
#   HOI=path        the hoi binary (default target/release/hoi)
#   PYTHON=path     a python with torch and torch_geometric (default target/torch/bin/python
#                   when it exists, else python3). To make one:
#                     python3 -m venv target/torch
#                     target/torch/bin/pip install torch==2.15.0 --index-url https://download.pytorch.org/whl/cpu
#                     target/torch/bin/pip install torch_geometric==2.8.1 numpy
#                   (torch 2.16 removed torch.jit.script, which torch_geometric 2.8.1 imports)
#   CSV_PYTHON=path a python with pandas and polars for the CSV comparison (default
#                   target/csvpeers/bin/python; without one that step is left out). To make one:
#                     python3 -m venv target/csvpeers && target/csvpeers/bin/pip install pandas polars
#   OUT=dir         where everything goes (default target/benchmarks; emptied first)
set -euo pipefail
cd "$(dirname "$0")/.."
threads=2 epochs=100 pyg_epochs=3 build=1 quick=0 demo=auto scale=1 scale_rounds=3
while [ $# -gt 0 ]; do
  case "$1" in
    --no-build) build=0 ;;
    --quick) quick=1; epochs=5; pyg_epochs=1 ;;
    --threads) threads=$2; shift ;;
    --epochs) epochs=$2; shift ;;
    --pyg-epochs) pyg_epochs=$2; shift ;;
    --demo) demo=1 ;;
    --no-demo) demo=0 ;;
    --no-scale) scale=0 ;;
    --scale-rounds) scale_rounds=$2; shift ;;
    *) echo "benchmarks.sh: unknown argument $1 (see the usage at the top of the script)" >&2; exit 2 ;;
  esac
  shift
done
if [ -n "${HOI:-}" ]; then build=0; hoi=$HOI; else hoi=target/release/hoi; fi
if [ -z "${PYTHON:-}" ]; then
  if [ -x target/torch/bin/python ]; then PYTHON=target/torch/bin/python; else PYTHON=python3; fi
fi
"$PYTHON" -c "import torch, torch_geometric" 2>/dev/null || {
  echo "benchmarks.sh: $PYTHON has no torch / torch_geometric (see the usage at the top of the script)" >&2; exit 2; }
out=${OUT:-target/benchmarks}
rm -rf "$out" && mkdir -p "$out"
: > "$out/wall.txt"

now() { date +%s.%N; }
# timed NAME CMD...: runs CMD with stdout in OUT/NAME.json and stderr in OUT/NAME.err,
# and records its wall-clock in OUT/wall.txt.
timed() {
  local name=$1; shift
  local t0 t1
  t0=$(now)
  if ! "$@" >"$out/$name.json" 2>"$out/$name.err"; then
    echo "benchmarks.sh: $name failed: $*" >&2; tail -20 "$out/$name.err" >&2; exit 1
  fi
  t1=$(now)
  # name, seconds, and the 1-minute load average as the step ended (its own threads included)
  awk -v a="$t0" -v b="$t1" -v n="$name" -v l="$(cut -d' ' -f1 /proc/loadavg)" \
    'BEGIN { printf "%s %.3f %s\n", n, b - a, l }' >>"$out/wall.txt"
  echo "benchmarks.sh: $name $(tail -1 "$out/wall.txt" | cut -d' ' -f2-) (s, load)" >&2
}

# README's first command, as a newcomer runs it on a fresh clone: its own
# CPU-only build, data, training, evaluation. Before the default build, which
# then reuses what the demo's build compiled with unchanged features.
if [ "$demo" = auto ]; then
  if [ "$build" = 1 ] && [ ! -e target/release/hoi ]; then demo=1; else demo=0; fi
fi
if [ "$demo" = 1 ]; then
  if [ -e target/release/hoi ]; then echo "a clone whose target/ held a build" >"$out/demo.kind"
  else echo "a fresh clone (no target/)" >"$out/demo.kind"; fi
  timed demo bash scripts/demo.sh
fi

build_s=None build_kind=None
if [ "$build" = 1 ]; then
  if [ "$demo" = 1 ]; then build_kind='"after the demo: its CPU-only build reused where features match"'
  elif [ -x target/release/hoi ]; then build_kind='"incremental: target/ held a build"'
  else build_kind='"clean"'; fi
  t0=$(now)
  cargo build --release --locked --timings
  build_s=$(awk -v a="$t0" -v b="$(now)" 'BEGIN { printf "%.1f", b - a }')
  cp target/cargo-timings/cargo-timing.html "$out/cargo-timing.html"
fi

# The machine, once at the start (and the load average again at the end).
commit=$(git rev-parse --short HEAD 2>/dev/null || echo "no git")
if [ -n "$(git status --porcelain --untracked-files=no 2>/dev/null)" ]; then commit="$commit + uncommitted changes"; fi
"$PYTHON" -W ignore - "$out/machine.json" <<PY
import json, os, platform, subprocess, sys, time
import torch, torch_geometric
def sh(c):
    try:
        return subprocess.run(c, shell=True, capture_output=True, text=True).stdout.strip()
    except Exception:
        return "?"
cpu = sh("lscpu | grep 'Model name' | head -1 | sed 's/.*: *//'") or platform.processor()
flags = sh("grep -m1 '^flags' /proc/cpuinfo")
isa = "AVX-512" if " avx512f" in flags else ("AVX2 + FMA, no AVX-512" if " avx2" in flags else "no AVX2")
mem = sh("free -g | awk '/^Mem:/ {print \$2}'")
json.dump({"cpu": f"{cpu} ({isa})", "cores": os.cpu_count(), "threads": $threads,
           "memory": f"{mem} GiB", "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
           "load_start": " ".join(f"{v:.2f}" for v in os.getloadavg()),
           "hoi": sh("$hoi --version").replace("hoi ", ""), "commit": "$commit",
           "hoi_built": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime(os.path.getmtime("$hoi"))),
           "rustc": sh("rustc --version") or "rustc ?", "torch": torch.__version__,
           "pyg": torch_geometric.__version__, "python": platform.python_version(),
           "epochs": $epochs, "pyg_epochs": $pyg_epochs, "quick": bool($quick),
           "build_s": $build_s, "build_kind": $build_kind}, open(sys.argv[1], "w"))
PY

# The data: the seed's 6000 homecare graphs (seed 0); the first 4000 train, the rest
# test, in file order, as `hoi bench` splits them. hoi train gets the same split as files.
data="$out/homecare.csv"
"$hoi" synth homecare --out "$data" >/dev/null 2>&1
python3 - "$data" "$out/train.csv" "$out/test.csv" <<'PY'
import sys
src, train, test = sys.argv[1:4]
with open(src) as f, open(train, "w") as a, open(test, "w") as b:
    header = f.readline(); a.write(header); b.write(header)
    seen = []
    for line in f:
        name = line.split(",", 1)[0]
        if not seen or seen[-1] != name:
            seen.append(name)
        (a if len(seen) <= 4000 else b).write(line)
PY

# Both references compute hoi's network: an export of a short run of the seed's
# architecture, hoi infer on fresh graphs, the same graphs through each reference.
"$hoi" --threads "$threads" train --quiet --data "$data" --epochs 2 --out "$out/parity-run" >/dev/null 2>&1
"$hoi" export --run "$out/parity-run" --format safetensors --out "$out/parity-export" >/dev/null
"$hoi" synth homecare --per-scenario 20 --seed 4 --out "$out/fresh.csv" >/dev/null 2>&1
"$hoi" --threads "$threads" infer --format jsonl --run "$out/parity-run" --input "$out/fresh.csv" >"$out/fresh.jsonl"
"$PYTHON" -W ignore scripts/bench/torch_ecc.py "$data" --threads "$threads" --parity-only \
  --parity "$out/parity-export" "$out/fresh.csv" "$out/fresh.jsonl" >"$out/parity-torch.json"
"$PYTHON" -W ignore tests/reference/ecc_torch.py "$out/parity-export" "$out/fresh.csv" "$out/fresh.jsonl" \
  >"$out/parity-pyg.out"
python3 - "$out/machine.json" "$out/fresh.jsonl" <<'PY'
import json, sys
m = json.load(open(sys.argv[1])); m["parity_graphs"] = sum(1 for _ in open(sys.argv[2]))
json.dump(m, open(sys.argv[1], "w"))
PY

# ECC per epoch and per call: the references first, so that hoi bench compares to them
# (and refuses them if their threads, batch or split differ from its own).
timed pyg "$PYTHON" -W ignore scripts/bench/pyg_ecc.py "$data" --threads "$threads" --epochs "$pyg_epochs"
timed torch "$PYTHON" -W ignore scripts/bench/torch_ecc.py "$data" --threads "$threads" --epochs "$epochs"
timed hoi-bench "$hoi" --threads "$threads" bench --data "$data" --epochs "$epochs" \
  --compare "$out/torch.json" --compare "$out/pyg.json"
cp "$out/hoi-bench.json" "$out/hoi.json"

# What torch_ecc.py's defaults were chosen by: each alternative, 10 epochs of training.
variants="bucket:fused:eager bucket:foreach:eager pad:fused:eager"
if [ "$quick" = 0 ]; then variants="$variants bucket:fused:compile pad:fused:compile"; fi
for v in $variants; do
  IFS=: read -r layout adam mode <<<"$v"
  flag=(); if [ "$mode" = compile ]; then flag=(--compile); fi
  timed "variant-$layout-$adam-$mode" "$PYTHON" -W ignore scripts/bench/torch_ecc.py "$data" --threads "$threads" \
    --epochs 10 --train-only --layout "$layout" --adam "$adam" "${flag[@]}"
done

# Whole training commands, everything each does included.
timed torch-train "$PYTHON" -W ignore scripts/bench/torch_ecc.py "$data" --threads "$threads" --epochs "$epochs" --train-only
hoi_train() {
  "$hoi" --threads "$threads" train --data "$out/train.csv" --test-data "$out/test.csv" \
    --set data.val_fraction=0 --set data.test_fraction=0 --epochs "$epochs" "$@"
}
timed hoi-train hoi_train --out "$out/run-fused"
if [ "$quick" = 0 ]; then
  timed hoi-train-autodiff hoi_train --out "$out/run-autodiff" --set train.fused=false
fi

# GCN-GRU against its PyTorch version.
timed gcn-gru env OUT="$out/gcn-gru" HOI="$hoi" PYTHON="$PYTHON" bash scripts/bench-gcn-gru.sh --no-build 3 100 "$threads"
# What torch_gcn_gru.py's defaults (torch.nn.GRU, Adam fused=True, eager) were chosen by.
gcn_variants="nn:foreach:eager per-slot:fused:eager"
if [ "$quick" = 0 ]; then gcn_variants="$gcn_variants nn:fused:compile"; fi
g="$out/gcn-gru"
for v in $gcn_variants; do
  IFS=: read -r gru adam mode <<<"$v"
  flag=(); if [ "$mode" = compile ]; then flag=(--compile); fi
  timed "gcn-variant-$gru-$adam-$mode" "$PYTHON" -W ignore scripts/bench/torch_gcn_gru.py "$g/export" "$g/f.csv" \
    "$g/windows.jsonl" --epochs 3 --threads "$threads" --gru "$gru" --adam "$adam" "${flag[@]}"
done
python3 - "$out/machine.json" <<'PY'
import json, sys
m = json.load(open(sys.argv[1])); m["gcn_sequences"] = 100
json.dump(m, open(sys.argv[1], "w"))
PY

# The fleet and the live pipe.
if [ "$quick" = 0 ]; then
  timed robots "$hoi" --threads "$threads" bench --case robots
fi
timed live "$hoi" --threads "$threads" bench --case live

# How cost grows with the training set, and CSV parsing beside pandas and polars.
if [ "$scale" = 1 ]; then
  scale_args=(--rounds "$scale_rounds")
  if [ "$quick" = 1 ]; then scale_args=(--rounds 1 4000 40000); fi
  timed scale env OUT="$out/scale" HOI="$hoi" bash scripts/scale.sh --threads "$threads" "${scale_args[@]}"
fi
# The sweep's two largest files (a quick sweep has neither).
csv_python=${CSV_PYTHON:-target/csvpeers/bin/python}
csv_sizes="400000 4000000"; if [ "$quick" = 1 ]; then csv_sizes=""; fi
if [ "$scale" = 1 ] && [ -n "$csv_sizes" ] && "$csv_python" -c "import pandas, polars" 2>/dev/null; then
  for n in $csv_sizes; do
    f=target/scale/data/homecare-$n.csv
    if [ -s "$f" ]; then
      timed "csv-$n" env POLARS_MAX_THREADS="$threads" "$csv_python" scripts/bench/csv_load.py "$f"
    fi
  done
else
  echo "benchmarks.sh: no CSV comparison (no scale sweep, or $csv_python lacks pandas / polars)" >&2
fi

python3 - "$out/machine.json" <<'PY'
import json, os, sys
m = json.load(open(sys.argv[1])); m["load_end"] = " ".join(f"{v:.2f}" for v in os.getloadavg())
json.dump(m, open(sys.argv[1], "w"))
PY
python3 scripts/bench/tables.py "$out" | tee "$out/tables.md"
