#!/usr/bin/env bash
# heetr-core benchmark: burn-flex (release) and the PyTorch twin, same configs, same machine, one
# command. Runs are interleaved ROUNDS times (the machine is shared: interleaving spreads load
# spikes over both sides); docs/BENCHMARKS.md reports the median over rounds.
# Usage: benches/run_core_bench.sh [paper_batch=2] [small_batch=16] [steps=3] [rounds=3]
set -euo pipefail
cd "$(dirname "$0")/.."
PB=${1:-2}; SB=${2:-16}; STEPS=${3:-3}; ROUNDS=${4:-3}
PY=.venv-bench/bin/python
cargo build --release -p heetr-core --example bench_train
BIN=target/release/examples/bench_train
for r in $(seq "$ROUNDS"); do
  for model in small paper; do
    b=$([ $model = paper ] && echo "$PB" || echo "$SB")
    $BIN train $model "$b" "$STEPS"
    HEETR_GEMM_CONV=0 $BIN train $model "$b" "$STEPS"
    $PY benches/pytorch_twin/heetr_twin.py train $model "$b" "$STEPS"
  done
done
$BIN infer paper 20
$PY benches/pytorch_twin/heetr_twin.py infer paper 20
