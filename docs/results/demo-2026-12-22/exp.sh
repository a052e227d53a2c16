#!/usr/bin/env bash
# Demo recipe, 2026-12-22: choose on val (20 val starts, 500-step cap, Meta-World's own; the
# 250-step numbers come from first_success), report test once for the chosen recipe.
# Also: 8 cached crops vs the centre crop on val (finetune-cpu.toml at 10 demos, 3 seeds).
set -euo pipefail
H=${H:-$PWD/target/release/heetr}
D=${D:?set D to a fresh folder for the data, runs and evals}
cd "$(dirname "$0")/../../.."
t() { local s=$(date +%s.%N); "$@"; echo "TIME $(echo "$(date +%s.%N) - $s" | bc) s: ${*:1:3} (load $(cut -d' ' -f1-3 /proc/loadavg))"; }
echo "START $(date) load $(cat /proc/loadavg)"
MS=pick-out-of-hole,door-open,pick-place-wall
t $H collect metaworld --benchmark ml45-train --exclude $MS --episodes 1 --modalities video --only-successful --workers 2 --out $D/md
t $H collect metaworld --tasks $MS --episodes 15 --only-successful --workers 2 --out $D/ms
t $H collect metaworld --tasks door-lock --episodes 25 --only-successful --workers 2 --out $D/target25
t $H collect metaworld --tasks door-lock --episodes 50 --only-successful --workers 2 --out $D/target50
t $H collect metaworld --split test --tasks door-lock --episodes 10 --only-successful --workers 2 --out $D/test-demos
t $H pretrain --config configs/metaworld/pretrain-heetr-cpu.toml --out $D/runs/pre --set datasets.0.path=$D/md --set datasets.1.path=$D/ms --set train.steps=1000
ft() { local name=$1 data=$2 n=$3; shift 3
  t $H finetune --config configs/metaworld/finetune-cpu.toml --init $D/runs/pre --out $D/runs/$name \
    --set datasets.0.path=$D/$data --set datasets.0.filter.shortest=$n "$@"
}
ev() { local name=$1 cap=$2
  t $H eval --checkpoint $D/runs/$name --task door-lock --split val --episodes 20 --max-steps $cap --workers 2 --out $D/eval/$name-val
}
for s in 0 1; do
  ft d25-s$s target25 25 --set train.steps=4000 --set train.seed=$s; ev d25-s$s 500
  ft d50-s$s target50 50 --set train.steps=4000 --set train.seed=$s; ev d50-s$s 500
done
for s in 0 1 2; do
  ft crop8-s$s target25 10 --set train.seed=$s; ev crop8-s$s 250
  ft crop0-s$s target25 10 --set train.seed=$s --set train.embedding_crops=0; ev crop0-s$s 250
done
echo "END $(date)"
