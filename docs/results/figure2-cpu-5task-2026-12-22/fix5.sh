#!/usr/bin/env bash
# after the dose: keep its aggregate, put the five-task spec back (the grid's binary, the env
# server of 144a69c) and rerun the two bin-picking cells whose eval failed at 11:44 (the env
# server could not import meshoptimizer while this session's working tree changed under it)
set -e
while ! grep -q "^dose end" /work/logs/dose.log; do sleep 10; done
O=<out>
mkdir -p /work/runs/dose-agg && cp $O/figure2.* /work/runs/dose-agg/
sed 's#^heetr = .*#heetr = "<heetr of e1a45fb>"#' /work/runs/keep5/figure2.toml > $O/figure2.toml
cd <repo>
echo "fix start $(date -u +%FT%TZ) load $(cat /proc/loadavg)"
RAYON_NUM_THREADS=1 <heetr of e1a45fb> sweep run $O/figure2.toml --launcher local -j 2
<heetr of e1a45fb> sweep aggregate $O/figure2.toml
echo "fix end $(date -u +%FT%TZ)"
