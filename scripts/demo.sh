#!/usr/bin/env bash
# The main job end to end: generate the homecare dataset, train the seed's ECC
# setup (configs/ecc.toml: 4000 train / 2000 test, 100 epochs), then evaluate the
# trained model on a freshly generated set it has never seen and show the
# confusion matrix. Run from the repository root: bash scripts/demo.sh
set -euo pipefail
cd "$(dirname "$0")/.."
command -v cargo >/dev/null || { echo "needs the Rust toolchain: https://rustup.rs"; exit 1; }
# The demo needs the CPU backend only: a build without the GPU stack, Zenoh
# and ROS 2 is the quickest way to a first result. `cargo build --release
# --locked` (or the tests) later builds every command, reusing most of it.
cargo build --release --locked --no-default-features
hoi=target/release/hoi
$hoi synth homecare --out datasets/homecare.csv
$hoi train --config configs/ecc.toml --out runs/ecc --force
$hoi synth homecare --seed 1 --per-scenario 200 --out datasets/homecare-fresh.csv
$hoi eval --run runs/ecc --data datasets/homecare-fresh.csv
echo
echo "images: runs/ecc/loss.svg runs/ecc/accuracy.svg runs/ecc/test/confusion.svg runs/ecc/eval/homecare-fresh/confusion.svg"
