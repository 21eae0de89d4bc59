#!/usr/bin/env bash
# Set up (scripts/setup.sh), then run the main job.
# For now: check a YCB-Video root and measure training-sample throughput on it. The root is
# $YCB_ROOT, else the real sample frames beside the project (../shared/data/ycbv_mini).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
VENV=${VENV:-.venv}
ROOT=${YCB_ROOT:-${YCB_SAMPLE_ROOT:-../shared/data/ycbv_mini}}
if [ ! -d "$ROOT" ]; then
    echo "demo: no YCB-Video root at $ROOT; set YCB_ROOT to a YCB-Video folder" >&2
    exit 2
fi
"$VENV/bin/ycb-tools" check "$ROOT"
"$VENV/bin/python" benchmarks/bench_dataset.py "$ROOT" --samples 100
