# Shared by the reproduction scripts (figure2.sh, robosuite_table.sh): source it, don't run it.

# step MESSAGE: a progress line with the wall-clock time.
step() { echo "==> $* [$(date +%H:%M:%S)]"; }

# heetr_binary BUDGET: the heetr to run, in HEETR. Given HEETR is used as is; otherwise heetr-cli
# is built, release for real budgets (1.8x the dev profile's speed, docs/BENCHMARKS.md: burn's
# generic kernels are instantiated in our crates), dev for the tiny smoke test (the build the
# tests made).
heetr_binary() {
  if [ -z "${HEETR:-}" ]; then
    local profile=release
    [ "$1" = tiny ] && profile=debug
    cargo build -q -p heetr-cli $([ "$profile" = release ] && echo --release)
    HEETR="${CARGO_TARGET_DIR:-$ROOT/target}/$profile/heetr"
  fi
  PY=${HEETR_PYTHON:-$ROOT/.venv/bin/python}
}

# check_device NAME: cpu, cuda[:N], wgpu[:N] or vulkan[:N] (heetr checks again that it was
# built for it).
check_device() {
  [[ $1 =~ ^(cpu|(cuda|wgpu|vulkan)(:[0-9]+)?)$ ]] || {
    echo "$(basename "$0"): --device must be cpu, cuda[:N], wgpu[:N] or vulkan[:N] (got '$1')" >&2
    exit 2
  }
}

# run_sweep SPEC LAUNCHER PAR FINISH_CMD [EXTRA...]: `heetr sweep run`; with the Slurm launcher it
# returns after submission, saying to run FINISH_CMD once `heetr sweep status` shows all done,
# and exits the calling script (nothing has to stay running).
# Locally, K jobs at a time share this machine's cores: each job's rayon pool gets cores / K
# threads (RAYON_NUM_THREADS, unless set). On 2 cores two 1-thread trainings make 1.5-1.7x the
# windows/s of one 2-thread training (docs/BENCHMARKS.md, "Jobs side by side").
run_sweep() {
  local spec=$1 launcher=$2 par=$3 finish=$4
  shift 4
  if [ "$launcher" = local ] && [ "$par" -gt 1 ] && [ -z "${RAYON_NUM_THREADS:-}" ]; then
    local cores
    cores=$(nproc)
    export RAYON_NUM_THREADS=$(( cores / par > 0 ? cores / par : 1 ))
    echo "$par jobs at a time on $cores cores: RAYON_NUM_THREADS=$RAYON_NUM_THREADS per job"
  fi
  step "heetr sweep run ($launcher, $par at a time)"
  "$HEETR" sweep run "$spec" --launcher "$launcher" -j "$par" "$@"
  if [ "$launcher" = slurm ]; then
    echo "submitted; when \`$HEETR sweep status $spec\` shows every job done:"
    echo "  $finish"
    exit 0
  fi
}

# aggregate SPEC: the status line, then `heetr sweep aggregate` (csv, json, md).
aggregate() {
  "$HEETR" sweep status "$1" | tail -1
  "$HEETR" sweep aggregate "$1"
}
