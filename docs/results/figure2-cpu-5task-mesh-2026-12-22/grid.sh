#!/usr/bin/env bash
# Figure 2 cpu budget, all five target tasks, from nothing at the default --mesh-detail 0.1,
# release heetr of 77b3809, from a worktree of 77b3809, nothing else running.
cd <repo>
echo "grid start $(date -u +%FT%TZ) commit 77b3809 load $(cat /proc/loadavg)"
( while sleep 60; do echo "$(date +%H:%M:%S) $(cat /proc/loadavg)"; done ) > /work/logs/grid5-load.log &
LP=$!
HEETR=<heetr of 77b3809> HEETR_PYTHON=<repo>/.venv/bin/python /usr/bin/time -v \
  scripts/figure2.sh --budget cpu --out <out>
rc=$?
kill $LP
echo "grid end $(date -u +%FT%TZ) rc $rc"
