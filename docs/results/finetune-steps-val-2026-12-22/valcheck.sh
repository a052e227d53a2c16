#!/usr/bin/env bash
# The fine-tuning's step count rechecked on val starts: every kept checkpoint (steps 1500 and
# 2000) of the grid's pretrained door-lock and box-close cells, on val variations 0..9
# (the grid's binary and env server; 2 evals at a time, one rayon thread each).
O=<grid out>; V=<out>
mkdir -p $V
cd <repo>
echo "valcheck start $(date -u +%FT%TZ) load $(cat /proc/loadavg)"
for m in no-video heetr; do for t in door-lock box-close; do for d in 5 10 25; do for s in 0 1 2; do
  echo "$m.$t-v3.d$d.s$s $t $s"; done; done; done; done |
  RAYON_NUM_THREADS=1 xargs -P 2 -L 1 bash -c '[ -f '$V'/$0/results.json ] || <heetr of e1a45fb> eval --checkpoint '$O'/cells/$0/run --task $1 --episodes 10 --max-steps 250 --split val --every-checkpoint --expert-cache '$V'/expert-cache --seed $2 --device cpu --python <repo>/.venv/bin/python --out '$V'/$0 > '$V'/$0.log 2>&1 && echo "done $0 $(date +%H:%M:%S)"'
echo "valcheck end $(date -u +%FT%TZ) load $(cat /proc/loadavg)"
