#!/usr/bin/env bash
# waits for the release build, then the five-task cpu grid from nothing, timed
cd <repo>
while ! grep -q '^real' /work/logs/setup.log; do sleep 10; done
echo "build done: $(grep real /work/logs/setup.log)"
echo "start $(date -u +%FT%TZ) commit $(git rev-parse --short HEAD) load $(cat /proc/loadavg)"
( while sleep 60; do echo "$(date +%H:%M:%S) $(cat /proc/loadavg)"; done ) > /work/logs/grid-load.log &
LP=$!
/usr/bin/time -v scripts/figure2.sh --budget cpu --out <out>
rc=$?
kill $LP
echo "end $(date -u +%FT%TZ) rc $rc"
