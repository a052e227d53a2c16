#!/usr/bin/env bash
# "Encode each frame once" benchmark (docs/BENCHMARKS.md): per-window vs fast path, burn (release
# bench_fast_paths) and the PyTorch twin (benches/pytorch_twin, cache|dedup) at equal work, in one
# command. The twin runs the windows the Rust sampler draws (`bench_fast_paths layout`: 10
# synthetic demos of 85-95 steps), so both encode the same images; each run interleaves the
# per-window and the fast step on the same batches, after one untimed warm-up step per side, and
# burn and PyTorch alternate point by point, ROUNDS times.
#   cache: fine-tuning step (encoder frozen, transformer all-but-last-1) on cached embeddings vs re-encoding
#   dedup: training step (all trains) encoding each distinct frame once vs every window's frames
# Usage: benches/run_fast_paths_bench.sh [steps=2] [rounds=1]
#   POINTS="bench:model:batch[:steps] ..." overrides the points; NICE=19 runs every command niced
#   (a shared machine); LOG=file keeps the output (default target/fast-paths-bench.log).
# Needs .venv-bench (benches/setup_bench_venv.sh). Ends with the table (benches/fast_paths_table.py).
set -euo pipefail
cd "$(dirname "$0")/.."
STEPS=${1:-2}; ROUNDS=${2:-1}
POINTS=${POINTS:-"cache:small:64 dedup:small:64 cache:paper:32 dedup:small:256 dedup:paper:64:1"}
N="nice -n ${NICE:-0}"
LOG=${LOG:-target/fast-paths-bench.log}
PY=.venv-bench/bin/python
[ -x "$PY" ] || { echo "no $PY: run benches/setup_bench_venv.sh first" >&2; exit 1; }
$N cargo build --release -p heetr-train --example bench_fast_paths
BIN=target/release/examples/bench_fast_paths
mkdir -p "$(dirname "$LOG")"
: > "$LOG"
{
  echo "# $(nproc) cores, load $(cut -d' ' -f1-3 /proc/loadavg), nice ${NICE:-0}, steps $STEPS, rounds $ROUNDS"
  echo "# points: $POINTS"
} | tee -a "$LOG"
for r in $(seq "$ROUNDS"); do
  for p in $POINTS; do
    IFS=: read -r bench model batch steps <<< "$p"
    steps=${steps:-$STEPS}
    lay=target/fast-paths-layout-$model-$batch-$steps.json
    $N $BIN layout "$model" "$batch" "$steps" > "$lay"
    echo "## round $r: $bench $model $batch x $steps steps, load $(cut -d' ' -f1-3 /proc/loadavg)" | tee -a "$LOG"
    $N $BIN "$bench" "$model" "$batch" "$steps" 2>&1 | tee -a "$LOG"
    $N $PY benches/pytorch_twin/heetr_twin.py "$bench" "$model" "$batch" "$steps" "$lay" 2>&1 | tee -a "$LOG"
  done
done
python3 benches/fast_paths_table.py "$LOG"
