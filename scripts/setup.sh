#!/usr/bin/env bash
# Create .venv (if absent) and install densefusion-sym with its test extra.
# torch is installed first and explicitly: a bare `torch` requirement would make pip
# resolve a multi-GB CUDA build. An already installed torch is kept.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/system-deps.sh
PY=${PYTHON:-python3}
VENV=${VENV:-.venv}
if [ ! -x "$VENV/bin/python" ]; then
    if "$PY" -c "import torch" >/dev/null 2>&1; then
        # Reuse the torch the base interpreter already has.
        "$PY" -m venv --system-site-packages "$VENV"
    else
        "$PY" -m venv "$VENV"
    fi
fi
PIP="$VENV/bin/python -m pip"
if ! "$VENV/bin/python" -c "import torch" >/dev/null 2>&1; then
    # Set TORCH_SPEC to pick another build (e.g. one matching your CUDA).
    $PIP install --quiet "${TORCH_SPEC:-torch==2.13.0}"
fi
$PIP install --quiet -e ".[test]"
