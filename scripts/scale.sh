#!/usr/bin/env bash
# Issue 33 item 5: how hoi train's cost grows with the training set. For each
# size (graphs of `hoi synth homecare`, 2/3 train), one `hoi train` of
# configs/ecc.toml for at least EPOCHS epochs (default 2), and for as many as
# make 500 000 training graphs where the set is smaller: an epoch of 2 667
# graphs takes 45 ms, which one scheduler hiccup moves by a quarter. It
# reports seconds per epoch (the median of metrics.csv's `seconds` after the
# first epoch, whose allocations are the process's first), µs per training
# graph, the time line's loading seconds, the whole command's wall time and
# its peak RSS (/usr/bin/time's %M). Writes target/scale/results.jsonl.
# usage: scripts/scale.sh [EPOCHS] [SIZES...]   (default sizes: 4000 40000 400000)
set -euo pipefail
cd "$(dirname "$0")/.."
epochs=${1:-2}
[ $# -eq 0 ] || shift
sizes=("$@")
[ ${#sizes[@]} -gt 0 ] || sizes=(4000 40000 400000)
hoi=target/release/hoi
out=target/scale
mkdir -p "$out"
: >"$out/results.jsonl"
cargo build --release --locked -q
for n in "${sizes[@]}"; do
  per=$(( (n + 5) / 6 ))          # 6 scenarios a per-scenario count
  data="$out/homecare-$n.csv"
  [ -s "$data" ] || "$hoi" synth homecare --per-scenario "$per" --seed 0 --out "$data" >/dev/null
  rows=$(( $(wc -l <"$data") - 1 ))
  run="$out/run-$n"
  rm -rf "$run"
  train_graphs=$(( n * 2 / 3 ))    # about split.json's count, which comes after the run
  n_epochs=$(( (500000 + train_graphs - 1) / train_graphs ))
  [ "$n_epochs" -ge "$epochs" ] || n_epochs=$epochs
  /usr/bin/time -f "%e %M" -o "$out/time-$n" "$hoi" train --config configs/ecc.toml --data "$data" \
    --out "$run" --epochs "$n_epochs" --set "data.max_rows=$(( rows + 1 ))" 2>"$out/train-$n.log" >/dev/null
  read -r wall rss_kib <"$out/time-$n"
  python3 - "$n" "$rows" "$run" "$wall" "$rss_kib" "$out/train-$n.log" >>"$out/results.jsonl" <<'PY'
import csv, json, re, sys
n, rows, run, wall, rss, log = sys.argv[1:]
m = list(csv.DictReader(open(f"{run}/metrics.csv")))
split = json.load(open(f"{run}/split.json"))
train = len(split["train"])
seconds = sorted(float(r["seconds"]) for r in m[1:]) or [float(m[-1]["seconds"])]
epoch_s = seconds[len(seconds) // 2]
load = re.search(r"loading ([0-9.]+) s", open(log).read())
print(json.dumps({"graphs": int(n), "rows": int(rows), "train_graphs": train, "epochs": len(m),
                  "epoch_s": round(epoch_s, 4),
                  "us_per_train_graph": round(1e6 * epoch_s / train, 2),
                  "loading_s": float(load.group(1)) if load else None,
                  "wall_s": float(wall), "peak_rss_mb": round(int(rss) / 1024, 1)}))
PY
  tail -1 "$out/results.jsonl"
done
