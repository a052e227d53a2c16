#!/usr/bin/env bash
# Follow-up, 2026-12-22: the centre crop (embedding_crops = 0) at the demo's recipe (25 demos,
# 4,000 steps), seeds 0 and 1, val, cap 500: paired with d25-s0/s1 (8 crops).
set -euo pipefail
H=${H:-$PWD/target/release/heetr}
D=${D:?set D to a fresh folder for the data, runs and evals}
cd "$(dirname "$0")/../../.."
t() { local s=$(date +%s.%N); "$@"; echo "TIME $(echo "$(date +%s.%N) - $s" | bc) s: ${*:1:3} (load $(cut -d' ' -f1-3 /proc/loadavg))"; }
for s in 0 1; do
  t $H finetune --config configs/metaworld/finetune-cpu.toml --init $D/runs/pre --out $D/runs/d25c0-s$s \
    --set datasets.0.path=$D/target25 --set datasets.0.filter.shortest=25 --set train.steps=4000 --set train.seed=$s --set train.embedding_crops=0
  t $H eval --checkpoint $D/runs/d25c0-s$s --task door-lock --split val --episodes 20 --max-steps 500 --workers 2 --out $D/eval/d25c0-s$s-val
done
echo "END $(date)"
