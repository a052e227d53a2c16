#!/usr/bin/env bash
# A/B of two bench_train builds (e.g. before and after a kernel change), interleaved: each round
# runs OLD then NEW (ORDER="new old" swaps them: run both orders, the second run of a pair tends
# to be the faster one on this machine) on the small and paper training steps and the paper eval
# steps. Build each side with its own CARGO_TARGET_DIR or copy the binary away between builds
# (docs/BENCHMARKS.md: a worktree sharing the target dir overwrites the other's artifacts).
# Usage: [ORDER="new old"] benches/ab_bench.sh OLD_BIN NEW_BIN [rounds=3] > log
#        python3 benches/ab_table.py log [more logs...]
set -euo pipefail
OLD=$1; NEW=$2; ROUNDS=${3:-3}
for r in $(seq "$ROUNDS"); do
  for side in ${ORDER:-old new}; do
    bin=$([ "$side" = old ] && echo "$OLD" || echo "$NEW")
    for args in "train small 16 3" "train paper 2 3" "infer paper 20"; do
      # shellcheck disable=SC2086
      "$bin" $args | sed "s/^{/{\"side\":\"$side\",\"order\":\"${ORDER:-old new}\",\"round\":$r,/"
    done
  done
done
