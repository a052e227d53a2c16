#!/usr/bin/env bash
# Reproduce the paper's Figure 2 (Meta-World ML45, section 3) through `heetr sweep`.
#
#   scripts/figure2.sh [--budget tiny|cpu|paper] [--launcher local|slurm] [--seeds N] [--out DIR]
#                      [--tasks T1,T2] [--pretrain-steps N] [--cell-steps N] [--device D]
#                      [--md-doses N1,N2] [--pretrain-seeds N] [--mesh-detail F] [-j K] [--plot-only]
#                      [-- EXTRA `heetr sweep run` FLAGS]
#
# Steps: collect (reused when already there) -> write DIR/figure2.toml (the sweep spec) ->
# `heetr sweep run` (pretrain HEETR = MD video p=0.3 + MS p=0.7, and HEETR (no video) = MS only;
# then per target task x demos x method x seed one training + eval cell) -> aggregate
# (DIR/figure2.csv, .json, .md with the paired comparisons, and the plot DIR/figure2.png, drawn
# by `heetr sweep aggregate`). Every checkpoint a cell's run kept is evaluated (`checkpoints =
# "every"`): the tables report the final one (ours) and PLEX's best-of-N beside it; the cells
# share the expert's rollouts from the eval starts (DIR/expert-cache).
#
# Budgets:
#   tiny   1 target task (door-lock), 5 demos, 2 cells (no pretraining, HEETR), tiny model and
#          10-step runs, 2 eval episodes of at most 40 steps: a smoke test of minutes.
#   cpu    the paper's five target tasks at 5, 10 and 25 demos (the N shortest of 25), all three
#          methods, 3 seeds, the *-cpu configs (small GroupNorm encoder, proprio fed). MD = 20
#          videos of each of the 42 ML45 train tasks other than the three MS ones (840, as the
#          paper builds it; 18.7x the 45 MS demos); 1,000 pretraining steps of 16 windows,
#          fine-tuning 2,000 steps with the encoder frozen on the embedding cache, training from
#          scratch 400 steps (its encoder trains: ~30x dearer per step), 10 eval episodes of
#          <= 250 steps on test starts, 2 jobs at a time (-j 2, one rayon thread each: 1.5-1.7x
#          the throughput of one 2-thread job). docs/RESULTS.md says what it took.
#   paper  5 target tasks x {5,10,25,50,75} demos x 3 methods x 10 seeds, configs/metaworld/*.toml
#          (15 epochs pretraining, 10 epochs of 500 batches of 256 windows of length 30 at lr 5e-4
#          per cell), 50 eval episodes: a cluster job (`--launcher slurm --device cuda -- --gpus 1 ...`
#          with a heetr built `--features cuda`, docs/TRAINING.md "GPUs").
# --tasks (target tasks, e.g. door-lock-v3), --pretrain-steps and --cell-steps override the budget's;
# --device (default cpu: cpu, cuda[:N], wgpu[:N], vulkan[:N]) is where every training and eval policy runs.
# --md-doses 135 adds the dose response: per N one more HEETR pretraining on N of the MD videos
# (`filter.max_episodes = N`: round-robin over the MD tasks, so every task keeps some), the same
# steps and MS data, and its method "HEETR (MD N)" in every cell, paired with HEETR and with
# HEETR (no video) (0 MD videos).
# --pretrain-seeds N (default 1) runs every pretraining N times (train.seed 0..N-1) and every
# pretrained method's cells once per draw, so the seeds sample the pretraining too and the paired
# intervals resample the draws (docs/RESULTS.md: one draw moved door-lock by ~40 pp); N x the
# pretraining and pretrained-cell time.
# --mesh-detail F: the fraction of the meshes' triangles rendered, collection and eval alike
# (`heetr collect metaworld --mesh-detail`; eval renders as the training data recorded). tiny and
# cpu: 0.1 (a frame renders ~3x faster in software GL, frames ~1 grey level apart, the physics
# the same: docs/BENCHMARKS.md "Fewer triangles"); paper: 1, the full meshes.
# Rerunning is idempotent: finished cells are skipped, failed ones rerun (`heetr sweep status`).
# With --launcher slurm the script returns once everything is submitted (nothing has to stay
# running); run it again with --plot-only when `heetr sweep status DIR/figure2.toml` shows done.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"

BUDGET=tiny LAUNCHER=local SEEDS="" OUT="" PAR="" PLOT_ONLY=0 EXTRA=()
TASKS_OPT="" PRE_OPT="" CELL_OPT="" DEVICE=cpu DOSES="" PSEEDS=1 MESH_OPT=""
while [ $# -gt 0 ]; do
  case "$1" in
    --budget|--launcher|--seeds|--out|-j|--parallel|--tasks|--pretrain-steps|--cell-steps|--device|--md-doses|--pretrain-seeds|--mesh-detail)
      [ $# -ge 2 ] || { echo "figure2.sh: $1 needs a value" >&2; exit 2; } ;;
  esac
  case "$1" in
    --budget) BUDGET=$2; shift 2 ;;
    --tasks) TASKS_OPT=$2; shift 2 ;;
    --pretrain-steps) PRE_OPT=$2; shift 2 ;;
    --cell-steps) CELL_OPT=$2; shift 2 ;;
    --device) DEVICE=$2; shift 2 ;;
    --md-doses) DOSES=${2//,/ }; shift 2 ;;
    --pretrain-seeds) PSEEDS=$2; shift 2 ;;
    --mesh-detail) MESH_OPT=$2; shift 2 ;;
    --launcher) LAUNCHER=$2; shift 2 ;;
    --seeds) SEEDS=$2; shift 2 ;;
    --out) OUT=$2; shift 2 ;;
    -j|--parallel) PAR=$2; shift 2 ;;
    --plot-only) PLOT_ONLY=1; shift ;;
    --) shift; EXTRA=("$@"); break ;;
    -h|--help) sed -n 2,48p "$0"; exit 0 ;;
    *) echo "figure2.sh: unknown argument $1 (try --help)" >&2; exit 2 ;;
  esac
done
case "$BUDGET" in tiny|cpu|paper) ;; *) echo "figure2.sh: --budget must be tiny, cpu or paper" >&2; exit 2 ;; esac
case "$LAUNCHER" in local|slurm) ;; *) echo "figure2.sh: --launcher must be local or slurm" >&2; exit 2 ;; esac
source "$ROOT/scripts/lib/common.sh"
check_device "$DEVICE"
for v in "$PRE_OPT" "$CELL_OPT" "$SEEDS" "$PSEEDS" $DOSES; do
  [[ -z $v || $v =~ ^[1-9][0-9]*$ ]] || { echo "figure2.sh: steps, --seeds, --pretrain-seeds and --md-doses must be positive integers (got '$v')" >&2; exit 2; }
done
OUT=${OUT:-runs/figure2-$BUDGET}
heetr_binary "$BUDGET"
mkdir -p "$OUT"
OUT=$(cd "$OUT" && pwd)
DATA=$OUT/data
SPEC=$OUT/figure2.toml

# ---------------------------------------------------------------- budget
case "$BUDGET" in
  tiny)
    TASKS='"door-lock-v3"'; DEMOS='5'; NSEEDS=${SEEDS:-1}
    METHODS='"no-pretraining", "heetr"'; PRETRAINS="heetr"
    SFX=-tiny; PRE_STEPS=10; CELL_STEPS=10; EPISODES=2; MAX_STEPS=40; MESH=0.1
    STEPSET='"train.checkpoint_every=10", "train.validate_every=10", "train.health_every=10"' ;;
  cpu)
    TASKS='"door-lock-v3", "door-unlock-v3", "hand-insert-v3", "bin-picking-v3", "box-close-v3"'
    DEMOS='5, 10, 25'; NSEEDS=${SEEDS:-3}
    METHODS='"no-pretraining", "no-video", "heetr"'; PRETRAINS="heetr no-video"
    SFX=-cpu; PRE_STEPS=""; CELL_STEPS=""; EPISODES=10; MAX_STEPS=250; STEPSET=""; MESH=0.1
    [ "$LAUNCHER" = slurm ] || PAR=${PAR:-2} ;;
  paper)
    TASKS='"door-lock-v3", "door-unlock-v3", "hand-insert-v3", "bin-picking-v3", "box-close-v3"'
    DEMOS='5, 10, 25, 50, 75'; NSEEDS=${SEEDS:-10}
    METHODS='"no-pretraining", "no-video", "heetr"'; PRETRAINS="heetr no-video"
    SFX=""; PRE_STEPS=""; CELL_STEPS=""; EPISODES=50; MAX_STEPS=500; STEPSET=""; MESH=1 ;;
esac
if [ -n "$TASKS_OPT" ]; then
  TASKS=""
  for t in ${TASKS_OPT//,/ }; do
    [[ $t == *-v3 ]] || t=$t-v3
    [[ " door-lock-v3 door-unlock-v3 hand-insert-v3 bin-picking-v3 box-close-v3 " == *" $t "* ]] ||
      { echo "figure2.sh: --tasks: $t is not a Figure 2 target task" >&2; exit 2; }
    TASKS="${TASKS:+$TASKS, }\"$t\""
  done
fi
# The target tasks as `heetr collect --tasks` takes them (the same list the grid uses).
TARGETS=$(echo "$TASKS" | tr -d '" ')
MS_TASKS=pick-out-of-hole,door-open,pick-place-wall
PAR=${PAR:-1}
[[ $PAR =~ ^[1-9][0-9]*$ ]] || { echo "figure2.sh: -j must be a positive integer (got '$PAR')" >&2; exit 2; }
PRE_STEPS=${PRE_OPT:-$PRE_STEPS}; CELL_STEPS=${CELL_OPT:-$CELL_STEPS}; MESH=${MESH_OPT:-$MESH}
STEPSET="\"train.device=$DEVICE\"${STEPSET:+, $STEPSET}"
SEEDLIST=$(seq -s ', ' 0 $((NSEEDS - 1)))
PSEEDLIST=""
[ "$PSEEDS" = 1 ] || PSEEDLIST=$(seq -s ', ' 0 $((PSEEDS - 1)))
if [ -n "$DOSES" ]; then
  [[ $PRETRAINS == *no-video* ]] || { echo "figure2.sh: --md-doses needs a budget with HEETR (no video) (cpu or paper)" >&2; exit 2; }
  for n in $DOSES; do PRETRAINS="$PRETRAINS heetr-md$n"; METHODS="$METHODS, \"heetr-md$n\""; done
fi

# ---------------------------------------------------------------- collect
if [ "$PLOT_ONLY" = 0 ]; then
  step "collect ($BUDGET) into $DATA"
  C=("$HEETR" collect metaworld --only-successful --workers "${HEETR_COLLECT_WORKERS:-2}" --mesh-detail "$MESH" --python "$PY")
  case "$BUDGET" in
    tiny)
      "${C[@]}" --tasks "$TARGETS" --episodes 5 --max-steps 200 --out "$DATA/target"
      "${C[@]}" --tasks door-open --episodes 3 --max-steps 200 --out "$DATA/ms-pretrain"
      "${C[@]}" --tasks reach --episodes 3 --max-steps 200 --modalities video --out "$DATA/md-pretrain" ;;
    cpu)
      "${C[@]}" --tasks "$TARGETS" --episodes 25 --out "$DATA/target"
      "${C[@]}" --tasks "$MS_TASKS" --episodes 15 --out "$DATA/ms-pretrain"
      "${C[@]}" --benchmark ml45-train --exclude "$MS_TASKS" --episodes "${HEETR_MD_PER_TASK:-20}" \
        --modalities video --out "$DATA/md-pretrain" ;;
    paper)
      "${C[@]}" --preset figure2 --out "$DATA" ;;
  esac
fi

# ---------------------------------------------------------------- the sweep spec
steps_set() { # $1 = steps ("" = the config's)
  local s=$STEPSET
  [ -n "$1" ] && s="\"train.steps=$1\"${s:+, $s}"
  echo "$s"
}
PSET=$(steps_set "$PRE_STEPS"); CSET=$(steps_set "$CELL_STEPS")
{
  echo "# Written by scripts/figure2.sh --budget $BUDGET; rerun the script to regenerate."
  echo "out = \"$OUT\""
  case "$METHODS" in
    *no-video*)
      pairs='["heetr", "no-video"], ["heetr", "no-pretraining"], ["no-video", "no-pretraining"]'
      for n in $DOSES; do pairs="$pairs, [\"heetr-md$n\", \"no-video\"], [\"heetr\", \"heetr-md$n\"]"; done
      echo "paired = [$pairs]" ;;
    *) echo 'paired = [["heetr", "no-pretraining"]]' ;;
  esac
  echo "heetr = \"$HEETR\""
  for p in $PRETRAINS; do
    echo
    echo "[[pretrain]]"
    echo "name = \"$p\""
    if [ "$p" = heetr ]; then
      echo "config = \"configs/metaworld/pretrain-heetr$SFX.toml\""
      echo "set = [\"datasets.0.path=$DATA/md-pretrain\", \"datasets.1.path=$DATA/ms-pretrain\"${PSET:+, $PSET}]"
    elif [[ $p == heetr-md* ]]; then
      echo "config = \"configs/metaworld/pretrain-heetr$SFX.toml\""
      echo "set = [\"datasets.0.path=$DATA/md-pretrain\", \"datasets.0.filter.max_episodes=${p#heetr-md}\", \"datasets.1.path=$DATA/ms-pretrain\"${PSET:+, $PSET}]"
    else
      echo "config = \"configs/metaworld/pretrain-no-video$SFX.toml\""
      echo "set = [\"datasets.0.path=$DATA/ms-pretrain\"${PSET:+, $PSET}]"
    fi
  done
  cat <<EOF

[[method]]
name = "no-pretraining"
label = "HEETR (no pretr)"
config = "configs/figure2/scratch$SFX.toml"
set = ["datasets.0.path=$DATA/target"${CSET:+, $CSET}]
EOF
  if [[ $PRETRAINS == *no-video* ]]; then cat <<EOF

[[method]]
name = "no-video"
label = "HEETR (no video)"
init = "no-video"
config = "configs/metaworld/finetune$SFX.toml"
set = ["datasets.0.path=$DATA/target"${CSET:+, $CSET}]
EOF
  fi
  cat <<EOF

[[method]]
name = "heetr"
label = "HEETR"
init = "heetr"
config = "configs/metaworld/finetune$SFX.toml"
set = ["datasets.0.path=$DATA/target"${CSET:+, $CSET}]
EOF
  for n in $DOSES; do cat <<EOF

[[method]]
name = "heetr-md$n"
label = "HEETR (MD $n)"
init = "heetr-md$n"
config = "configs/metaworld/finetune$SFX.toml"
set = ["datasets.0.path=$DATA/target"${CSET:+, $CSET}]
EOF
  done
  cat <<EOF

[grid]
tasks = [$TASKS]
demos = [$DEMOS]
seeds = [$SEEDLIST]
methods = [$METHODS]${PSEEDLIST:+
pretrain_seeds = [$PSEEDLIST]}

[cell]
set = ['datasets.0.filter.tasks=["{task}"]', "datasets.0.filter.shortest={demos}", "train.seed={seed}"]

[eval]
episodes = $EPISODES
max_steps = $MAX_STEPS
checkpoints = "every"
args = ["--seed", "{seed}", "--device", "$DEVICE", "--python", "$PY"]
EOF
} > "$SPEC.tmp"
mv "$SPEC.tmp" "$SPEC"
echo "sweep spec: $SPEC"

# ---------------------------------------------------------------- run
[ "$PLOT_ONLY" = 1 ] || run_sweep "$SPEC" "$LAUNCHER" "$PAR" "scripts/figure2.sh --budget $BUDGET --out $OUT --plot-only" "${EXTRA[@]}"

# ---------------------------------------------------------------- aggregate + plot
step "aggregate + plot"
aggregate "$SPEC"
