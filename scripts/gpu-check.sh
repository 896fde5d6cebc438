#!/usr/bin/env bash
# The GPU check: `hoi bench` (the ECC seed network) on --device wgpu and
# --device flex, at batch 1000 and 10000, training and inference, side by
# side in one sitting on the same data, printed as one table. Run it on a
# machine with a GPU whenever one is available (`--device wgpu` on a
# software adapter such as llvmpipe measures the CPU rasteriser, and hoi says
# so on stderr).
#
#   bash scripts/gpu-check.sh            # builds, then 3 timed epochs a case
#   EPOCHS=5 bash scripts/gpu-check.sh
#   HOI=target/release/hoi bash scripts/gpu-check.sh --no-build
#
# Each row: the training path `hoi train` takes on that device (flex: the
# fused CPU step; wgpu: burn's autodiff on the GPU), seconds per training
# epoch (the median of the timed epochs, a checkpoint-free loop of `hoi
# train`'s learner), graphs per second through one batched forward pass of
# the test graphs on the device, and one graph a call (p50). On llvmpipe a
# wgpu epoch of 12 000 graphs takes many minutes: EPOCHS=1 there.
set -euo pipefail
cd "$(dirname "$0")/.."
[ "${1:-}" = "--no-build" ] || cargo build --release --locked
hoi=${HOI:-target/release/hoi}
epochs=${EPOCHS:-3}
dir=$(mktemp -d)
trap 'rm -rf "$dir"' EXIT
# 15000 graphs: 12000 train (a 10000 batch fits), 3000 test.
"$hoi" synth homecare --per-scenario 2500 --out "$dir/homecare.csv" >/dev/null
for device in flex wgpu; do
  for batch in 1000 10000; do
    if ! "$hoi" bench --data "$dir/homecare.csv" --train 12000 --epochs "$epochs" \
        --batch "$batch" --calls 200 --device "$device" >> "$dir/bench.jsonl" 2> "$dir/err"; then
      echo "{\"device\":\"$device\",\"batch\":$batch,\"error\":$(python3 -c 'import json,sys;print(json.dumps(open(sys.argv[1]).read().strip().splitlines()[-1]))' "$dir/err")}" >> "$dir/bench.jsonl"
    fi
    grep -i "adapter\|software" "$dir/err" >&2 || true
  done
done
python3 - "$dir/bench.jsonl" <<'PY'
import json, sys
rows = [json.loads(l) for l in open(sys.argv[1]) if l.startswith("{")]
print("| device | batch | training path | train s / epoch | batched graphs / s | one graph p50 (µs) |")
print("|---|---:|---|---:|---:|---:|")
for r in rows:
    if "error" in r:
        print(f"| {r['device']} | {r['batch']} | {r['error']} | | | |")
        continue
    print(f"| {r['device']} | {r['batch']} | {r.get('training', '?')} | {r['train_epoch_s']:.4f} | {r['batched_graphs_per_s']:.0f} | {r['infer_us_p50']:.1f} |")
PY
