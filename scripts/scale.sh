#!/usr/bin/env bash
# Issue 33 item 5: how hoi train's cost grows with the training set. For each
# size (graphs of `hoi synth homecare`, 2/3 train), one `hoi train` of
# configs/ecc.toml for EPOCHS epochs (default 2): seconds per epoch (the last
# epoch's `seconds` in metrics.csv), µs per training graph, the time line's
# loading seconds, the whole command's wall time and its peak RSS
# (/usr/bin/time's %M). Writes target/scale/results.jsonl and prints a table.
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
  /usr/bin/time -f "%e %M" -o "$out/time-$n" "$hoi" train --config configs/ecc.toml --data "$data" \
    --out "$run" --epochs "$epochs" --set "data.max_rows=$(( rows + 1 ))" 2>"$out/train-$n.log" >/dev/null
  read -r wall rss_kib <"$out/time-$n"
  python3 - "$n" "$rows" "$run" "$wall" "$rss_kib" "$out/train-$n.log" >>"$out/results.jsonl" <<'PY'
import csv, json, re, sys
n, rows, run, wall, rss, log = sys.argv[1:]
m = list(csv.DictReader(open(f"{run}/metrics.csv")))
split = json.load(open(f"{run}/split.json"))
train = len(split["train"])
epoch_s = float(m[-1]["seconds"])
load = re.search(r"loading ([0-9.]+) s", open(log).read())
print(json.dumps({"graphs": int(n), "rows": int(rows), "train_graphs": train, "epoch_s": round(epoch_s, 3),
                  "us_per_train_graph": round(1e6 * epoch_s / train, 2),
                  "loading_s": float(load.group(1)) if load else None,
                  "wall_s": float(wall), "peak_rss_mb": round(int(rss) / 1024, 1)}))
PY
  tail -1 "$out/results.jsonl"
done
