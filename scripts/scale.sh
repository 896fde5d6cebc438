#!/usr/bin/env bash
# Issue 33 item 5: how hoi train's cost grows with the training set. For each
# size (graphs of `hoi synth homecare`, 2/3 train), `hoi train` of
# configs/ecc.toml for at least EPOCHS epochs (default 2), and for as many as
# make 500 000 training graphs where the set is smaller: an epoch of 2 667
# graphs takes 45 ms, which one scheduler hiccup moves by a quarter.
#
# Why rounds: on a shared 2-core machine the speed of the same epoch wanders
# by ±15 % in spells of a few seconds (4 000 graphs: 30 epochs in a row at
# 56-62 ms, the next 30 at 44-47 ms), so one run a size compares spells, not
# sizes. Each of ROUNDS rounds (default 3) runs every size once, the order
# rotated by one each round so that no size always follows the 4 M one; a
# size's figure is the median over its rounds, and the table gives their
# range beside it.
#
# Per run: seconds per epoch (the median of metrics.csv's `seconds` after the
# first epoch, whose allocations are the process's first), µs per training
# graph, the time line's loading seconds, the whole command's wall time and
# its peak RSS (/usr/bin/time's %M). Writes OUT/runs.jsonl (one line a run),
# OUT/summary.json and OUT/scale.md (the table; printed at the end).
#
# usage: bash scripts/scale.sh [--rounds R] [--epochs E] [--threads N] [--no-build] [SIZES...]
#   (default sizes: 4000 40000 400000 4000000; threads 2)
# environment: HOI=path (the binary; implies --no-build), OUT=dir (default
#   target/scale, emptied of results first), DATA=dir (the generated files,
#   kept between runs; default target/scale/data)
set -euo pipefail
cd "$(dirname "$0")/.."
rounds=3 epochs=2 threads=2 build=1 sizes=()
while [ $# -gt 0 ]; do
  case "$1" in
    --rounds) rounds=$2; shift ;;
    --epochs) epochs=$2; shift ;;
    --threads) threads=$2; shift ;;
    --no-build) build=0 ;;
    --*) echo "scale.sh: unknown option $1 (see the usage at the top of the script)" >&2; exit 2 ;;
    *) sizes+=("$1") ;;
  esac
  shift
done
[ ${#sizes[@]} -gt 0 ] || sizes=(4000 40000 400000 4000000)
if [ -n "${HOI:-}" ]; then build=0; hoi=$HOI; else hoi=target/release/hoi; fi
out=${OUT:-target/scale}
data_dir=${DATA:-target/scale/data}
mkdir -p "$out" "$data_dir"
rm -rf "$out"/run-* "$out"/runs.jsonl "$out"/summary.json "$out"/scale.md
if [ "$build" = 1 ]; then cargo build --release --locked -q; fi

started=$(date -u +"%Y-%m-%d %H:%M UTC")
load_start=$(cut -d' ' -f1-3 /proc/loadavg)
for n in "${sizes[@]}"; do
  file="$data_dir/homecare-$n.csv"
  per=$(( (n + 5) / 6 ))          # 6 scenarios: a per-scenario count
  # hoi writes it through a temporary file and a rename: a killed run leaves no half file.
  [ -s "$file" ] || "$hoi" synth homecare --per-scenario "$per" --seed 0 --out "$file" >/dev/null
done

count=${#sizes[@]}
for (( r = 0; r < rounds; r++ )); do
  for (( k = 0; k < count; k++ )); do
    n=${sizes[$(( (k + r) % count ))]}
    file="$data_dir/homecare-$n.csv"
    rows=$(( $(wc -l <"$file") - 1 ))
    run="$out/run-$n"
    rm -rf "$run"
    train_graphs=$(( n * 2 / 3 ))    # about split.json's count, which comes after the run
    n_epochs=$(( (500000 + train_graphs - 1) / train_graphs + 1 ))
    [ "$n_epochs" -ge "$epochs" ] || n_epochs=$epochs
    /usr/bin/time -f "%e %M" -o "$out/time" "$hoi" --threads "$threads" train --config configs/ecc.toml \
      --data "$file" --out "$run" --epochs "$n_epochs" --set "data.max_rows=$(( rows + 1 ))" \
      2>"$out/train.log" >/dev/null
    read -r wall rss_kib <"$out/time"
    python3 - "$r" "$n" "$rows" "$run" "$wall" "$rss_kib" "$out/train.log" >>"$out/runs.jsonl" <<'PY'
import csv, json, re, sys
r, n, rows, run, wall, rss, log = sys.argv[1:]
m = list(csv.DictReader(open(f"{run}/metrics.csv")))
train = len(json.load(open(f"{run}/split.json"))["train"])
seconds = sorted(float(x["seconds"]) for x in m[1:]) or [float(m[-1]["seconds"])]
epoch_s = seconds[len(seconds) // 2]
load = re.search(r"loading ([0-9.]+) s", open(log).read())
print(json.dumps({"round": int(r) + 1, "graphs": int(n), "rows": int(rows), "train_graphs": train,
                  "epochs": len(m), "epoch_s": round(epoch_s, 4),
                  "us_per_train_graph": round(1e6 * epoch_s / train, 2),
                  "loading_s": float(load.group(1)) if load else None,
                  "wall_s": float(wall), "peak_rss_mb": round(int(rss) / 1024, 1)}))
PY
    echo "scale.sh: round $(( r + 1 ))/$rounds $(tail -1 "$out/runs.jsonl")" >&2
    rm -rf "$run"
  done
done
rm -f "$out/time" "$out/train.log"

python3 - "$out" "$started" "$load_start" "$(cut -d' ' -f1-3 /proc/loadavg)" "$threads" "$rounds" \
  "$("$hoi" --version)" <<'PY'
import json, statistics, sys
out, started, load_start, load_end, threads, rounds, version = sys.argv[1:]
runs = [json.loads(l) for l in open(f"{out}/runs.jsonl")]
sizes = sorted({r["graphs"] for r in runs})
rows = []
for n in sizes:
    rs = [r for r in runs if r["graphs"] == n]
    med = lambda k: statistics.median(r[k] for r in rs if r[k] is not None) if any(r[k] is not None for r in rs) else None
    us = [r["us_per_train_graph"] for r in rs]
    rows.append({"graphs": n, "train_graphs": rs[0]["train_graphs"], "epochs": rs[0]["epochs"], "runs": len(rs),
                 "epoch_s": med("epoch_s"), "us_per_train_graph": med("us_per_train_graph"),
                 "us_min": min(us), "us_max": max(us), "loading_s": med("loading_s"),
                 "wall_s": med("wall_s"), "peak_rss_mb": max(r["peak_rss_mb"] for r in rs)})
us = [r["us_per_train_graph"] for r in rows]
spread = max(us) / min(us)
summary = {"started": started, "load_start": load_start, "load_end": load_end, "threads": int(threads),
           "rounds": int(rounds), "hoi": version, "sizes": rows, "spread": round(spread, 3),
           "within_20_percent": spread <= 1.2}
json.dump(summary, open(f"{out}/summary.json", "w"))

def n(v):
    return f"{v:,}".replace(",", " ")
lines = ["| graphs | epochs a run | epoch, s | µs / training graph (range over rounds) | loading, s | "
         "µs / graph loaded | whole command, s | peak RSS, MB |",
         "|---:|---:|---:|---:|---:|---:|---:|---:|"]
for r in rows:
    per_loaded = f"{1e6 * r['loading_s'] / r['graphs']:.1f}" if r["loading_s"] and r["loading_s"] >= 1 else "–"
    lines.append(f"| {n(r['graphs'])} | {r['epochs']} | {r['epoch_s']:.3f} | {r['us_per_train_graph']:.2f} "
                 f"({r['us_min']:.2f}-{r['us_max']:.2f}) | {r['loading_s']:.1f} | {per_loaded} | "
                 f"{r['wall_s']:.2f} | {n(r['peak_rss_mb'])} |")
lines.append("")
lines.append(f"Medians over {rounds} round{'s' if rounds != '1' else ''} ({threads} threads, {version}, "
             f"from {started}, load average {load_start} at the start and {load_end} at the end). Per training "
             f"graph the sizes span {min(us):.2f} to {max(us):.2f} µs: ×{spread:.2f}, "
             f"{'within' if spread <= 1.2 else 'outside'} the 20 % goal. µs / graph loaded only where "
             "loading took 1 s or more (the time line rounds to 0.1 s).")
open(f"{out}/scale.md", "w").write("\n".join(lines) + "\n")
print("\n".join(lines))
PY
