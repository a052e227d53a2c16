#!/usr/bin/env bash
# after the five-task grid's bin-picking cells: keep its aggregate, then the door-lock + box-close
# dose response {0, 135, 840} over the same out dir (the scripts of 144a69c, the grid's binary)
while ! grep -q "^phase 3 end" /work/logs/grid3.log; do sleep 10; done
O=<out>
mkdir -p /work/runs/keep5
cp $O/figure2.* /work/runs/keep5/
cd <repo>
echo "dose start $(date -u +%FT%TZ) load $(cat /proc/loadavg)"
( while sleep 60; do echo "$(date +%H:%M:%S) $(cat /proc/loadavg)"; done ) > /work/logs/dose-load.log &
LP=$!
HEETR=<heetr of e1a45fb> HEETR_PYTHON=<repo>/.venv/bin/python /usr/bin/time -v \
  scripts/figure2.sh --budget cpu --out $O --tasks door-lock,box-close --md-doses 135
rc=$?
kill $LP
echo "dose end $(date -u +%FT%TZ) rc $rc"
