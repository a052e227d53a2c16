#!/usr/bin/env bash
# Collection throughput: `heetr collect metaworld` (Rust client + env server + MCAP writing)
# against a pure-Python loop doing the same stepping, expert calls and rendering in one process
# (python -m heetr_env.bench). Runs the two alternately ROUNDS times on the same machine and
# prints steps/s and the bridge overhead. Used for docs/BENCHMARKS.md (## Collection).
#
#   scripts/bench_collect.sh                       # defaults below
#   TASKS=door-lock EPISODES=2 ROUNDS=1 scripts/bench_collect.sh
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
TASKS="${TASKS:-door-lock,door-unlock,bin-picking}"
EPISODES="${EPISODES:-4}"
RES="${RES:-84}"
ROUNDS="${ROUNDS:-2}"
PROFILE="${PROFILE:-dev}"   # dev (deps at opt-level 3) or release
PY="$ROOT/.venv/bin/python"
[ -x "$PY" ] || { echo "no $PY: run scripts/setup_python.sh" >&2; exit 1; }
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$ROOT/target}"
if [ "$PROFILE" = release ]; then
  cargo build -q --release -p heetr-cli --manifest-path "$ROOT/Cargo.toml"; BIN="$CARGO_TARGET_DIR/release/heetr"
else
  cargo build -q -p heetr-cli --manifest-path "$ROOT/Cargo.toml"; BIN="$CARGO_TARGET_DIR/debug/heetr"
fi
export MUJOCO_GL="${MUJOCO_GL:-egl}"
TMP="$(mktemp -d)"; trap 'rm -rf "$TMP"' EXIT
echo "tasks=$TASKS episodes/task=$EPISODES resolution=$RES camera=corner workers=1 profile=$PROFILE; $(nproc) cores, load $(cut -d' ' -f1-3 /proc/loadavg)"
py_rates=(); rs_rates=()
for r in $(seq 1 "$ROUNDS"); do
  py_line="$(cd "$ROOT/python" && "$PY" -m heetr_env.bench --tasks "$TASKS" --episodes "$EPISODES" --resolution "$RES")"
  rs_line="$("$BIN" collect metaworld --tasks "$TASKS" --episodes "$EPISODES" --resolution "$RES" --out "$TMP/r$r" --workers 1 | grep '^rolled out')"
  py_rate="$(sed -E 's/.*\(([0-9.]+) steps\/s\).*/\1/' <<<"$py_line")"
  rs_rate="$(sed -E 's/.*\(([0-9.]+) steps\/s\).*/\1/' <<<"$rs_line")"
  echo "round $r: $py_line | heetr collect: ${rs_line#rolled out }"
  py_rates+=("$py_rate"); rs_rates+=("$rs_rate")
done
"$PY" - "${py_rates[*]}" "${rs_rates[*]}" <<'PYEOF'
import sys
py = [float(x) for x in sys.argv[1].split()]; rs = [float(x) for x in sys.argv[2].split()]
p, r = sum(py) / len(py), sum(rs) / len(rs)
print(f"mean: python loop {p:.1f} steps/s, heetr collect {r:.1f} steps/s, overhead {(p / r - 1) * 100:.1f} %")
PYEOF
du -sh "$TMP" | awk '{print "bytes written (all rounds): " $1}'
