#!/usr/bin/env bash
# The video loss on held-out MD videos (and the target tasks' test demos), normalized by copying the
# current embedding: `heetr score` on the pretrainings of the full-mesh grid (heetr, no-video,
# heetr-md135) and of the 0.1-mesh grid (heetr, no-video). Held-out MD videos: 2 per MD task on
# *val* starts (variations the pretrainings never saw), rendered as each grid's data was.
set -euo pipefail
H=${HEETR:-<repo>/target/release/heetr}
PY=<repo>/.venv/bin/python
MS=pick-out-of-hole,door-open,pick-place-wall
R=<repo>/docs/results/score-2026-12-22
mkdir -p $R
cd "<repo>"   # a worktree of the commit that ran the grids
for g in fig2-5task:1 fig2-5task-mesh:0.1; do
  O=/work/runs/${g%%:*}; M=${g##*:}
  echo "== $O (mesh detail $M) $(date -u +%FT%TZ) load $(cat /proc/loadavg)"
  $H collect metaworld --benchmark ml45-train --exclude $MS --episodes 2 --split val --modalities video \
    --only-successful --workers 2 --mesh-detail $M --python $PY --out $O/data/md-val
  $H collect metaworld --split test --tasks door-lock,door-unlock,hand-insert,bin-picking,box-close \
    --episodes 10 --only-successful --workers 2 --mesh-detail $M --python $PY --out $O/data/test-demos
  C=(); for p in $O/pretrain/*/run; do C+=(--checkpoint "$p"); done
  $H score "${C[@]}" --data md-val=$O/data/md-val --data md-train=$O/data/md-pretrain \
    --data ms-train=$O/data/ms-pretrain --data target-test=$O/data/test-demos \
    --windows 1024 --json $R/${g%%:*}.json | tee $R/${g%%:*}.txt
done
echo "== end $(date -u +%FT%TZ)"
