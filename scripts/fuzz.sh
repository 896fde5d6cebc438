#!/usr/bin/env bash
# Runs every fuzz target for SECONDS each (default 30), one after another, on
# the stable toolchain: `-s none` builds without a sanitizer (hoi forbids unsafe
# code; the fuzzers look for panics, overflows, hangs and runaway memory), which
# is what lets cargo fuzz run without nightly.
#
# Build time: cargo fuzz compiles release builds with one codegen unit per
# crate (for ThinLTO's sake), which made the instrumented burn build 34 min of
# a 2-core CI run. `--codegen-units 16` and `opt-level = 1` (fuzz/Cargo.toml)
# trade some executions per second for a build of minutes. `build` and `run`
# must get the same options, or `run` rebuilds everything with its defaults.
#
#   scripts/fuzz.sh            # 30 s per target (CI)
#   scripts/fuzz.sh 600        # 10 min per target
#   scripts/fuzz.sh 600 wire   # one target
#
# New inputs that reach new code go to fuzz/corpus/<target> (ignored by git);
# fuzz/seeds/<target> are the committed seeds. A crash stops the script with
# the input saved under fuzz/artifacts/<target>/ and a non-zero exit.
set -euo pipefail
cd "$(dirname "$0")/../fuzz"
seconds=${1:-30}
shift || true
targets=("$@")
[ ${#targets[@]} -gt 0 ] || targets=(canonical_csv wide_csv config checkpoint checkpoint_card wire ros2_cdr)
command -v cargo-fuzz >/dev/null || cargo install cargo-fuzz --locked --version 0.13.2
opts=(-s none --codegen-units 16)
cargo fuzz build "${opts[@]}"
for t in "${targets[@]}"; do
  mkdir -p "corpus/$t"
  log="corpus/$t.log"
  if ! cargo fuzz run "${opts[@]}" "$t" "corpus/$t" "seeds/$t" -- \
      -max_total_time="$seconds" -rss_limit_mb=2048 -timeout=10 -print_final_stats=1 >"$log" 2>&1; then
    tail -40 "$log"
    echo "fuzz $t: FAILED (input in fuzz/artifacts/$t/, log in fuzz/$log)"
    exit 1
  fi
  runs=$(grep -o 'stat::number_of_executed_units: *[0-9]*' "$log" | grep -o '[0-9]*$' || echo "?")
  echo "fuzz $t: ${seconds}s, $runs runs, 0 crashes, corpus $(ls "corpus/$t" | wc -l) inputs"
done
