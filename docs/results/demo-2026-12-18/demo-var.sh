#!/usr/bin/env bash
set -euo pipefail
H=$HEETR; D=<exp>/demo; cd /work/main
t() { local s=$(date +%s.%N); "$@"; echo "TIME $(echo "$(date +%s.%N) - $s" | bc) s: ${*:1:3} (load $(cut -d' ' -f1-3 /proc/loadavg))"; }
# variant name, then finetune --set args
run() { local name=$1; shift
  t $H finetune --config configs/metaworld/finetune-cpu.toml --init $D/runs/pre-1000 --out $D/runs/$name --set datasets.0.path=$D/target --set datasets.0.filter.shortest=25 "$@"
  t $H eval --checkpoint $D/runs/$name --task door-lock --split val --episodes 20 --max-steps 250 --workers 2 --out $D/eval-$name-val
}
run ft-s4000 --set train.steps=4000
run ft-seed1 --set train.seed=1
