#!/usr/bin/env bash
# The GPU code path on a software Vulkan device (Mesa's lavapipe): the tier of tests that runs
# burn's GPU backend (cubecl: autotune + fusion) on any machine, no GPU needed. Not part of
# scripts/test.sh or CI (it builds burn's GPU stack: docs/TRAINING.md "GPUs" says what it takes).
#
#   [HEETR=path/to/heetr] scripts/test_gpu_backend.sh [--feature vulkan|wgpu] [--adapter cpu|best]
#       [--cli-only] [--out DIR]
#
# 1. installs the Vulkan loader and Mesa's drivers when no Vulkan driver is there
#    (apt-get install libvulkan1 mesa-vulkan-drivers; root or sudo);
# 2. `cargo test --release -p heetr-core --features F --test gpu_backend`: the small models' forward,
#    losses and every gradient on the GPU backend against the CPU backend (tolerances in the
#    test), and a checkpoint trained on the GPU loaded on the CPU and back;
# 3. with `heetr` built `--release --features F` (the build scripts/gpu_check.sh uses, so the two
#    share one build of burn's GPU stack): 20 pretraining steps on the GPU device
#    (checkpoints at 10 and 20) on the committed door-lock fixture, a CPU fine-tune from that
#    checkpoint, and `heetr eval` of the CPU checkpoint on the GPU device and on the CPU,
#    2 Meta-World door-lock episodes each: both evals must load it and agree on the action
#    error along the expert's trajectory (same weights, two backends).
# --feature: wgpu (default: WGSL through naga, the device `wgpu`; passes on lavapipe) or vulkan
# (cubecl's own SPIR-V, the device `vulkan`: lavapipe crashes compiling one of its matmul kernels,
# Mesa 22.3.6 and 25.0.7; for a real GPU's driver).
# --adapter: cpu (default: CUBECL_WGPU_DEFAULT_DEVICE=Cpu, i.e. lavapipe even where a GPU is
# present) or best (the adapter wgpu ranks best: a real GPU where there is one).
# --cli-only: skip step 2 (its test build is the long one) and run step 3 alone.
# HEETR: a heetr already built with --features F (e.g. copied from the machine that built it);
# then step 3 builds nothing.
# Python: $HEETR_PYTHON or .venv/bin/python (scripts/setup_python.sh makes it).
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
FEATURE=wgpu ADAPTER=cpu OUT="" CLI_ONLY=0
while [ $# -gt 0 ]; do
  case "$1" in
    --feature|--adapter|--out) [ $# -ge 2 ] || { echo "test_gpu_backend.sh: $1 needs a value" >&2; exit 2; } ;;
  esac
  case "$1" in
    --feature) FEATURE=$2; shift 2 ;;
    --adapter) ADAPTER=$2; shift 2 ;;
    --out) OUT=$2; shift 2 ;;
    --cli-only) CLI_ONLY=1; shift ;;
    -h|--help) sed -n 2,28p "$0"; exit 0 ;;
    *) echo "test_gpu_backend.sh: unknown argument $1 (try --help)" >&2; exit 2 ;;
  esac
done
case "$FEATURE" in vulkan|wgpu) ;; *) echo "test_gpu_backend.sh: --feature must be vulkan or wgpu" >&2; exit 2 ;; esac
case "$ADAPTER" in
  cpu) export CUBECL_WGPU_DEFAULT_DEVICE=Cpu ;;
  best) unset CUBECL_WGPU_DEFAULT_DEVICE ;;
  *) echo "test_gpu_backend.sh: --adapter must be cpu or best" >&2; exit 2 ;;
esac
[ -z "${HEETR:-}" ] || [ -x "$HEETR" ] || { echo "test_gpu_backend.sh: HEETR=$HEETR is not an executable file" >&2; exit 2; }
DEVICE=$FEATURE
T0=$(date +%s)
step() { echo; echo "==> $* [$(date +%H:%M:%S), +$(( $(date +%s) - T0 )) s]"; }

# ------------------------------------------------------------------ 1. a Vulkan driver
has_vulkan() {
  ldconfig -p | grep -q 'libvulkan\.so\.1' && ls /usr/share/vulkan/icd.d/*.json > /dev/null 2>&1
}
if ! has_vulkan; then
  step "install the Vulkan loader and Mesa's drivers (lavapipe)"
  SUDO=""
  [ "$(id -u)" = 0 ] || SUDO=sudo
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq --no-install-recommends libvulkan1 mesa-vulkan-drivers
  has_vulkan || { echo "test_gpu_backend.sh: still no Vulkan driver after apt-get (libvulkan1, mesa-vulkan-drivers)" >&2; exit 1; }
fi
echo "Vulkan drivers: $(ls /usr/share/vulkan/icd.d/ | tr '\n' ' ')"
PY=${HEETR_PYTHON:-$ROOT/.venv/bin/python}
[ -x "$PY" ] || { step "python environment"; scripts/setup_python.sh; }

# Mesa's Vulkan WSI asks for XDG_RUNTIME_DIR even with no display; a private one keeps it quiet.
if [ -z "${XDG_RUNTIME_DIR:-}" ]; then
  export XDG_RUNTIME_DIR; XDG_RUNTIME_DIR=$(mktemp -d); chmod 700 "$XDG_RUNTIME_DIR"
fi

# ------------------------------------------------------------------ 2. the model, GPU vs CPU
rc=0
if [ "$CLI_ONLY" = 1 ]; then
  step "step 2 (the model's GPU tests) skipped: --cli-only"
else
  step "cargo test --release -p heetr-core --features $FEATURE --test gpu_backend"
  HEETR_TEST_DEVICE=$DEVICE cargo test --locked --release -p heetr-core --features "$FEATURE" --test gpu_backend -- --nocapture --test-threads 1 || rc=$?
  if [ "$rc" != 0 ]; then
    echo "test_gpu_backend.sh: the GPU tests failed (exit $rc). A segmentation fault inside libvulkan_lvp.so while" >&2
    echo "  creating a compute pipeline is lavapipe crashing on one of burn's SPIR-V kernels (seen with Mesa 22.3.6 and" >&2
    echo "  25.0.7 and --feature vulkan, docs/TRAINING.md \"GPUs\"); the default --feature wgpu (WGSL) passes there; or another driver" >&2
    echo "  (VK_ICD_FILENAMES=/path/to/icd.json)." >&2
    exit "$rc"
  fi
fi

# ------------------------------------------------------------------ 3. the binary on the device
if [ -n "${HEETR:-}" ]; then
  H=$HEETR
  step "prebuilt $H (HEETR; it must be built with --features $FEATURE)"
else
  step "cargo build --release -p heetr-cli --features $FEATURE"
  cargo build --locked -q --release -p heetr-cli --features "$FEATURE"
  H="${CARGO_TARGET_DIR:-$ROOT/target}/release/heetr"
fi
W=${OUT:-$ROOT/target/gpu-backend}
rm -rf "$W"; mkdir -p "$W"
FIX=data/fixtures/metaworld/door-lock
"$H" bench --device "$DEVICE" --steps 0 --policy-steps 0 | tee "$W/device.json"

step "pretrain 20 steps on $DEVICE"
"$H" pretrain --config configs/metaworld/pretrain-no-video-tiny.toml --set datasets.0.path=$FIX \
  --set train.steps=20 --set train.checkpoint_every=10 --set train.validate_every=10 \
  --set train.health_every=10 --set train.device="$DEVICE" --out "$W/pre-gpu"
"$PY" - "$W/pre-gpu/metrics.jsonl" <<'PY'
import json, math, sys
rows = [json.loads(l) for l in open(sys.argv[1])]
steps = [r for r in rows if r.get("kind") == "train"]
assert [r["step"] for r in steps] == list(range(1, 21)), f"steps 1..20 expected in {sys.argv[1]}"
bad = [r for r in steps if not math.isfinite(r["total"])]
assert not bad, f"non-finite losses: {bad[:2]}"
wps = sorted(r["windows_per_s"] for r in steps[1:])
print(f"20 steps, loss {steps[0]['total']:.4f} -> {steps[-1]['total']:.4f}, "
      f"median {wps[len(wps) // 2]:.1f} windows/s")
PY
ls "$W/pre-gpu/checkpoints"

step "fine-tune on the CPU from the $DEVICE checkpoint"
"$H" finetune --config configs/metaworld/finetune-tiny.toml --init "$W/pre-gpu" \
  --set datasets.0.path=$FIX --set datasets.0.filter.shortest=2 --set train.steps=4 \
  --set train.checkpoint_every=4 --set train.validate_every=4 --set train.health_every=4 \
  --set train.device=cpu --out "$W/ft-cpu"

for d in "$DEVICE" cpu; do
  step "eval the CPU checkpoint on $d: 2 door-lock episodes"
  "$H" eval --checkpoint "$W/ft-cpu" --task door-lock --episodes 2 --max-steps 60 \
    --device "$d" --python "$PY" --out "$W/eval-$d"
done
"$PY" - "$W/eval-$DEVICE/results.json" "$W/eval-cpu/results.json" <<'PY'
import json, sys
def walk(x, path=""):
    if isinstance(x, dict):
        for k, v in x.items():
            yield from walk(v, f"{path}.{k}")
    elif isinstance(x, list):
        for i, v in enumerate(x):
            yield from walk(v, f"{path}[{i}]")
    else:
        yield path, x
gpu, cpu = (json.load(open(p)) for p in sys.argv[1:3])
g = {k: v for k, v in walk(gpu) if "mse" in k.lower()}
c = {k: v for k, v in walk(cpu) if "mse" in k.lower()}
assert g and g.keys() == c.keys(), f"action errors: {sorted(g)} vs {sorted(c)}"
worst = 0.0
for k in g:
    if isinstance(g[k], (int, float)) and isinstance(c[k], (int, float)):
        d = abs(g[k] - c[k]) / max(abs(c[k]), 1e-6)
        worst = max(worst, d)
        assert d <= 1e-3, f"{k}: GPU {g[k]} vs CPU {c[k]}"
print(f"eval on both devices: {len(g)} action-error fields agree (worst relative difference {worst:.1e})")
PY
step "done: every check passed ($(( $(date +%s) - T0 )) s); outputs in $W"
