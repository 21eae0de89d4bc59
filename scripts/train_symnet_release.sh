#!/usr/bin/env bash
# Reproduce the shipped SymmetryNet weights (symmetrynet/weights/symmetrynet_ycb.pt) from
# scratch: render the data, train, fine-tune, export. Every step resumes: run it again after an
# interruption and it continues where it stopped (synth skips written frames, training
# resumes from RUNS/<run>/last.pt).
#   1. base: 12 epochs on 1500 random-look renders of the 21 objects (RUNS/runs/symnet_all;
#      about 85 minutes on 2 CPU cores with OMP_NUM_THREADS=1);
#   2. that network fine-tuned for 3 epochs at lr 1.5e-4 on those renders, the realistic
#      renders of the 21 objects and the procedural shapes that fit its 3 reflection slots
#      (scripts/train_symnet_shapes.sh finetune, RUNS/runs/symnet_release_ft; about 17 minutes
#      an epoch on 2 cores after about 15 minutes of rendering), exported float16 to
#      RUNS/symnet_release_step2.pt (the weights shipped before step 3, commit 522c6b9);
#   3. from that file, one more epoch on the same data at lr 4.5e-5
#      (RUNS/runs/symnet_release_ft2, about 20 minutes), exported float16 with this
#      version's inference defaults: the shipped weights.
#
#   bash scripts/train_symnet_release.sh            # the shipped model (all 21 objects)
#   bash scripts/train_symnet_release.sh base       # step 1 only (the weights shipped before the
#                                                   # fine-tune, commit 195341a)
#   bash scripts/train_symnet_release.sh holdout    # the held-out-objects model of the card
#
# RUNS (default ~/.cache/densefusion-sym) holds the data and the run folders.
set -euo pipefail
cd "$(dirname "$0")/.."
VENV=${VENV:-.venv}
RUNS=${RUNS:-$HOME/.cache/densefusion-sym}
WHICH=${1:-all}
export OMP_NUM_THREADS=${OMP_NUM_THREADS:-1} MKL_NUM_THREADS=${MKL_NUM_THREADS:-1}

case "$WHICH" in
    all | base)
        DATA=$RUNS/data_all RUN=$RUNS/runs/symnet_all EPOCHS=12
        SYNTH=(--seed 12)
        ;;
    holdout)
        DATA=$RUNS/data_holdout RUN=$RUNS/runs/symnet_holdout EPOCHS=10
        SYNTH=(--seed 13 --holdout-objects 024_bowl 006_mustard_bottle 036_wood_block)
        ;;
    *)
        echo "usage: $0 [all|base|holdout]" >&2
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
    VENV=$VENV CACHE=$RUNS RUNS=$RUNS/runs INIT=$RUN/last.pt FT_RUN=symnet_release_ft \
        FINETUNE_EPOCHS=3 FT_LR_STEP=3 bash scripts/train_symnet_shapes.sh finetune
    STEP2=$RUNS/symnet_release_step2.pt
    [ -f "$STEP2" ] || "$VENV/bin/symnet" export \
        --checkpoint "$RUNS/runs/symnet_release_ft/last.pt" --out "$STEP2" --inference-defaults
    VENV=$VENV CACHE=$RUNS RUNS=$RUNS/runs INIT=$STEP2 FT_RUN=symnet_release_ft2 \
        FINETUNE_EPOCHS=1 FT_LR=4.5e-5 FT_LR_STEP=3 bash scripts/train_symnet_shapes.sh finetune
    "$VENV/bin/symnet" export --checkpoint "$RUNS/runs/symnet_release_ft2/last.pt" \
        --out symmetrynet/weights/symmetrynet_ycb.pt \
        --inference-defaults
fi
