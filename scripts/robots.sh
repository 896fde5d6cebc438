#!/usr/bin/env bash
# Three robots on one machine, sharing over Zenoh on loopback: trains a small
# fleet model if runs/fleet is missing, replays two generated sequences at
# 30 fps in three `hoi robot` processes, and shows the lines they print.
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release --quiet
hoi=target/release/hoi
mkdir -p datasets runs
if [ ! -f runs/fleet/checkpoints/best.safetensors ]; then
  $hoi synth factory --out datasets/fleet.csv --sequences 120 --robots 3 --frame-step 3
  $hoi train --config configs/ablate.toml --data datasets/fleet.csv --out runs/fleet --epochs 10 --force --quiet
fi
$hoi synth factory --out datasets/replay.csv --sequences 2 --robots 3 --frame-step 3 --seed 5
out=$(mktemp -d)
ports=(17447 17448 17449)
for i in 0 1 2; do
  connect=()
  for j in $(seq 0 $((i - 1))); do connect+=(--connect "tcp/127.0.0.1:${ports[$j]}"); done
  $hoi robot --run runs/fleet --robot "r$i" --input datasets/replay.csv --fps 30 \
    --listen "tcp/127.0.0.1:${ports[$i]}" "${connect[@]}" > "$out/r$i.jsonl" 2> "$out/r$i.err" &
done
wait
for i in 0 1 2; do
  echo "== robot r$i: $(wc -l < "$out/r$i.jsonl") answers; first two and its status:"
  head -2 "$out/r$i.jsonl"
  tail -1 "$out/r$i.err"
done
