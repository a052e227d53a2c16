#!/usr/bin/env bash
# Benchmark-only venv with PyTorch from PyPI (~5 GB with the CUDA libraries; CPU is what we use).
# Not a dependency of the product: only benches/pytorch_twin needs it.
set -euo pipefail
cd "$(dirname "$0")/.."
VENV=.venv-bench
if [ ! -x "$VENV/bin/python" ]; then
  python3 -m venv "$VENV"
fi
echo '*' > "$VENV/.gitignore"   # never committed
"$VENV/bin/pip" install --quiet --upgrade pip
nice -n 19 "$VENV/bin/pip" install --quiet -r benches/requirements.txt   # pinned
"$VENV/bin/python" -c 'import torch, numpy; print("torch", torch.__version__, "numpy", numpy.__version__)'
