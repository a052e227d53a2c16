#!/usr/bin/env bash
# Copies the measurement's outputs into docs/results/mixture-2026-12-22 with paths masked.
set -euo pipefail
X=<out>; S=$X/sweep; D=<repo>/docs/results/mixture-2026-12-22
mkdir -p "$D"/{results,data,pretrain}
mask() { sed -e "s|$X/heetr-dfc873e|<release heetr of dfc873e>|g; s|$X|<out>|g; s|<repo>|<repo>|g"; }
for c in "$S"/cells/*/; do id=$(basename "$c")
  [ -f "$c/results.json" ] && mask < "$c/results.json" > "$D/results/$id.json"
  [ -f "$c/run/data.json" ] && mask < "$c/run/data.json" > "$D/data/$id.data.json"
done
for p in "$S"/pretrain/*/; do t=$(basename "$p")
  for f in config.toml data.json metrics.jsonl run.json; do mask < "$p/run/$f" > "$D/pretrain/$t.$f"; done
done
for f in collect.sh spec.sh run.sh control.sh ms07.sh paired.py export.sh collect.log run.log control.log ms07.log suggest-ms07-door-lock.toml suggest-ms07-box-close.toml suggest-ms07-door-lock.txt suggest-ms07-box-close.txt suggest-ms07-door-lock.json suggest-ms07-box-close.json mix-door-lock.toml mix-box-close.toml \
  families.toml suggest-door-lock.toml suggest-box-close.toml suggest-door-lock.txt suggest-box-close.txt \
  suggest-door-lock.json suggest-box-close.json; do mask < "$X/$f" > "$D/$f"; done
for f in "$S"/mix-*.{md,csv,json,png}; do [ -f "$f" ] && { case $f in *.png) cp "$f" "$D/";; *) mask < "$f" > "$D/$(basename "$f")";; esac; }; done
python3 "$X/paired.py" "$S" | mask > "$D/paired.txt"
echo "exported to $D"
