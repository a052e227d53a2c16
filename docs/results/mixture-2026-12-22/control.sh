#!/usr/bin/env bash
# The control arm (ms-matched) after run.sh: door-lock first, then box-close.
set -euo pipefail
X=${X:-<out>}; R=<repo>; cd "$R"
H=${HEETR:-$X/heetr-dfc873e}; export RAYON_NUM_THREADS=1
say() { echo "[mix25] $* $(date -u +%FT%TZ) load $(cut -d' ' -f1-3 /proc/loadavg)"; }
for t in door-lock box-close; do
  say "control $t: pretrain.ms-matched-$t.p0 + p1"
  "$H" sweep run "$X/mix-$t.toml" -j 2 --only pretrain.ms-matched-$t.p0,pretrain.ms-matched-$t.p1
  say "control $t: cells"
  "$H" sweep run "$X/mix-$t.toml" -j 2
  "$H" sweep aggregate "$X/mix-$t.toml"
done
say "control done"
