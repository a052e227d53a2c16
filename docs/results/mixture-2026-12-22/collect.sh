#!/usr/bin/env bash
# Issue 25's measurement: the data, as scripts/figure2.sh --budget cpu collects it.
set -euo pipefail
cd <repo>
H=<repo>/target/release/heetr; PY=<repo>/.venv/bin/python; DATA=<out>/data
C=("$H" collect metaworld --only-successful --workers 2 --python "$PY")
echo "[collect] start $(date -u +%FT%TZ) load $(cut -d' ' -f1-3 /proc/loadavg)"
"${C[@]}" --tasks door-lock-v3,box-close-v3 --episodes 25 --out "$DATA/target"
"${C[@]}" --tasks pick-out-of-hole,door-open,pick-place-wall --episodes 15 --out "$DATA/ms-pretrain"
"${C[@]}" --benchmark ml45-train --exclude pick-out-of-hole,door-open,pick-place-wall --episodes 20 \
  --modalities video --out "$DATA/md-pretrain"
echo "[collect] done $(date -u +%FT%TZ) load $(cut -d' ' -f1-3 /proc/loadavg)"
