#!/usr/bin/env bash
# Figure 2 cpu, door-lock + box-close collection, pretrainings heetr / no-video / heetr-md135,
# phase 1 = the door-lock cells of the three pretrained methods.
set -euo pipefail
cd <repo>
export HEETR=<release heetr>
OUT=<repo>/runs/figure2-cpu-dose
mkdir -p $OUT
ids=pretrain.heetr,pretrain.no-video,pretrain.heetr-md135
for m in heetr no-video heetr-md135; do for d in 5 10 25; do for s in 0 1 2; do ids="$ids,$m.door-lock-v3.d$d.s$s"; done; done; done
{
echo "START $(date +%s) $(date) load $(cat /proc/loadavg)"
scripts/figure2.sh --budget cpu --tasks door-lock,box-close --md-doses 135 --out $OUT -- --only "$ids"
echo "END $(date +%s) $(date) load $(cat /proc/loadavg)"
} 2>&1 | tee -a $OUT/run.log
