#!/usr/bin/env bash
# Evaluation time with and without the expert cache (`heetr eval --expert-cache`): one checkpoint
# on the same test starts, ROUNDS rounds of (no cache | cache filled in this round | cache read),
# in turn, so the three sides see the same machine. Prints each run's wall time with the load
# average, then the medians and the ratios, and checks the three reports agree episode for
# episode. Used for docs/BENCHMARKS.md (## Evaluation).
#
#   CHECKPOINT=runs/ft-door-lock scripts/bench_eval.sh           # a fine-tuned run dir
#   CHECKPOINT=... TASK=door-lock EPISODES=10 ROUNDS=3 HEETR=target/release/heetr scripts/bench_eval.sh
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
: "${CHECKPOINT:?set CHECKPOINT to a run or checkpoint directory}"
TASK="${TASK:-door-lock}" EPISODES="${EPISODES:-10}" MAX_STEPS="${MAX_STEPS:-250}" ROUNDS="${ROUNDS:-3}"
HEETR="${HEETR:-$ROOT/target/release/heetr}"
PY="$ROOT/.venv/bin/python"
[ -x "$PY" ] || { echo "no $PY: run scripts/setup_python.sh" >&2; exit 1; }
[ -x "$HEETR" ] || { echo "no $HEETR: cargo build --release -p heetr-cli" >&2; exit 1; }
export RAYON_NUM_THREADS="${RAYON_NUM_THREADS:-1}"   # as a sweep cell runs it
TMP="$(mktemp -d)"; trap 'rm -rf "$TMP"' EXIT
echo "task=$TASK episodes=$EPISODES max_steps=$MAX_STEPS rounds=$ROUNDS RAYON_NUM_THREADS=$RAYON_NUM_THREADS; $(nproc) cores; $(date -u +%FT%TZ)"
one() { # $1 = label, $2 = out, rest = extra args; prints the wall seconds
  local t0 t1
  t0=$(date +%s.%N)
  "$HEETR" eval --checkpoint "$CHECKPOINT" --task "$TASK" --episodes "$EPISODES" --max-steps "$MAX_STEPS" \
    --seed 0 --device cpu --python "$PY" --out "$2" "${@:3}" > "$2.log" 2>&1 ||
    { echo "$1 failed:" >&2; cat "$2.log" >&2; exit 1; }
  t1=$(date +%s.%N)
  awk -v a="$t0" -v b="$t1" 'BEGIN { printf "%.1f\n", b - a }'
}
for r in $(seq 1 "$ROUNDS"); do
  rm -rf "$TMP/cache"
  a=$(one none "$TMP/none$r")
  b=$(one fill "$TMP/fill$r" --expert-cache "$TMP/cache")
  c=$(one read "$TMP/read$r" --expert-cache "$TMP/cache")
  echo "round $r: no cache ${a} s | cache filled ${b} s | cache read ${c} s  (load $(cut -d' ' -f1-3 /proc/loadavg))"
  echo "$a $b $c" >> "$TMP/times"
done
"$PY" - "$TMP" "$ROUNDS" <<'PYEOF'
import json, statistics, sys
tmp, rounds = sys.argv[1], int(sys.argv[2])
rows = [list(map(float, l.split())) for l in open(f"{tmp}/times")]
med = [statistics.median(r[i] for r in rows) for i in range(3)]
print(f"median: no cache {med[0]:.1f} s, cache filled {med[1]:.1f} s, cache read {med[2]:.1f} s")
print(f"ratio no cache / cache read: {med[0] / med[2]:.2f}x (per round: "
      + ", ".join(f"{r[0] / r[2]:.2f}" for r in rows) + f"); cache filled / no cache: {med[1] / med[0]:.2f}x")
def eps(p):
    return [[(e["variation"], e["success"], e["length"], e.get("expert_state_action_mse"))
             for e in g["episodes"]] for g in json.load(open(p))["groups"]]
base = eps(f"{tmp}/none1/results.json")
for r in range(1, rounds + 1):
    for side in ("none", "fill", "read"):
        assert eps(f"{tmp}/{side}{r}/results.json") == base, f"{side}{r} differs from none1"
print(f"all {3 * rounds} reports agree episode for episode (success, length, action MSE)")
PYEOF
