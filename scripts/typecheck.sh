#!/usr/bin/env bash
# Type-check the library packages with mypy (settings in pyproject.toml, [tool.mypy]).
# The folders are mapped to their import names (data/ycb_tools -> ycb_tools, eval -> ycb_eval)
# through a temporary folder of links, as the installed package maps them.
set -euo pipefail
cd "$(dirname "$0")/.."
VENV=${VENV:-.venv}
ROOT=$(pwd)
LINKS=$(mktemp -d)
trap 'rm -rf "$LINKS"' EXIT
ln -s "$ROOT/data/ycb_tools" "$LINKS/ycb_tools"
ln -s "$ROOT/eval" "$LINKS/ycb_eval"
ln -s "$ROOT/symmetrynet" "$LINKS/symmetrynet"
ln -s "$ROOT/densefusion_sym" "$LINKS/densefusion_sym"
cd "$LINKS"
"$ROOT/$VENV/bin/mypy" --config-file "$ROOT/pyproject.toml" --cache-dir "$ROOT/.mypy_cache" \
    -p ycb_tools -p ycb_eval -p symmetrynet -p densefusion_sym
