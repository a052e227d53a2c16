#!/usr/bin/env bash
# heetr-core benchmark: burn-flex with HEETR's CPU kernels, the same binary on burn's own ops
# (HEETR_KERNELS=burn), optionally an older build (BASE=path/to/bench_train), and the PyTorch
# twin: same configs, same machine, one command. Runs are interleaved ROUNDS times and the
# rounds' medians are what docs/BENCHMARKS.md reports (benches/core_table.py prints them).
# Usage: [BASE=bin] benches/run_core_bench.sh [paper_batch=2] [small_batch=16] [steps=3] [rounds=3] > log
set -euo pipefail
cd "$(dirname "$0")/.."
PB=${1:-2}; SB=${2:-16}; STEPS=${3:-3}; ROUNDS=${4:-3}
PY=.venv-bench/bin/python
cargo build --release -p heetr-core --example bench_train >&2
BIN=target/release/examples/bench_train
tag() { sed "s/^{/{\"side\":\"$1\",\"round\":$r,/"; }
for r in $(seq "$ROUNDS"); do
  for model in small paper; do
    b=$([ $model = paper ] && echo "$PB" || echo "$SB")
    $BIN train $model "$b" "$STEPS" | tag heetr
    HEETR_KERNELS=burn $BIN train $model "$b" "$STEPS" | tag burn
    if [ -n "${BASE:-}" ]; then "$BASE" train $model "$b" "$STEPS" | tag base; fi
    $PY benches/pytorch_twin/heetr_twin.py train $model "$b" "$STEPS" | tag pytorch
  done
  $BIN infer paper 20 | tag heetr
  HEETR_KERNELS=burn $BIN infer paper 20 | tag burn
  if [ -n "${BASE:-}" ]; then "$BASE" infer paper 20 | tag base; fi
  $PY benches/pytorch_twin/heetr_twin.py infer paper 20 | tag pytorch
done
