#!/usr/bin/env bash
# Two Figure 2 scratch cells side by side, one rayon thread each; prints both jobs' throughput.
# Usage (repo root): DATA=<target data dir> docs/results/figure2-cpu-weight-in-place/side-by-side.sh HEETR_BIN TAG
H=$1; tag=$2
for j in 1 2; do
  rm -rf /tmp/sbs-$j
  RAYON_NUM_THREADS=1 $H pretrain --config configs/figure2/scratch-cpu.toml --out /tmp/sbs-$j \
    --set datasets.0.path=${DATA:-runs/figure2-cpu-f84/data/target} --set train.steps=60 \
    --set train.validate_every=0 --set train.health_every=0 --set train.checkpoint_every=60 --set train.warmup_steps=10 --set train.seed=$j > /tmp/sbs-$j.log 2>&1 &
done
wait
echo "$tag $(grep -o 'throughput: [0-9.]*' /tmp/sbs-1.log) $(grep -o 'throughput: [0-9.]*' /tmp/sbs-2.log)"
