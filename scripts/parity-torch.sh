#!/usr/bin/env bash
# The release check: hoi's exports loaded into real PyTorch Geometric / PyTorch
# modules give hoi's probabilities to 1e-5, for the three models (ECC, GCN-GRU,
# GATv2). Needs torch and torch_geometric (pip install torch torch_geometric);
# CI runs the plain-Python references in tests/reference/ instead, because
# torch is too heavy for it.
#
#   scripts/parity-torch.sh            # trains three small runs under a temp dir
#   PYTHON=target/torch/bin/python scripts/parity-torch.sh   # torch in a venv
#                                      # (the default when target/torch exists)
#   HOI=path/to/hoi scripts/parity-torch.sh                  # that binary, no build
set -euo pipefail
cd "$(dirname "$0")/.."
if [ -z "${PYTHON:-}" ]; then
  if [ -x target/torch/bin/python ]; then PYTHON=target/torch/bin/python; else PYTHON=python3; fi
fi
"$PYTHON" -c "import torch, torch_geometric" 2>/dev/null || {
  echo "parity-torch: $PYTHON needs torch and torch_geometric (pip install torch torch_geometric)"; exit 2; }
if [ -n "${HOI:-}" ]; then hoi=$HOI; else cargo build --release --locked; hoi=target/release/hoi; fi
dir=$(mktemp -d)
trap 'rm -rf "$dir"' EXIT
# ECC: the seed's NNConvNet (one-Linear edge network, mean, max pooling, fc 64).
"$hoi" synth homecare --per-scenario 40 --seed 3 --out "$dir/h.csv"
cat > "$dir/ecc.toml" <<'TOML'
[data]
val_fraction = 0.0
[ecc]
embedding_dim = 16
widths = [8, 12]
fc = [64]
[train]
epochs = 3
batch_size = 64
TOML
"$hoi" train --quiet --config "$dir/ecc.toml" --data "$dir/h.csv" --out "$dir/ecc"
"$hoi" export --run "$dir/ecc" --format safetensors --out "$dir/ecc-export"
"$hoi" synth homecare --per-scenario 10 --seed 4 --out "$dir/fresh.csv"
"$hoi" infer --format jsonl --run "$dir/ecc" --input "$dir/fresh.csv" > "$dir/ecc.jsonl"
"$PYTHON" tests/reference/ecc_torch.py "$dir/ecc-export" "$dir/fresh.csv" "$dir/ecc.jsonl"
# GCN-GRU: GCNConv + torch.nn.GRU + Linear.
"$hoi" synth factory --sequences 16 --robots 3 --frame-step 3 --out "$dir/f.csv"
cat > "$dir/gru.toml" <<'TOML'
model = "gcn-gru"
[data]
anchor = "person"
min_nodes = 1
[sequence]
history = 2
stride = 3
every = 6
[gcn]
embedding_dim = 8
widths = [16, 16]
[temporal]
hidden = 16
[train]
epochs = 2
[confidence]
calibrate = true   # so that softmax(logits / T) is compared too
TOML
"$hoi" train --quiet --config "$dir/gru.toml" --data "$dir/f.csv" --out "$dir/gru"
"$hoi" export --run "$dir/gru" --format safetensors --out "$dir/gru-export"
"$hoi" infer --format jsonl --run "$dir/gru" --input "$dir/f.csv" > "$dir/gru.jsonl"
"$PYTHON" tests/reference/gcn_gru_torch.py "$dir/gru-export" "$dir/f.csv" "$dir/gru.jsonl"
# GATv2: GATv2Conv (self loops in the graph, relative positions as edge_attr),
# max pooling, the same head.
cat > "$dir/gat.toml" <<'TOML'
model = "gat"
[data]
val_fraction = 0.0
[gat]
embedding_dim = 16
heads = 2
widths = [8, 8]
fc = [32]
[train]
epochs = 3
batch_size = 64
TOML
"$hoi" train --quiet --config "$dir/gat.toml" --data "$dir/h.csv" --out "$dir/gat"
"$hoi" export --run "$dir/gat" --format safetensors --out "$dir/gat-export"
"$hoi" infer --format jsonl --run "$dir/gat" --input "$dir/fresh.csv" > "$dir/gat.jsonl"
"$PYTHON" tests/reference/gat_torch.py "$dir/gat-export" "$dir/fresh.csv" "$dir/gat.jsonl"
echo "parity-torch: the three models within 1e-5 of real PyTorch"
