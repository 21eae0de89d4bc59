#!/usr/bin/env bash
# The benchmark suite on this machine, one JSON file (benchmarks/run.py): by default
# benchmarks/results/<cpu|cuda>.json. Arguments go to benchmarks/run.py, e.g.
#   scripts/bench.sh --quick --only pose eval
#   scripts/bench.sh --device cpu --out benchmarks/results/laptop.json
set -euo pipefail
cd "$(dirname "$0")/.."
VENV=${VENV:-.venv}
exec "$VENV/bin/python" benchmarks/run.py "$@"
