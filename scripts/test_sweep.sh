#!/usr/bin/env bash
# End-to-end tests of `heetr sweep` with real training and MuJoCo evals (called by
# tests/sweep_e2e.rs with HEETR_SWEEP_E2E=1, or by hand):
#   1. the tiny Figure 2 budget through the local launcher (2 cells), then an idempotent rerun
#      that must recompute nothing;
#   2. the same tiny grid through the Slurm launcher on the single-node cluster that
#      scripts/setup_slurm.sh started (or starts here when root), then the daemons are stopped by
#      their PIDs. Without Slurm this part prints SKIP and why; it never passes as if it ran.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
HEETR=${HEETR:-${CARGO_TARGET_DIR:-$ROOT/target}/debug/heetr}
export HEETR
PY=${HEETR_PYTHON:-$ROOT/.venv/bin/python}
W=$(mktemp -d /tmp/heetr-sweep-test.XXXXXX)
trap 'rm -rf "$W"' EXIT
if ! "$PY" -c 'import metaworld' 2>/dev/null; then
  echo "SKIP test_sweep.sh: no Meta-World in $PY (scripts/setup_python.sh)"; exit 0
fi

echo "== tiny budget, local launcher"
t0=$(date +%s)
scripts/figure2.sh --budget tiny --out "$W/local" >"$W/local.log" 2>&1 || { tail -30 "$W/local.log"; exit 1; }
echo "   took $(( $(date +%s) - t0 )) s"
n=$(ls "$W"/local/cells/*/results.json | wc -l)
[ "$n" = 2 ] || { echo "expected 2 cell results, got $n"; exit 1; }
grep -q '^door-lock-v3,5,heetr,' "$W/local/figure2.csv" || { cat "$W/local/figure2.csv"; exit 1; }
[ -s "$W/local/figure2.png" ] || { echo "no plot"; exit 1; }
# the tiny budget renders simplified meshes (--mesh-detail 0.1): each eval took it from its run's data
for f in $(find "$W/local/cells" -name results.json); do
  grep -q '"mesh_detail": 0.1,' "$f" || { echo "$f: rendered without the training data's mesh detail 0.1"; exit 1; }
done
before=$(stat -c %Y "$W"/local/cells/*/results.json | md5sum)
out=$("$HEETR" sweep run "$W/local/figure2.toml")
echo "$out" | grep -q '0 ran, 3 skipped (already done), 0 failed' || { echo "rerun: $out"; exit 1; }
[ "$(stat -c %Y "$W"/local/cells/*/results.json | md5sum)" = "$before" ] || { echo "rerun rewrote results"; exit 1; }
echo "   ok: 2 cells, figure2.csv/png, idempotent rerun"

echo "== tiny budget, slurm launcher"
SD=${HEETR_SLURM_DIR:-/tmp/heetr-slurm}
if [ ! -f "$SD/env" ] && [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null; then
  scripts/setup_slurm.sh
fi
if [ ! -f "$SD/env" ]; then
  echo "SKIP slurm part: no single-node Slurm ($SD/env missing; run scripts/setup_slurm.sh as root)"
  exit 0
fi
# shellcheck disable=SC1091
. "$SD/env"
trap 'scripts/setup_slurm.sh stop; rm -rf "$W"' EXIT
command -v sbatch >/dev/null || { echo "SKIP slurm part: no sbatch"; exit 0; }
mkdir -p "$W/slurm"; cp -r "$W/local/data" "$W/slurm/data"   # reuse the collection
t0=$(date +%s)
scripts/figure2.sh --budget tiny --launcher slurm -j 2 --out "$W/slurm" -- --time 00:20:00 --requeue >"$W/slurm.log" 2>&1 \
  || { tail -30 "$W/slurm.log"; exit 1; }
grep -q 'submitted cells-heetr: array 2, afterok:' "$W/slurm.log" || { cat "$W/slurm.log"; exit 1; }
finished=0
for _ in $(seq 600); do
  case "$("$HEETR" sweep status "$W/slurm/figure2.toml" | tail -1)" in
    *" 0 started, 0 pending") finished=1; break ;;
  esac
  sleep 1
done
[ "$finished" = 1 ] || { echo "slurm sweep did not finish in 10 min"; squeue || true; tail -20 "$W"/slurm/logs/* || true; exit 1; }
echo "   took $(( $(date +%s) - t0 )) s"
"$HEETR" sweep status "$W/slurm/figure2.toml"
"$HEETR" sweep status "$W/slurm/figure2.toml" | tail -1 | grep -q '3 jobs: 3 done, 0 failed' || exit 1
ls "$W"/slurm/logs/slurm-*_*.out >/dev/null
scripts/figure2.sh --budget tiny --out "$W/slurm" --plot-only >/dev/null
grep -q '^door-lock-v3,5,heetr,' "$W/slurm/figure2.csv"
echo "   ok: 3 array tasks in 2 dependent stages, results and per-task logs"
