#!/usr/bin/env bash
# heetr-core benchmark: burn (release) and the PyTorch twin, same configs, same machine, one command.
# Usage: benches/run_core_bench.sh [paper_batch] [small_batch] [steps]
set -euo pipefail
cd "$(dirname "$0")/.."
PB=${1:-2}; SB=${2:-16}; STEPS=${3:-5}
PY=.venv-bench/bin/python
cargo build --release -p heetr-core --example bench_train
BIN=target/release/examples/bench_train
for model in small paper; do
  b=$([ $model = paper ] && echo "$PB" || echo "$SB")
  $BIN train $model "$b" "$STEPS"
  $PY benches/pytorch_twin/heetr_twin.py train $model "$b" "$STEPS"
done
$BIN infer paper 20
$PY benches/pytorch_twin/heetr_twin.py infer paper 20
