#!/usr/bin/env bash
# The arm RESULTS named next: the suggestion with MS held at the hand-set 0.7 (--floor/--cap ms=0.7).
set -euo pipefail
X=${X:-<out>}; R=<repo>; cd "$R"
H=${HEETR:-$X/heetr-dfc873e}; export RAYON_NUM_THREADS=1
say() { echo "[mix25] $* $(date -u +%FT%TZ) load $(cut -d' ' -f1-3 /proc/loadavg)"; }
for t in door-lock box-close; do
  say "suggest for $t with MS held at 0.7"
  "$H" data mixture --config "$X/families.toml" --checkpoint "$X/sweep/pretrain/hand-set.p0/run" \
    --target "$X/target-$t" --floor ms=0.7 --cap ms=0.7 \
    --out "$X/suggest-ms07-$t.toml" --json "$X/suggest-ms07-$t.json" | tee "$X/suggest-ms07-$t.txt"
done
"$X/spec.sh"
for t in door-lock box-close; do
  say "ms07 $t: pretrain.suggested-ms07-$t.p0 + p1"
  "$H" sweep run "$X/mix-$t.toml" -j 2 --only pretrain.suggested-ms07-$t.p0,pretrain.suggested-ms07-$t.p1
done
for t in door-lock box-close; do
  say "ms07 $t: cells"
  "$H" sweep run "$X/mix-$t.toml" -j 2
done
say "ms07 done"
