#!/usr/bin/env bash
# "Pretrain on your own videos" (docs/IMPORT.md) end to end, timed: the commands of that section,
# exactly, one after the other:
#   make a folder of mp4 videos (Meta-World expert rollouts of 8 ML45 train tasks, rendered and
#   encoded with PyAV: they stand in for your own videos, a folder per task) -> heetr import video
#   (MD) -> heetr data validate -> heetr collect a small MS set and 10 door-lock target demos ->
#   heetr pretrain (MD + MS) -> heetr finetune on the 10 door-lock demos -> heetr eval on held-out
#   test starts, beside the scripted expert on the same starts.
# It is a walkthrough at toy scale (24 videos, 30 MS demos, 600 + 2,000 training steps, 10 eval
# episodes): it shows the commands work together, not what video pretraining is worth
# (docs/RESULTS.md, Figure 2). 951 s after the build on a 2-core machine loaded by other work
# (load 9-10; docs/IMPORT.md, "The run"); less when idle.
#
#   scripts/byod_example.sh [--out DIR]      # default DIR: byod-out
#
# Everything goes under DIR (the commands run there, so the config's data/byod/... paths are
# DIR/data/byod/...). DIR/times.tsv: each step's wall time and the load average before and after.
# Rerunning is fine: the videos already there are kept, the import and the collections resume,
# a training run already there is resumed (a finished one trains 0 more steps; another config
# for it is refused with the differing keys: delete DIR/runs/byod-* to retrain), and the evals
# run again (the same numbers: evaluation is deterministic).
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
OUT="byod-out"
while [ $# -gt 0 ]; do
  case "$1" in
    --out) OUT="$2"; shift 2 ;;
    -h|--help) sed -n 2,21p "$0"; exit 0 ;;
    *) echo "byod_example.sh: unknown argument $1 (try --help)" >&2; exit 2 ;;
  esac
done
cd "$ROOT"
PY="${HEETR_PYTHON:-$ROOT/.venv/bin/python}"
[ -x "$PY" ] || scripts/setup_python.sh --no-dev
if [ -z "${HEETR:-}" ]; then
  # release: training runs 1.8x faster than in the dev profile
  cargo build --release -q -p heetr-cli
  TARGET="${CARGO_TARGET_DIR:-target}"
  case "$TARGET" in /*) ;; *) TARGET="$ROOT/$TARGET" ;; esac
  HEETR="$TARGET/release/heetr"
fi
mkdir -p "$OUT"
OUT="$(cd "$OUT" && pwd)"
cd "$OUT"
export PYTHONPATH="$ROOT/python${PYTHONPATH:+:$PYTHONPATH}"
# the commands run in DIR, outside the repository: name the env server's Python
export HEETR_PYTHON="$PY"
CONFIGS="$ROOT/configs/metaworld"
TIMES="$OUT/times.tsv"
[ -f "$TIMES" ] || printf 'step\tseconds\tload_before\tload_after\tstarted\n' > "$TIMES"
T0=$(date +%s.%N)

# step NAME CMD...: print the command as a user would type it, run it, time it.
step() {
  local name="$1"; shift
  local shown="$*" load0 t0 t1
  shown="${shown//$HEETR/heetr}"; shown="${shown//$PY/python}"; shown="${shown//$ROOT\//}"
  load0="$(cut -d' ' -f1-3 /proc/loadavg)"
  echo; echo "==> $name [$(date +%H:%M:%S), load $load0]"; echo "\$ $shown"
  t0=$(date +%s.%N)
  "$@"
  t1=$(date +%s.%N)
  printf '%s\t%.1f\t%s\t%s\t%s\n' "$name" "$(awk "BEGIN{print $t1 - $t0}")" "$load0" \
    "$(cut -d' ' -f1-3 /proc/loadavg)" "$(date -u -d @"${t0%.*}" +%FT%TZ)" >> "$TIMES"
}
# train KIND RUN ARGS...: resume RUN if it holds a run (the same config, else an error naming the
# differing keys), else start it; says which.
train() {
  local kind="$1" run="$2"; shift 2
  if [ -f "$run/config.toml" ]; then
    echo "$run holds a run: resuming it (a finished run trains 0 more steps)"
  else
    echo "starting $run fresh"
  fi
  step "$kind" "$HEETR" "$kind" --config "$@" --out "$run" --resume
}

# 1. Your videos. Here: 3 expert rollouts of each of 8 ML45 train tasks (none of them the MS tasks
#    or the door-lock target), 128x128 H.264 at 80 fps (one frame per control step), in
#    data/byod/videos/<task>/<clip>.mp4. With your own videos, skip this and point the import at them.
MD_TASKS=reach,push,drawer-open,drawer-close,door-close,window-open,button-press,faucet-open
step render "$PY" -m heetr_env.render_videos data/byod/videos --tasks "$MD_TASKS" --episodes 3 --only-successful

# 2. Import them as video-only (MD) episodes at the configs' 84x84, camera `corner`; check them.
step import "$HEETR" import video data/byod/videos --out data/byod/md-videos
step validate "$HEETR" data validate data/byod/md-videos

# 3. MS data (video + proprio + action) of 3 other tasks, and 10 demos of the target task.
step collect-ms "$HEETR" collect metaworld --tasks pick-out-of-hole,door-open,pick-place-wall \
  --episodes 10 --only-successful --workers 2 --out data/byod/ms-pretrain
step collect-target "$HEETR" collect metaworld --tasks door-lock --episodes 10 --only-successful \
  --workers 2 --out data/byod/target

# 4. Pretrain on both (MD p = 0.3, video loss; MS p = 0.7, action + video losses), fine-tune on
#    the 10 door-lock demos (encoder frozen), evaluate on 10 held-out test starts.
train pretrain runs/byod-pretrain "$CONFIGS/pretrain-byod-cpu.toml"
train finetune runs/byod-finetune "$CONFIGS/finetune-cpu.toml" --init runs/byod-pretrain \
  --set datasets.0.path=data/byod/target
step eval "$HEETR" eval --checkpoint runs/byod-finetune --task door-lock --episodes 10 --max-steps 250 \
  --workers 2 --out runs/byod-eval
step eval-expert "$HEETR" eval --policy expert --task door-lock --episodes 10 --max-steps 250 \
  --workers 2 --out runs/byod-eval-expert

echo
echo "==> done in $(awk "BEGIN{printf \"%.0f\", $(date +%s.%N) - $T0}") s; each step: $TIMES"
column -t -s $'\t' "$TIMES"
"$PY" - runs/byod-eval/results.json runs/byod-eval-expert/results.json <<'EOF'
import json, sys
for name, path in zip(["HEETR (your videos + MS)", "the scripted expert"], sys.argv[1:]):
    g = json.load(open(path))["groups"][0]
    mse = g.get("expert_state_action_mse")
    extra = "" if mse is None else f", action MSE {mse:.4f} (always 0: {g['zero_action_mse']:.4f})"
    print(f"door-lock, 10 test starts: {name} {g['successes']}/{g['episodes_run']} ({100 * g['success_rate']:.0f} %){extra}")
EOF
echo "datasets: $OUT/data/byod/{videos,md-videos,ms-pretrain,target}"
echo "runs:     $OUT/runs/byod-{pretrain,finetune} (loss curves: loss.png); eval: $OUT/runs/byod-eval{,-expert}/results.json"
