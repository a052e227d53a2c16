#!/usr/bin/env bash
# Door-lock, HEETR vs HEETR (no video), 3 pretraining draws x 3 fine-tuning seeds, 5 and 10 demos.
# Phase 1: collection + the 6 pretrainings + the 10-demo cells; phase 2: the 5-demo cells.
set -euo pipefail
cd <repo>
export HEETR=<release heetr of 2ad238d> HEETR_PYTHON=<repo>/.venv/bin/python
OUT=<out>
ids() { # $1 = demos
  for m in heetr no-video; do for p in 0 1 2; do for s in 0 1 2; do
    printf '%s.door-lock-v3.d%s.p%s.s%s,' $m $1 $p $s; done; done; done
}
PRE=pretrain.heetr.p0,pretrain.no-video.p0,pretrain.heetr.p1,pretrain.no-video.p1,pretrain.heetr.p2,pretrain.no-video.p2
echo "[pseeds] phase 1 start $(date -u +%FT%TZ)"
scripts/figure2.sh --budget cpu --tasks door-lock --pretrain-seeds 3 --out $OUT -- --only "$PRE,$(ids 10 | sed 's/,$//')" || echo "[pseeds] phase 1 exit $?"
echo "[pseeds] phase 2 start $(date -u +%FT%TZ)"
scripts/figure2.sh --budget cpu --tasks door-lock --pretrain-seeds 3 --out $OUT -- --only "$(ids 5 | sed 's/,$//')" || echo "[pseeds] phase 2 exit $?"
echo "[pseeds] done $(date -u +%FT%TZ)"
