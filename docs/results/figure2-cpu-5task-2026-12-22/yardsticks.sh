#!/usr/bin/env bash
# free yardsticks for the grid's four finished tasks, fitted on exactly the cells' training demos (the N shortest of the 25)
set -e
cd <repo>
O=<out>; D=docs/results/figure2-cpu-5task-2026-12-22/yardsticks
mkdir -p $D
target/release/heetr collect metaworld --split test --tasks door-lock,door-unlock,hand-insert,box-close --episodes 10 --only-successful --workers 2 --python .venv/bin/python --out $O/data/test-demos
for t in door-lock door-unlock hand-insert box-close; do for n in 5 10 25; do
  .venv/bin/python scripts/yardsticks.py --train $O/data/target --test $O/data/test-demos --task $t-v3 --shortest $n --json $D/$t-d$n.json
done; done
