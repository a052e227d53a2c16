#!/usr/bin/env bash
# Demo recipe experiment: choose on val, report test.
set -euo pipefail
H=${H:-<exp>/target/release/heetr}
D=${D:-<exp>/demo}
PRE=${PRE:-1000}
NDEMO=${NDEMO:-25}
cd /work/main
t() { local s=$(date +%s.%N); "$@"; echo "TIME $(echo "$(date +%s.%N) - $s" | bc) s: ${*:1:3} (load $(cut -d' ' -f1-3 /proc/loadavg))"; }
echo "START $(date) load $(cat /proc/loadavg)"
t $H collect metaworld --benchmark ml45-train --exclude pick-out-of-hole,door-open,pick-place-wall --episodes 1 --modalities video --only-successful --workers 2 --out $D/md
t $H collect metaworld --tasks pick-out-of-hole,door-open,pick-place-wall --episodes 15 --only-successful --workers 2 --out $D/ms
t $H collect metaworld --tasks door-lock --episodes $NDEMO --only-successful --workers 2 --out $D/target
t $H pretrain --config configs/metaworld/pretrain-heetr-cpu.toml --out $D/runs/pre-$PRE --set datasets.0.path=$D/md --set datasets.1.path=$D/ms --set train.steps=$PRE
t $H finetune --config configs/metaworld/finetune-cpu.toml --init $D/runs/pre-$PRE --out $D/runs/ft-$PRE-$NDEMO --set datasets.0.path=$D/target --set "datasets.0.filter.shortest=$NDEMO"
for split in val test; do
  t $H eval --checkpoint $D/runs/ft-$PRE-$NDEMO --task door-lock --split $split --episodes 10 --max-steps 250 --workers 2 --out $D/eval-$PRE-$NDEMO-$split
done
echo "END $(date)"
