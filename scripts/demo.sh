#!/usr/bin/env bash
# The whole HEETR pipeline at toy scale on a fresh machine, in minutes on a 2-core CPU:
#   setup -> collect (MD videos, MS demos, target demos) -> pretrain -> finetune -> eval.
# It shows the real pipeline (real MuJoCo, real MCAP files, real training) on tiny data and tiny
# models; it claims nothing about the paper's numbers (see docs/RESULTS.md for those).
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
    -h|--help) sed -n 2,11p "$0"; exit 0 ;;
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
HEETR="$TARGET/debug/heetr"
if [ ! -x "$HEETR" ]; then
  echo "building heetr for the first time: this compiles burn, about 20 minutes on 2 cores"
  echo "(cargo names each crate as it compiles it; later builds are incremental)"
fi
# The dev profile builds every dependency at opt-level 3 and shares artifacts with the tests.
# Not -q: a first build is long, and its progress is worth seeing.
cargo build -p heetr-cli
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

step "collect: MD videos (video only) of two pretraining tasks"
"$HEETR" collect metaworld --tasks reach,drawer-close --episodes 3 --modalities video \
  --only-successful --out "$DATA/md-pretrain"
step "collect: MS demos (video + proprio + action) of two other pretraining tasks"
"$HEETR" collect metaworld --tasks door-open,drawer-open --episodes 3 --only-successful \
  --out "$DATA/ms-pretrain"
step "collect: target-task demos (door-lock)"
"$HEETR" collect metaworld --tasks door-lock --episodes 5 --only-successful --out "$DATA/target"
"$HEETR" data info "$DATA/target"

step "pretrain HEETR (MD p=0.3 with the video loss, MS p=0.7 with action + video), tiny config"
train pretrain "$OUT/runs/pretrain" --config configs/metaworld/pretrain-heetr-tiny.toml \
  --set "datasets.0.path=$DATA/md-pretrain" --set "datasets.1.path=$DATA/ms-pretrain"

step "finetune on the 5 shortest door-lock demos (encoder frozen, last block trains)"
train finetune "$OUT/runs/finetune" --config configs/metaworld/finetune-tiny.toml \
  --init "$OUT/runs/pretrain" --set "datasets.0.path=$DATA/target"

step "eval in MuJoCo: 4 episodes on held-out test variations, goal from the expert"
"$HEETR" eval --checkpoint "$OUT/runs/finetune" --task door-lock --episodes 4 --max-steps 150 \
  --video 2 --out "$OUT/eval"
"$HEETR" eval --policy expert --task door-lock --episodes 4 --max-steps 150 --out "$OUT/eval-expert"

step "done"
echo "datasets:     $DATA/{md-pretrain,ms-pretrain,target}  (inspect: heetr data info DIR)"
echo "loss curves:  $OUT/runs/pretrain/loss.png  $OUT/runs/finetune/loss.png"
echo "eval results: $OUT/eval/results.json  (expert upper bound: $OUT/eval-expert/results.json)"
echo "videos:       $OUT/eval/*.gif (goal on the left)"
echo "A tiny model trained for seconds is not expected to succeed; the numbers that mean something are in docs/RESULTS.md."
