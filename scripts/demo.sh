#!/usr/bin/env bash
# The whole HEETR pipeline on a fresh machine, on the cpu-budget recipe of Figure 2, in minutes on
# a 2-core CPU after the first build:
#   setup -> collect (MD videos of the 42 ML45 train tasks other than the MS ones, MS demos of
#   the 3 MS tasks, door-lock target demos) -> pretrain HEETR -> fine-tune on door-lock -> eval
#   on held-out test starts, beside the scripted expert on the same starts.
# It shows the real pipeline (real MuJoCo, real MCAP files, real training) at a budget small
# enough for a laptop; docs/RESULTS.md ("The demo") says what it scored and how long it took.
#
#   scripts/demo.sh [--out DIR]        # default DIR: demo-out
#
# Rerunning it is fine: collection resumes (the same episodes, bit for bit), a training run the
# demo made with the same config and inputs is resumed (a finished one trains 0 more steps, an
# interrupted one continues), and one made otherwise is started fresh; each step says which.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
OUT="demo-out"
while [ $# -gt 0 ]; do
  case "$1" in
    --out) OUT="$2"; shift 2 ;;
    -h|--help) sed -n 2,14p "$0"; exit 0 ;;
    *) echo "demo.sh: unknown argument $1 (try --help)" >&2; exit 2 ;;
  esac
done
cd "$ROOT"
mkdir -p "$OUT"
OUT="$(cd "$OUT" && pwd)"
step() { echo; echo "==> $* [$(date +%H:%M:%S)]"; }

step "setup: Python env server (apt GL libraries + .venv) and the heetr binary"
scripts/setup_python.sh --no-dev
TARGET="${CARGO_TARGET_DIR:-target}"
case "$TARGET" in /*) ;; *) TARGET="$ROOT/$TARGET" ;; esac
HEETR="$TARGET/release/heetr"
if [ ! -x "$HEETR" ]; then
  echo "building heetr (release) for the first time: this compiles burn, about 20 minutes on 2 cores"
  echo "(cargo names each crate as it compiles it; later builds are incremental)"
fi
# Release: the training steps run 1.8x faster than in the dev profile the tests use.
# Not -q: a first build is long, and its progress is worth seeing.
cargo build --release -p heetr-cli
T0=$(date +%s)
DATA="$OUT/data/metaworld"

# train KIND RUN_DIR ARGS...: `heetr KIND --out RUN_DIR ARGS...`, safe to rerun. The demo
# records what made each run in RUN_DIR.demo-stamp: the command, the config file's and the
# binary's sha256, the stamp of the run given to --init, and when the run started. Same record:
# resume the run (finished: 0 more steps; interrupted: it continues). Another record or none (a
# run from an older demo or another heetr build, or a re-made --init run): start it fresh. It
# says which.
train() {
  local kind="$1" run="$2"; shift 2
  local stamp="$run.demo-stamp" config="" init="" prev="" a want
  for a in "$@"; do
    [ "$prev" = "--config" ] && config="$a"
    [ "$prev" = "--init" ] && init="$a"
    prev="$a"
  done
  want="$(
    echo "heetr $kind $*"
    sha256sum "$config" "$HEETR" | cut -d' ' -f1
    if [ -n "$init" ]; then cat "$init.demo-stamp" 2>/dev/null || echo "no stamp for $init"; fi
  )"
  if [ -f "$run/config.toml" ] && [ -f "$stamp" ] && [ "$(sed '$d' "$stamp")" = "$want" ]; then
    echo "reusing $run (this demo made it with the same settings): resuming it; a finished run trains 0 more steps"
    "$HEETR" "$kind" --out "$run" --resume "$@"
  else
    if [ -e "$run" ]; then
      echo "starting $run fresh: it was made with other settings, inputs or heetr build (or by an older demo)"
      rm -rf "$run"
    else
      echo "starting $run fresh"
    fi
    # written first, so that an interrupted run is resumed by the next demo
    mkdir -p "$(dirname "$run")"
    printf '%s\nstarted %s\n' "$want" "$(date -u +%FT%T.%NZ)" > "$stamp"
    "$HEETR" "$kind" --out "$run" "$@"
  fi
}

MS_TASKS=pick-out-of-hole,door-open,pick-place-wall
PRE_STEPS=${HEETR_DEMO_PRETRAIN_STEPS:-1000}
step "collect: MD videos (video only), one of each of the 42 ML45 train tasks other than the MS ones"
"$HEETR" collect metaworld --benchmark ml45-train --exclude "$MS_TASKS" --episodes 1 \
  --modalities video --only-successful --workers 2 --out "$DATA/md-pretrain"
step "collect: MS demos (video + proprio + action) of the three MS tasks"
"$HEETR" collect metaworld --tasks "$MS_TASKS" --episodes 15 --only-successful --workers 2 \
  --out "$DATA/ms-pretrain"
step "collect: target-task demos (door-lock, train starts)"
"$HEETR" collect metaworld --tasks door-lock --episodes 25 --only-successful --workers 2 \
  --out "$DATA/target"
"$HEETR" data info "$DATA/target"

step "pretrain HEETR: MD p=0.3 (video loss), MS p=0.7 (action + video), $PRE_STEPS steps (cpu-budget config)"
train pretrain "$OUT/runs/pretrain" --config configs/metaworld/pretrain-heetr-cpu.toml \
  --set "datasets.0.path=$DATA/md-pretrain" --set "datasets.1.path=$DATA/ms-pretrain" \
  --set "train.steps=$PRE_STEPS"

# 4,000 fine-tuning steps, not the config's 2,000: chosen on val starts (docs/RESULTS.md, "The demo").
step "finetune on the 25 door-lock demos, 4,000 steps (encoder frozen: training runs on the embedding cache)"
train finetune "$OUT/runs/finetune" --config configs/metaworld/finetune-cpu.toml \
  --init "$OUT/runs/pretrain" --set "datasets.0.path=$DATA/target" \
  --set datasets.0.filter.shortest=25 --set train.steps=4000

# 500 steps: Meta-World's own horizon (the paper's and PLEX's). The cpu budget's 250 cuts off a
# policy that is slower than the expert but gets there (chosen on val: docs/RESULTS.md, "The demo").
step "eval in MuJoCo: 20 episodes from held-out test starts (<= 500 steps), goal from the expert; the expert on the same starts"
"$HEETR" eval --checkpoint "$OUT/runs/finetune" --task door-lock --episodes 20 --max-steps 500 \
  --workers 2 --video 3 --out "$OUT/eval"
"$HEETR" eval --policy expert --task door-lock --episodes 20 --max-steps 500 --workers 2 \
  --out "$OUT/eval-expert"

step "done in $(( $(date +%s) - T0 )) s after the build"
rate() { # "successes/episodes (rate %, K within 250 steps)" of a results.json
  "$PY" -c 'import json, sys
r = json.load(open(sys.argv[1])); g = r["groups"][0]
by250 = sum(e["success"] and e["first_success"] + r["success_hold"] - 1 <= 250 for e in g["episodes"])
print("%d/%d (%.0f %%; %d within 250 steps)" % (g["successes"], g["episodes_run"], 100 * g["success_rate"], by250))' "$1"
}
PY="${HEETR_PYTHON:-$ROOT/.venv/bin/python}"
echo "door-lock, 20 held-out test starts: HEETR $(rate "$OUT/eval/results.json"), the scripted expert $(rate "$OUT/eval-expert/results.json")"
echo "watch it:     $OUT/eval/*.gif (goal on the left)"
echo "datasets:     $DATA/{md-pretrain,ms-pretrain,target}  (inspect: heetr data info DIR)"
echo "loss curves:  $OUT/runs/pretrain/loss.png  $OUT/runs/finetune/loss.png"
echo "eval results: $OUT/eval/results.json  (expert: $OUT/eval-expert/results.json)"
echo "What this budget scores over seeds, and the paper's experiments: docs/RESULTS.md."
