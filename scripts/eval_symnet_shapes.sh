#!/usr/bin/env bash
# The figures of the SymmetryNet model card for a run of scripts/train_symnet_shapes.sh (or any
# SymmetryNet checkpoint): the checkpoint exported with this version's inference defaults, then
# `ycb-eval symmetry` with the geometric baseline on the same points, on
#   families  the held-out shape families (superquadrics and stacks, never trained on: the
#             first 40 test frames of DATA/val_data)
#   real      the 31 real development frames of YCB-Video (scripts/real_dev_root.sh)
#   views     held-out realistic views of the 21 objects (the first 40 test frames of
#             REAL_DATA, scripts/render_realistic.sh)
#   random    renders of the 21 objects in the shipped model's random look, an unseen seed
#             (ycb-tools synth --seed 31, 40 frames, CACHE/views_random: all of them)
#   holdout   with `holdout`: the first 40 test frames of CACHE/data_real_holdout, each showing
#             024_bowl, 006_mustard_bottle or 036_wood_block (see the report's per-class rows)
#
#   bash scripts/eval_symnet_shapes.sh RUN_OR_CHECKPOINT NAME [SET ...]   # default: all but holdout
#
# Reports go to CACHE/eval/NAME_SET/ (metrics.json, report.md); one line per set is printed:
# best F1 reflection / rotation of the network and of the baseline (paper convention), and the
# network's in the released code's convention.
# GATE=M: the predictor sees only the points within M metres of the mask's median depth
# (ycb-eval symmetry --depth-gate; default: the export's).
set -euo pipefail
cd "$(dirname "$0")/.."
VENV=${VENV:-.venv}
CACHE=${CACHE:-$HOME/.cache/densefusion-sym}
DATA=${DATA:-$CACHE/shapes}
REAL_DATA=${REAL_DATA:-$CACHE/data_real_all}
export OMP_NUM_THREADS=${THREADS:-1} MKL_NUM_THREADS=${THREADS:-1}
[ $# -ge 2 ] || {
    echo "usage: $0 RUN_OR_CHECKPOINT NAME [families|real|views|random|holdout ...]" >&2
    exit 2
}
CKPT=$1 NAME=$2
shift 2
SETS=("$@")
[ ${#SETS[@]} -gt 0 ] || SETS=(families real views random)
[ ! -d "$CKPT" ] || CKPT=$CKPT/last.pt
mkdir -p "$CACHE/eval"
WEIGHTS=$CACHE/eval/$NAME.pt
"$VENV/bin/symnet" export --checkpoint "$CKPT" --out "$WEIGHTS" --inference-defaults --fp32 > /dev/null

first40() {  # first40 ROOT: ROOT/image_sets/test40.txt, the first 40 test frames
    head -n 40 "$1/image_sets/test.txt" > "$1/image_sets/test40.txt.tmp"
    mv "$1/image_sets/test40.txt.tmp" "$1/image_sets/test40.txt"
    echo "$1/image_sets/test40.txt"
}
for set in "${SETS[@]}"; do
    case "$set" in
        families) ROOT=$DATA/val_data LIST=$(first40 "$ROOT") ;;
        real)
            ROOT=$(bash scripts/real_dev_root.sh "$CACHE/real_dev")
            LIST=$ROOT/image_sets/real.txt
            ;;
        views) ROOT=$REAL_DATA LIST=$(first40 "$ROOT") ;;
        random)
            ROOT=$CACHE/views_random
            [ -f "$ROOT/image_sets/all.txt" ] || {
                "$VENV/bin/ycb-tools" synth --out "$ROOT" --frames 40 --seed 31 --workers 2 > /dev/null
                cat "$ROOT/image_sets/train.txt" "$ROOT/image_sets/test.txt" > "$ROOT/image_sets/all.txt"
            }
            LIST=$ROOT/image_sets/all.txt
            ;;
        holdout) ROOT=$CACHE/data_real_holdout LIST=$(first40 "$ROOT") ;;
        *)
            echo "unknown set $set (families, real, views, random, holdout)" >&2
            exit 2
            ;;
    esac
    OUT=$CACHE/eval/${NAME}_$set
    "$VENV/bin/ycb-eval" symmetry --root "$ROOT" --list "$LIST" --checkpoint "$WEIGHTS" \
        --baseline geometric --out "$OUT" --seed 0 ${GATE:+--depth-gate "$GATE"} > /dev/null
    "$VENV/bin/python" - "$OUT/metrics.json" "$NAME" "$set" << 'EOF'
import json, sys

m = json.load(open(sys.argv[1]))


def f1(s):
    return f"{s['reflection']['best_f1']:.3f} / {s['rotation']['best_f1']:.3f}"


base = m.get("baseline") or {}
rel = (m.get("conventions") or {}).get("released")
print(
    f"{sys.argv[2]} {sys.argv[3]}: {m['objects']} objects, network {f1(m)}, "
    f"baseline {f1(base) if base else '-'}; released convention {f1(rel) if rel else '-'}"
)
EOF
done
