#!/usr/bin/env bash
# Set up the Python env server's environment: the GL libraries for headless rendering (apt) and
# the venv at <repo>/.venv with the pinned requirements (python/requirements*.txt).
# Idempotent: rerunning installs only what is missing. Works as root on a fresh Debian 12 (CI).
#
#   scripts/setup_python.sh            # runtime + dev (pytest, mcap) requirements
#   scripts/setup_python.sh --no-dev   # runtime only
#   PYTHON=python3.11 scripts/setup_python.sh
set -euo pipefail

ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
VENV="$ROOT/.venv"
PY="${PYTHON:-python3}"
DEV=1
for arg in "$@"; do
  case "$arg" in
    --no-dev) DEV=0 ;;
    -h|--help) sed -n 2,9p "$0"; exit 0 ;;
    *) echo "setup_python.sh: unknown argument $arg (try --help)" >&2; exit 2 ;;
  esac
done
say() { echo "[setup_python] $*"; }

# 1. GL libraries: EGL (libegl1 libgl1 libgl1-mesa-dri) and the OSMesa fallback (libosmesa6); g++
#    for meshoptimizer, which PyPI serves as source only (python/requirements.txt).
APT_PKGS=(libegl1 libgl1 libgl1-mesa-dri libosmesa6 g++)
missing=()
for p in "${APT_PKGS[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if ((${#missing[@]})); then
  SUDO=""
  if [ "$(id -u)" -ne 0 ]; then
    if command -v sudo >/dev/null; then SUDO="sudo"; else
      say "missing apt packages: ${missing[*]}; not root and no sudo: install them yourself"; exit 1
    fi
  fi
  say "installing apt packages: ${missing[*]}"
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y --no-install-recommends "${missing[@]}"
else
  say "apt packages present: ${APT_PKGS[*]}"
fi

# 2. The venv (python3-venv is needed on Debian for `python3 -m venv`).
if [ ! -x "$VENV/bin/python" ]; then
  if ! command -v "$PY" >/dev/null && command -v apt-get >/dev/null && [ "$(id -u)" -eq 0 ]; then
    say "installing python3 python3-venv"
    apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y --no-install-recommends python3 python3-venv
  fi
  command -v "$PY" >/dev/null || { say "no $PY found: install Python >= 3.10 (or set PYTHON=...)"; exit 1; }
  if ! "$PY" -m venv --help >/dev/null 2>&1 || ! "$PY" -c 'import ensurepip' >/dev/null 2>&1; then
    if command -v apt-get >/dev/null && [ "$(id -u)" -eq 0 ]; then
      say "installing python3-venv"
      apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y --no-install-recommends python3-venv
    fi
  fi
  say "creating venv $VENV with $("$PY" --version 2>&1)"
  "$PY" -m venv "$VENV"
else
  say "venv exists: $VENV ($("$VENV/bin/python" --version 2>&1))"
fi

# 3. Pinned requirements; pip skips what is already installed at the pinned version.
REQ="$ROOT/python/requirements.txt"
[ "$DEV" = 1 ] && REQ="$ROOT/python/requirements-dev.txt"
say "installing $(basename "$REQ") into the venv"
"$VENV/bin/python" -m pip install --disable-pip-version-check -q -r "$REQ"

# 3b. robosuite 1.5.2, lean: python/requirements-robosuite.txt (robosuite and its runtime
# dependencies, all pinned) with --no-deps, because robosuite's declared dependencies would build
# evdev from source and pull unused IK packages (that file says why). pip skips what is present.
say "installing requirements-robosuite.txt (--no-deps) into the venv"
"$VENV/bin/python" -m pip install --disable-pip-version-check -q --no-deps -r "$ROOT/python/requirements-robosuite.txt"

# 4. Smoke test: the server's suites import and a GL context can be made.
say "checking: import metaworld, robosuite, mujoco; offscreen GL (MUJOCO_GL=${MUJOCO_GL:-egl})"
MUJOCO_GL="${MUJOCO_GL:-egl}" PYTHONPATH="$ROOT/python" "$VENV/bin/python" -W ignore -c '
import mujoco, metaworld, numpy, heetr_env
import robosuite
ctx = mujoco.GLContext(8, 8); ctx.make_current(); ctx.free()
print("[setup_python] ok: mujoco", mujoco.__version__, "robosuite", robosuite.__version__, "numpy", numpy.__version__, "heetr_env", heetr_env.__version__)
'
say "done: the heetr binary finds $VENV/bin/python by itself (or pass --python / set HEETR_PYTHON)"
