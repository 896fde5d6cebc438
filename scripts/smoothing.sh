#!/usr/bin/env bash
# Answers that do not flicker (README, "Answers that do not flicker"): label
# changes per minute on steady activities and the delay to follow a real
# change, at 5 Hz, without smoothing and with each `[smoothing]` method.
#   model:  configs/ecc.toml trained on `hoi synth homecare --seed 0` (6000 scenes);
#   stream: one person, 12 segments of 60 s at 5 Hz (eating, reading, working in
#           turn), each one held scene of `hoi synth homecare --seed 11` (never
#           trained on), every frame's positions jittered by SIGMA metres and each
#           object missed with probability 0.1 (scripts/smoothing.py stream);
#   figures: scripts/smoothing.py measure (steady = 5 s or more after a change).
# usage: scripts/smoothing.sh [SIGMA ...]   (default 0.1 0.15; python3, standard library)
# Writes target/smoothing/results.jsonl, one line per SIGMA and setting.
set -euo pipefail
cd "$(dirname "$0")/.."
hoi=target/release/hoi
py="python3 scripts/smoothing.py"
out=target/smoothing
mkdir -p "$out"
: >"$out/results.jsonl"
cargo build --release --locked -q
[ -f "$out/train.csv" ] || "$hoi" synth homecare --seed 0 --per-scenario 1000 --out "$out/train.csv" >/dev/null
[ -d "$out/run/checkpoints" ] ||
    "$hoi" train --quiet --config configs/ecc.toml --data "$out/train.csv" --out "$out/run"
"$hoi" synth homecare --seed 11 --per-scenario 10 --out "$out/scenes.csv" >/dev/null
settings=(
    ""
    "--set smoothing.method=hmm --set smoothing.switch_probability=0.01"
    "--set smoothing.method=hmm --set smoothing.switch_probability=0.0001"
    "--set smoothing.method=ema --set smoothing.alpha=0.1"
    "--set smoothing.method=ema --set smoothing.alpha=0.2"
    "--set smoothing.method=ema --set smoothing.alpha=0.3"
)
sigmas=("$@")
[ ${#sigmas[@]} -gt 0 ] || sigmas=(0.1 0.15)
for s in "${sigmas[@]}"; do
    $py stream "$out/scenes.csv" "$out/stream.csv" --segments 12 --sigma "$s" --seed 1
    for setting in "${settings[@]}"; do
        # shellcheck disable=SC2086 # the setting is flags, split on purpose
        "$hoi" infer --run "$out/run" --input - $setting <"$out/stream.csv" >"$out/answers.csv" 2>/dev/null
        name=${setting:-none}
        name=${name//--set smoothing./}
        line=$($py measure "$out/stream.csv" "$out/answers.csv")
        echo "{\"sigma\":$s,\"setting\":\"${name}\",${line#\{}" | tee -a "$out/results.jsonl"
    done
done
