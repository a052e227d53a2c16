#!/usr/bin/env bash
# Issue 25's measurement, end to end after collect.sh: 8 pretrainings, the two suggestions, 24 cells.
set -euo pipefail
X=${X:-<out>}; R=<repo>; cd "$R"
H=${HEETR:-$X/heetr-dfc873e}; export RAYON_NUM_THREADS=1
say() { echo "[mix25] $* $(date -u +%FT%TZ) load $(cut -d' ' -f1-3 /proc/loadavg)"; }
DL=$X/mix-door-lock.toml; BC=$X/mix-box-close.toml
say "round 1: hand-set.p0 + uniform.p0"
"$H" sweep run "$DL" -j 2 --only pretrain.hand-set.p0,pretrain.uniform.p0
# The suggester reads the candidates' paths from the config: this run's data.
sed -e "s|data/metaworld/md-pretrain|$X/data/md-pretrain|; s|data/metaworld/ms-pretrain|$X/data/ms-pretrain|" \
  configs/metaworld/pretrain-heetr-cpu-families.toml > "$X/families.toml"
for t in door-lock box-close; do
  mkdir -p "$X/target-$t"; cp "$X"/data/target/$t-v3_train_*.mcap "$X/target-$t/"
  say "suggest for $t (the hand-set p0 encoder, all 25 $t demos, defaults)"
  "$H" data mixture --config "$X/families.toml" \
    --checkpoint "$X/sweep/pretrain/hand-set.p0/run" --target "$X/target-$t" \
    --out "$X/suggest-$t.toml" --json "$X/suggest-$t.json" | tee "$X/suggest-$t.txt"
done
say "round 2: suggested-*.p0"
"$H" sweep run "$DL" --only pretrain.suggested-door-lock.p0 & P1=$!
"$H" sweep run "$BC" --only pretrain.suggested-box-close.p0 & P2=$!
wait $P1; wait $P2
say "round 3: hand-set.p1 + uniform.p1"
"$H" sweep run "$DL" -j 2 --only pretrain.hand-set.p1,pretrain.uniform.p1
say "round 4: suggested-*.p1"
"$H" sweep run "$DL" --only pretrain.suggested-door-lock.p1 & P1=$!
"$H" sweep run "$BC" --only pretrain.suggested-box-close.p1 & P2=$!
wait $P1; wait $P2
say "cells: door-lock"
"$H" sweep run "$DL" -j 2
say "cells: box-close"
"$H" sweep run "$BC" -j 2
"$H" sweep aggregate "$DL"; "$H" sweep aggregate "$BC"
say "done"
