#!/usr/bin/env bash
# "Encode each frame once" benchmark (docs/BENCHMARKS.md): per-window vs fast path, interleaved step by
# step inside each run, release build, 10 synthetic demos of 85-95 steps.
#   cache: fine-tuning step (encoder frozen, transformer all-but-last-1) on cached embeddings vs re-encoding
#   dedup: training step (all trains) encoding each distinct frame once vs every window's frames
# Usage: benches/run_fast_paths_bench.sh [steps=2]
set -euo pipefail
cd "$(dirname "$0")/.."
STEPS=${1:-2}
cargo build --release -p heetr-train --example bench_fast_paths
BIN=target/release/examples/bench_fast_paths
echo "# $(nproc) cores, load $(cut -d' ' -f1-3 /proc/loadavg)"
$BIN cache small 64 "$STEPS"
$BIN dedup small 64 "$STEPS"
$BIN dedup small 256 "$STEPS"
$BIN cache paper 32 "$STEPS"
$BIN dedup paper 64 1
