#!/usr/bin/env bash
# heetr-core benchmark: burn-flex with HEETR's CPU kernels, the same binary on burn's own ops
# (HEETR_KERNELS=burn), optionally an older build (BASE=path/to/bench_train), and the PyTorch
# twin: same configs, same machine, one command. Runs are interleaved ROUNDS times and the
# rounds' medians are what docs/BENCHMARKS.md reports (benches/core_table.py prints them). The
# order of the sides alternates by round ("position" in each line: 1 = ran first).
# Usage: [BASE=bin] [SIDES="heetr pytorch"] benches/run_core_bench.sh [paper_batch=2] [small_batch=16] [steps=3] [rounds=3] > log
set -euo pipefail
cd "$(dirname "$0")/.."
PB=${1:-2}; SB=${2:-16}; STEPS=${3:-3}; ROUNDS=${4:-3}
PY=.venv-bench/bin/python
cargo build --release -p heetr-core --example bench_train >&2
BIN=target/release/examples/bench_train
tag() { sed "s/^{/{\"side\":\"$1\",\"round\":$r,\"position\":$2,/"; }
# One side's run of `mode model arg...`; PyTorch runs the twin.
side() {
  local who=$1; shift
  case $who in
    heetr) $BIN "$@" ;;
    burn) HEETR_KERNELS=burn $BIN "$@" ;;
    base) "$BASE" "$@" ;;
    pytorch) $PY benches/pytorch_twin/heetr_twin.py "$@" ;;
  esac
}
SIDES=${SIDES:-heetr burn${BASE:+ base} pytorch}
REVERSED=$(echo "$SIDES" | tr ' ' '\n' | tac | tr '\n' ' ')
# The sides run in one order on odd rounds and the reverse on even ones: where a side sits in a
# round moves its time by 5-15 % on this machine (docs/BENCHMARKS.md), so run an even number.
for r in $(seq "$ROUNDS"); do
  order=$([ $((r % 2)) = 1 ] && echo "$SIDES" || echo "$REVERSED")
  for model in small paper; do
    b=$([ $model = paper ] && echo "$PB" || echo "$SB")
    i=0; for s in $order; do i=$((i + 1)); side "$s" train $model "$b" "$STEPS" | tag "$s" $i; done
  done
  i=0; for s in $order; do i=$((i + 1)); side "$s" infer paper 20 | tag "$s" $i; done
done
