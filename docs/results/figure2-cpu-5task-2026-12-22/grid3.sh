#!/usr/bin/env bash
# phase 3 of the five-task grid: the same spec resumed for the 27 bin-picking cells (a later session, same build)
cd <repo>
echo "phase 3 start $(date -u +%FT%TZ) load $(cat /proc/loadavg)"
( while sleep 60; do echo "$(date +%H:%M:%S) $(cat /proc/loadavg)"; done ) >> /work/logs/grid-load.log &
LP=$!
RAYON_NUM_THREADS=1 target/release/heetr sweep run <out>/figure2.toml --launcher local -j 2
rc=$?
kill $LP
echo "phase 3 end $(date -u +%FT%TZ) rc $rc"
