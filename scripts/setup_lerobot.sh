#!/usr/bin/env bash
# Set up LeRobot in venvs of its own, outside the env server's .venv (LeRobot pulls torch, ~5 GB
# from PyPI with its CUDA libraries). Used to make the LeRobot fixtures under data/fixtures/lerobot/
# with LeRobot's own writer; the importer itself needs only pyarrow + PyAV (python/requirements.txt).
#
#   scripts/setup_lerobot.sh            # both: .venv-lerobot (0.4.4, writes v3.0) and
#                                       #       .venv-lerobot03 (0.3.3, writes v2.1)
#   scripts/setup_lerobot.sh v30        # only .venv-lerobot
#   scripts/setup_lerobot.sh v21        # only .venv-lerobot03
#   PYTHON=python3.11 scripts/setup_lerobot.sh
#
# On Python 3.11 PyPI offers lerobot up to 0.4.4 (0.5+ needs Python >= 3.12). Idempotent.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
PY="${PYTHON:-python3.11}"
command -v "$PY" >/dev/null || PY=python3
which_="${1:-all}"
say() { echo "[setup_lerobot] $*"; }

setup() {  # setup VENV LEROBOT_VERSION
  local venv="$ROOT/$1" ver="$2"
  if [ ! -x "$venv/bin/python" ]; then
    say "creating $venv with $("$PY" --version 2>&1)"
    "$PY" -m venv "$venv"
  fi
  if "$venv/bin/python" -c "import importlib.metadata as m, sys; sys.exit(m.version('lerobot') != '$ver')" 2>/dev/null; then
    say "lerobot $ver present in $venv"
  else
    say "installing lerobot==$ver into $venv (torch is a large download)"
    "$venv/bin/python" -m pip install --disable-pip-version-check -q "lerobot==$ver"
  fi
  "$venv/bin/python" -c "import lerobot, importlib.metadata as m; from lerobot.datasets.lerobot_dataset import LeRobotDataset; print('[setup_lerobot] ok: lerobot', m.version('lerobot'), 'torch', m.version('torch'))"
}

case "$which_" in
  all) setup .venv-lerobot 0.4.4; setup .venv-lerobot03 0.3.3 ;;
  v30) setup .venv-lerobot 0.4.4 ;;
  v21) setup .venv-lerobot03 0.3.3 ;;
  *) echo "setup_lerobot.sh: unknown argument $which_ (all, v30 or v21)" >&2; exit 2 ;;
esac
