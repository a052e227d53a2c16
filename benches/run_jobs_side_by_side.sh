#!/usr/bin/env bash
# Jobs side by side (docs/BENCHMARKS.md): is one training job on all cores, or K jobs at once with
# cores / K rayon threads each, the faster way through a sweep on this machine? Trains the
# robosuite cpu model (configs/robosuite/bc-cpu.toml, from scratch, batch 16) for STEPS steps,
# first alone with every core, then K copies at once with RAYON_NUM_THREADS = cores / K, ROUNDS
# times, and prints each job's windows/s (the trainer's own figure: steps x batch / step time,
# loading included, start-up excluded) and the ratio.
# Usage: benches/run_jobs_side_by_side.sh [steps=60] [rounds=2] [k=2]
#   HEETR=path (default target/release/heetr); DATA=dir (default target/side-by-side/lift5,
#   collected here on the first run: 5 Lift demos, agentview).
set -euo pipefail
cd "$(dirname "$0")/.."
STEPS=${1:-60}; ROUNDS=${2:-2}; K=${3:-2}
H=${HEETR:-target/release/heetr}
W=target/side-by-side
D=${DATA:-$W/lift5}
CORES=$(nproc)
mkdir -p "$W"
[ -d "$D" ] || "$H" collect robosuite --tasks Lift --episodes 5 --only-successful \
  --cameras agentview --workers 2 --out "$D"
ARGS=(--config configs/robosuite/bc-cpu.toml --set "datasets.0.path=$D" --set "train.steps=$STEPS"
      --set train.validate_every=0 --set train.health_every=0 --set "train.checkpoint_every=$STEPS"
      --set train.warmup_steps=10)
wps() { grep -o 'throughput: [0-9.]*' "$1" | awk '{print $2}'; }
for r in $(seq "$ROUNDS"); do
  rm -rf "$W"/r-*
  "$H" pretrain "${ARGS[@]}" --out "$W/r-alone" > "$W/alone.log" 2>&1
  alone=$(wps "$W/alone.log")
  for j in $(seq "$K"); do
    RAYON_NUM_THREADS=$(( CORES / K > 0 ? CORES / K : 1 )) \
      "$H" pretrain "${ARGS[@]}" --out "$W/r-$j" > "$W/side-$j.log" 2>&1 &
  done
  wait
  side=0
  for j in $(seq "$K"); do side=$(echo "$side + $(wps "$W/side-$j.log")" | bc -l); done
  printf 'round %d: 1 job x %d threads %.1f windows/s | %d jobs x %d thread(s) %.1f windows/s in all | %.2fx\n' \
    "$r" "$CORES" "$alone" "$K" $(( CORES / K > 0 ? CORES / K : 1 )) "$side" "$(echo "$side / $alone" | bc -l)"
done
