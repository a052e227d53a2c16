#!/usr/bin/env bash
set -euo pipefail
cd <repo>; FEATURE=wgpu DEVICE=wgpu; export CUBECL_WGPU_DEFAULT_DEVICE=Cpu XDG_RUNTIME_DIR=/tmp/xdg; PY=<repo>/.venv/bin/python; T0=$(date +%s)
step() { echo; echo "==> $* [$(date +%H:%M:%S), +$(( $(date +%s) - T0 )) s]"; }
OUT=<out>
step "cargo build --release -p heetr-cli --features $FEATURE"
true
H=<heetr --features wgpu>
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
