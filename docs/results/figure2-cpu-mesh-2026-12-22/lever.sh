#!/usr/bin/env bash
# the mesh-detail lever, measured: render times on the idle machine, then one Figure 2 panel
# (door-lock) of the cpu budget from nothing at --mesh-detail 0.1 (collection included), timed
while ! grep -q "^fix end" <the five-task grid fix5.log>; do sleep 10; done
cd <repo>
echo "bench_render start $(date -u +%FT%TZ) load $(cat /proc/loadavg)"
(cd python && <repo>/.venv/bin/python -m heetr_env.bench_render --frames 100) > <repo>/docs/results/mesh-detail-2026-12-22/bench-render.jsonl
echo "panel start $(date -u +%FT%TZ) commit fab7ea4 load $(cat /proc/loadavg)"
( while sleep 60; do echo "$(date +%H:%M:%S) $(cat /proc/loadavg)"; done ) > load.log &
LP=$!
HEETR=<heetr of fab7ea4> HEETR_PYTHON=<repo>/.venv/bin/python /usr/bin/time -v \
  scripts/figure2.sh --budget cpu --tasks door-lock --out <out>
rc=$?
kill $LP
echo "panel end $(date -u +%FT%TZ) rc $rc"
