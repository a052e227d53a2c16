#!/usr/bin/env bash
# free yardsticks of the 0.1-mesh grid, fitted on exactly the cells' training demos (the N shortest of 25),
# scored on 10 test-start demos per task (collected at mesh detail 0.1 by docs/results/score-2026-12-22/score.sh)
set -e
O=${OUT:?set OUT=<the grid out dir>}; D=docs/results/figure2-cpu-5task-mesh-2026-12-22/yardsticks
for t in door-lock door-unlock hand-insert bin-picking box-close; do for n in 5 10 25; do
  .venv/bin/python scripts/yardsticks.py --train $O/data/target --test $O/data/test-demos --task $t-v3 --shortest $n --json $D/$t-d$n.json
done; done
