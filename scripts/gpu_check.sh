#!/usr/bin/env bash
# The one script to run on a machine with a GPU: what the device is, the paper model's training
# windows/s and cached eval step time there with the CPU's beside it, and a 2-cell Figure 2
# (scripts/figure2.sh --budget tiny) with every training and eval on the device.
#
#   HEETR=path/to/heetr scripts/gpu_check.sh [--device cuda|vulkan|wgpu[:N]] [--tiny]
#                                            [--gpu-batch N] [--out DIR]
#
# HEETR: a heetr built with the device's feature (`cargo build --release -p heetr-cli --features
# cuda|vulkan|wgpu` on a machine that can build it: a GPU machine may reach no registry, and the
# cuda build downloads LLVM, docs/TRAINING.md "GPUs"); without HEETR the script builds one here.
# Python with Meta-World for the Figure 2 cells: $HEETR_PYTHON or .venv/bin/python.
# --device: default cuda. --tiny: the small model and a handful of steps instead of the paper
# model (for a software device such as lavapipe, where the paper model takes minutes a step).
# --gpu-batch: one more training measurement on the device alone at this batch (default 32; 0
# skips it; the paper trains at 256, the CPU column is at batch 8, where a GPU is underfed).
# Writes DIR (default runs/gpu-check-DEVICE): gpu_check.log (everything printed), bench.jsonl
# (`heetr bench`, both devices), summary.md (the table), figure2/ (the sweep and its figure2.md).
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
DEVICE=cuda TINY=0 OUT="" GPU_BATCH=""
while [ $# -gt 0 ]; do
  case "$1" in
    --device|--out|--gpu-batch) [ $# -ge 2 ] || { echo "gpu_check.sh: $1 needs a value" >&2; exit 2; } ;;
  esac
  case "$1" in
    --device) DEVICE=$2; shift 2 ;;
    --tiny) TINY=1; shift ;;
    --gpu-batch) GPU_BATCH=$2; shift 2 ;;
    --out) OUT=$2; shift 2 ;;
    -h|--help) sed -n 2,18p "$0"; exit 0 ;;
    *) echo "gpu_check.sh: unknown argument $1 (try --help)" >&2; exit 2 ;;
  esac
done
source "$ROOT/scripts/lib/common.sh"
check_device "$DEVICE"
[[ -z $GPU_BATCH || $GPU_BATCH =~ ^[0-9]+$ ]] || { echo "gpu_check.sh: --gpu-batch must be a number (got '$GPU_BATCH')" >&2; exit 2; }
[ "$DEVICE" != cpu ] || { echo "gpu_check.sh: --device must be a GPU device (cuda, vulkan, wgpu)" >&2; exit 2; }
OUT=${OUT:-runs/gpu-check-${DEVICE//:/-}}
mkdir -p "$OUT"
OUT=$(cd "$OUT" && pwd)
exec > >(tee "$OUT/gpu_check.log") 2>&1
T0=$(date +%s)
if [ -z "${HEETR:-}" ]; then
  step "build heetr --features ${DEVICE%%:*} (release)"
  cargo build -q --release -p heetr-cli --features "${DEVICE%%:*}"
  HEETR="${CARGO_TARGET_DIR:-$ROOT/target}/release/heetr"
fi
PY=${HEETR_PYTHON:-$ROOT/.venv/bin/python}
[ -x "$PY" ] || { echo "gpu_check.sh: no Python at $PY (set HEETR_PYTHON, or run scripts/setup_python.sh)" >&2; exit 2; }

step "the machine"
echo "date: $(date -u +%FT%TZ)  host: $(hostname)  heetr: $HEETR ($("$HEETR" --version))"
echo "git: $(git rev-parse --short HEAD 2>/dev/null || echo '?')  cpu: $(nproc) cores, $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | xargs)"
command -v nvidia-smi > /dev/null && { nvidia-smi --query-gpu=name,driver_version,memory.total --format=csv,noheader || true; }
command -v vulkaninfo > /dev/null && vulkaninfo --summary 2>/dev/null | grep -E 'deviceName|driverName|apiVersion' || true
env | grep -E '^(CUBECL_|CUDARC_|RAYON_NUM_THREADS)' || true

if [ "$TINY" = 1 ]; then
  BENCH=(--model small --steps 2 --policy-steps 5); BATCH=4
  GPU_BATCH=${GPU_BATCH:-0}
else
  BENCH=(--model paper --steps 5 --policy-steps 30); BATCH=8
  GPU_BATCH=${GPU_BATCH:-32}
fi
: > "$OUT/bench.jsonl"
for d in "$DEVICE" cpu; do
  step "heetr bench --device $d ${BENCH[*]} --batch $BATCH"
  "$HEETR" bench --device "$d" "${BENCH[@]}" --batch "$BATCH" | tee -a "$OUT/bench.jsonl"
done
if [ "$GPU_BATCH" -gt 0 ]; then
  step "heetr bench --device $DEVICE at batch $GPU_BATCH (the device alone)"
  "$HEETR" bench --device "$DEVICE" --model "${BENCH[1]}" --steps "${BENCH[3]}" --batch "$GPU_BATCH" --policy-steps 0 \
    | grep '"mode":"train"' | tee -a "$OUT/bench.jsonl"
fi
"$PY" - "$OUT/bench.jsonl" "$DEVICE" > "$OUT/summary.md" <<'PY'
import json, sys
rows = [json.loads(l) for l in open(sys.argv[1])]
gpu, cpu = sys.argv[2], "cpu"
def get(dev, mode, key, **kw):
    for r in rows:
        if r["device"] == dev and r["mode"] == mode and all(r.get(k) == v for k, v in kw.items()):
            return r[key]
tr = [r for r in rows if r["mode"] == "train"][0]
big = [r for r in rows if r["mode"] == "train" and r["device"] == gpu and r["batch"] != tr["batch"]]
print(f"model `{tr['model']}`, training batch {tr['batch']} (median of {tr['steps']} steps after a warm-up), "
      f"policy step at a full window (median)\n")
print(f"| | {gpu}: {get(gpu, 'device', 'adapter')} | cpu: {get(cpu, 'device', 'adapter')} | {gpu} / cpu |")
print("|---|---|---|---|")
for label, mode, key, kw, better_high in [
    ("training windows/s", "train", "windows_per_s", {}, True),
    ("training s/step", "train", "s_per_step", {}, False),
    ("eval step ms (frame cache)", "infer", "ms_per_step", {"cache": True}, False),
    ("eval step ms (no cache)", "infer", "ms_per_step", {"cache": False}, False),
]:
    g, c = get(gpu, mode, key, **kw), get(cpu, mode, key, **kw)
    speed = g / c if better_high else c / g
    print(f"| {label} | {g:g} | {c:g} | {speed:.2f}x as fast |")
for r in big:
    print(f"| training windows/s at batch {r['batch']} | {r['windows_per_s']:g} | | |")
PY
cat "$OUT/summary.md"

step "Figure 2, 2 cells (--budget tiny) on $DEVICE"
HEETR=$HEETR HEETR_PYTHON=$PY scripts/figure2.sh --budget tiny --device "$DEVICE" --out "$OUT/figure2"
step "done in $(( $(date +%s) - T0 )) s: $OUT (summary.md, figure2/figure2.md)"
