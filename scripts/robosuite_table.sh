#!/usr/bin/env bash
# Reproduce the paper's robosuite table (section 3: single-task BC, no pretraining, 9 Panda tasks,
# 75 demos each, success over 5 seeds) through `heetr sweep`.
#
#   scripts/robosuite_table.sh [--budget tiny|cpu|paper] [--launcher local|slurm] [--seeds N] [--out DIR]
#                              [-j K] [--tasks T1,T2,..] [--episodes N] [--device D] [--table-only]
#                              [-- EXTRA `heetr sweep run` FLAGS]
#
# Steps: collect with the scripted experts (`heetr collect robosuite`, agentview +
# robot0_eye_in_hand 84x84, --only-successful; reused and resumed when already there) into
# DIR/data -> write DIR/robosuite_table.toml (the sweep spec) -> `heetr sweep run` (per task x seed
# one cell: train configs/robosuite/bc*.toml on that task's demos, then `heetr eval --suite
# robosuite` on held-out test variations, final checkpoint, goal from the expert) -> aggregate
# (DIR/robosuite_table.md: task | ours mean +- std over seeds | paper, and .csv, .json).
#
# Budgets:
#   tiny   all 9 tasks, 3 demos each, 1 seed, configs/robosuite/bc-tiny.toml for 20 steps at batch
#          8, 2 eval episodes of at most 60 steps: a smoke test of ~10 min on 2 CPU cores (9 min 52 s
#          on the loaded development machine) whose success rates mean nothing.
#   cpu    Lift, Door, PickPlaceCan (--tasks for others), 20 demos each (agentview only), 3 seeds,
#          configs/robosuite/bc-cpu.toml (the small GroupNorm encoder, proprio fed, 600 steps of
#          16 windows), 10 eval episodes of at most 200 steps, 2 cells at a time (-j 2, one rayon
#          thread each); designed for <= 60 min on 2 cores (docs/RESULTS.md says what it took).
#   paper  9 tasks x 5 seeds = 45 cells, 75 demos each, configs/robosuite/bc.toml (10 epochs of 500
#          batches of 256 windows of length 30, 2 cameras, lr 5e-4), 50 eval episodes of at most 700
#          steps (PLEX's cap), 4 env servers per eval. A GPU-cluster job, one GPU per cell:
#          ESTIMATE (not measured; docs/RESULTS.md, "robosuite table"): ~1.7 h per cell, ~75
#          GPU-hours in all (x2 either way), ~2 h of wall time with 45 GPUs, e.g.
#            scripts/robosuite_table.sh --budget paper --launcher slurm -j 45 -- \
#                --gpus 1 --cpus 8 --mem 32G --time 04:00:00 --requeue
#          with a heetr built for the GPU (`cargo build --release -p heetr-cli --features cuda`,
#          HEETR=target/release/heetr) and `--device cuda` (docs/TRAINING.md, "GPUs").
#          Collection (675 demos, ~90k env steps with 2 cameras) runs here before the submission:
#          ~1.9 h with the default 2 env servers on 2 cores; HEETR_COLLECT_WORKERS=K runs K.
# HEETR=PATH runs that heetr binary (default: build heetr-cli, release for paper, dev for tiny).
# --tasks picks a subset (canonical names: Lift Stack Door PickPlaceCan PickPlaceMilk
# PickPlaceBread PickPlaceCereal NutAssemblySquare NutAssemblyRound); --episodes overrides the
# budget's eval episodes per seed; --device (default cpu) is where training and the eval policy
# run: cpu, cuda[:N], wgpu[:N], vulkan[:N] (the GPU ones need a heetr built with that cargo feature).
# Rerunning is idempotent: finished cells are skipped, failed ones rerun (`heetr sweep status`).
# With --launcher slurm the script returns once everything is submitted (nothing has to stay
# running); run it again with --table-only when `heetr sweep status DIR/robosuite_table.toml`
# shows every job done (or any time, for a partial table that lists the missing seeds).
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"

usage() { echo "robosuite_table.sh: $*" >&2; echo "usage: see scripts/robosuite_table.sh --help" >&2; exit 2; }
ALL_TASKS="Lift Stack Door PickPlaceCan PickPlaceMilk PickPlaceBread PickPlaceCereal NutAssemblySquare NutAssemblyRound"
BUDGET=tiny LAUNCHER=local SEEDS="" OUT="" PAR="" TABLE_ONLY=0 TASKS="" EPISODES="" DEVICE=cpu EXTRA=()
while [ $# -gt 0 ]; do
  case "$1" in
    --budget|--launcher|--seeds|--out|-j|--parallel|--tasks|--episodes|--device)
      [ $# -ge 2 ] || usage "$1 needs a value"
      case "$1" in
        --budget) BUDGET=$2 ;; --launcher) LAUNCHER=$2 ;; --seeds) SEEDS=$2 ;; --out) OUT=$2 ;;
        -j|--parallel) PAR=$2 ;; --tasks) TASKS=$2 ;; --episodes) EPISODES=$2 ;; --device) DEVICE=$2 ;;
      esac
      shift 2 ;;
    --table-only) TABLE_ONLY=1; shift ;;
    --) shift; EXTRA=("$@"); break ;;
    -h|--help) sed -n 2,39p "$0"; exit 0 ;;
    *) usage "unknown argument $1" ;;
  esac
done
case "$BUDGET" in tiny|cpu|paper) ;; *) usage "--budget must be tiny, cpu or paper" ;; esac
case "$LAUNCHER" in local|slurm) ;; *) usage "--launcher must be local or slurm" ;; esac
posint() { [[ $2 =~ ^[1-9][0-9]*$ ]] || usage "$1 must be a positive integer (got '$2')"; }
[ -z "$SEEDS" ] || posint --seeds "$SEEDS"
[ -z "$EPISODES" ] || posint --episodes "$EPISODES"
EPISODES_OPT=$EPISODES
[[ -z $PAR || $PAR =~ ^[0-9]+$ ]] || usage "-j must be a non-negative integer (got '$PAR')"
TASKLIST=()
for t in ${TASKS//,/ }; do
  [[ " $ALL_TASKS " == *" $t "* ]] || usage "unknown task '$t' (use: $ALL_TASKS)"
  TASKLIST+=("$t")
done
TASKS_GIVEN=("${TASKLIST[@]}")
[ ${#TASKLIST[@]} -gt 0 ] || read -r -a TASKLIST <<<"$ALL_TASKS"

source "$ROOT/scripts/lib/common.sh"
check_device "$DEVICE"
OUT=${OUT:-runs/robosuite-$BUDGET}
heetr_binary "$BUDGET"
mkdir -p "$OUT"
OUT=$(cd "$OUT" && pwd)
DATA=$OUT/data
SPEC=$OUT/robosuite_table.toml

# ---------------------------------------------------------------- budget
CAMERAS=agentview,robot0_eye_in_hand
case "$BUDGET" in
  tiny)
    DEMOS=3; NSEEDS=${SEEDS:-1}; CONFIG=configs/robosuite/bc-tiny.toml; EVAL_WORKERS=1
    EPISODES=${EPISODES:-2}; MAX_STEPS=60
    CSET='"train.steps=20", "train.checkpoint_every=20", "train.validate_every=20", "train.health_every=20"' ;;
  paper)
    DEMOS=75; NSEEDS=${SEEDS:-5}; CONFIG=configs/robosuite/bc.toml; EVAL_WORKERS=4
    EPISODES=${EPISODES:-50}; MAX_STEPS=700; CSET="" ;;
  cpu)
    DEMOS=20; NSEEDS=${SEEDS:-3}; CONFIG=configs/robosuite/bc-cpu.toml; EVAL_WORKERS=2
    EPISODES=${EPISODES:-10}; MAX_STEPS=200; CSET=""
    [ ${#TASKS_GIVEN[@]} -gt 0 ] || TASKLIST=(Lift Door PickPlaceCan)
    [ "$LAUNCHER" = slurm ] || PAR=${PAR:-2}
    CAMERAS=agentview ;;
esac
PAR=${PAR:-1}
CSET="\"train.device=$DEVICE\"${CSET:+, $CSET}"
SEEDLIST=$(seq -s ', ' 0 $((NSEEDS - 1)))
TASKS_TOML=$(printf '"%s", ' "${TASKLIST[@]}"); TASKS_TOML=${TASKS_TOML%, }
TASKS_CSV=$(IFS=,; echo "${TASKLIST[*]}")

# ---------------------------------------------------------------- collect
if [ "$TABLE_ONLY" = 0 ]; then
  step "collect ($BUDGET: $DEMOS demos of ${#TASKLIST[@]} task(s)) into $DATA"
  "$HEETR" collect robosuite --tasks "$TASKS_CSV" --episodes "$DEMOS" --only-successful \
    --cameras "$CAMERAS" --workers "${HEETR_COLLECT_WORKERS:-2}" \
    --python "$PY" --out "$DATA"
fi

# ---------------------------------------------------------------- the sweep spec
{
  echo "# Written by scripts/robosuite_table.sh --budget $BUDGET; rerun the script to regenerate."
  echo "name = \"robosuite_table\""
  echo "out = \"$OUT\""
  echo "heetr = \"$HEETR\""
  cat <<EOF

[[method]]
name = "bc"
label = "ours: HEETR BC, no pretraining"
config = "$CONFIG"
set = ["datasets.0.path=$DATA"${CSET:+, $CSET}]

[grid]
tasks = [$TASKS_TOML]
demos = [$DEMOS]
seeds = [$SEEDLIST]

[cell]
set = ['datasets.0.filter.tasks=["{task}"]', "datasets.0.filter.max_episodes={demos}", "train.seed={seed}"]

[eval]
episodes = $EPISODES
max_steps = $MAX_STEPS
args = ["--suite", "robosuite", "--seed", "{seed}", "--workers", "$EVAL_WORKERS", "--device", "$DEVICE", "--python", "$PY"]

[reference]
label = "paper (5 seeds)"
success = { Lift = 0.976, Stack = 0.84, Door = 0.676, PickPlaceCan = 0.77, PickPlaceMilk = 0.54, PickPlaceBread = 0.764, PickPlaceCereal = 0.696, NutAssemblySquare = 0.556, NutAssemblyRound = 0.464 }
EOF
} > "$SPEC.tmp"
mv "$SPEC.tmp" "$SPEC"
echo "sweep spec: $SPEC"

# ---------------------------------------------------------------- run
[ "$TABLE_ONLY" = 1 ] || run_sweep "$SPEC" "$LAUNCHER" "$PAR" "scripts/robosuite_table.sh --budget $BUDGET --out $OUT${TASKS:+ --tasks $TASKS}${SEEDS:+ --seeds $SEEDS}${EPISODES_OPT:+ --episodes $EPISODES_OPT} --table-only" "${EXTRA[@]}"

# ---------------------------------------------------------------- the table
step "aggregate"
aggregate "$SPEC"
echo
cat "$OUT/robosuite_table.md"
