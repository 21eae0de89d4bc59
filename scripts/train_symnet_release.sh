#!/usr/bin/env bash
# Reproduce the shipped SymmetryNet weights (symmetrynet/weights/symmetrynet_ycb.pt) from
# scratch: render the data, train, export. Every step resumes: run it again after an
# interruption and it continues where it stopped (synth skips written frames, training
# resumes from RUNS/<run>/last.pt).
#
#   bash scripts/train_symnet_release.sh            # the shipped model (all 21 objects)
#   bash scripts/train_symnet_release.sh holdout    # the held-out-objects model of the card
#
# RUNS (default ~/.cache/densefusion-sym) holds the data and the run folders. About 85
# minutes per model on 2 CPU cores with OMP_NUM_THREADS=1 (two models can train side by side).
set -euo pipefail
cd "$(dirname "$0")/.."
VENV=${VENV:-.venv}
RUNS=${RUNS:-$HOME/.cache/densefusion-sym}
WHICH=${1:-all}
export OMP_NUM_THREADS=${OMP_NUM_THREADS:-1} MKL_NUM_THREADS=${MKL_NUM_THREADS:-1}

case "$WHICH" in
    all)
        DATA=$RUNS/data_all RUN=$RUNS/runs/symnet_all EPOCHS=12
        SYNTH=(--seed 12)
        ;;
    holdout)
        DATA=$RUNS/data_holdout RUN=$RUNS/runs/symnet_holdout EPOCHS=10
        SYNTH=(--seed 13 --holdout-objects 024_bowl 006_mustard_bottle 036_wood_block)
        ;;
    *)
        echo "usage: $0 [all|holdout]" >&2
        exit 2
        ;;
esac

"$VENV/bin/ycb-tools" synth --out "$DATA" --frames 1500 --workers 2 "${SYNTH[@]}"

if [ -f "$RUN/last.pt" ]; then
    "$VENV/bin/symnet" train --resume "$RUN" --epochs "$EPOCHS"
else
    "$VENV/bin/symnet" train --data "$DATA" --train-list "$DATA/image_sets/train.txt" \
        --val-list "$DATA/image_sets/test.txt" --out "$RUN" --epochs "$EPOCHS" \
        --batch-size 8 --lr 1e-3 --lr-step 5 --lr-gamma 0.3 --train-points 500 --points 1000 \
        --workers 1 --max-val 150 --checkpoint-every 200 --seed 0
fi

if [ "$WHICH" = all ]; then
    "$VENV/bin/symnet" export --checkpoint "$RUN/last.pt" \
        --out symmetrynet/weights/symmetrynet_ycb.pt \
        --inference-defaults --fp32
fi
