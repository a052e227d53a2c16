#!/usr/bin/env bash
# the free yardsticks for bin-picking (the grid's fifth panel), as yardsticks.sh made the others
set -e
cd <repo>
O=<out>; D=<repo>/docs/results/figure2-cpu-5task-2026-12-22/yardsticks
<heetr of e1a45fb> collect metaworld --split test --tasks door-lock,door-unlock,hand-insert,bin-picking,box-close --episodes 10 --only-successful --workers 2 --python <repo>/.venv/bin/python --out $O/data/test-demos
for n in 5 10 25; do
  <repo>/.venv/bin/python scripts/yardsticks.py --train $O/data/target --test $O/data/test-demos --task bin-picking-v3 --shortest $n --json $D/bin-picking-d$n.json
done
