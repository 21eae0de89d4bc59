#!/usr/bin/env bash
# SymmetryNet for objects it has not seen: procedural shapes whose symmetries are known by
# construction, then the shapes and the 21 YCB-Video objects together.
#   1. DATA/train_set: 240 shapes of the training families (ycb-tools shapes, seed 100), rendered
#      into DATA/train_data (3000 frames, random appearance, Xtion depth, camera effects,
#      highlights, distractors, walls, shadows, imperfect masks); DATA/val_set: 60 shapes of
#      the validation families (superquadric, stack: never trained on), rendered into
#      DATA/val_data (300 frames, 90 % test; DATA/val_data/image_sets/test40.txt: the first 40);
#      the realistic renders of the 21 objects (scripts/render_realistic.sh, REAL_DATA);
#   2. stage 1: SymmetryNet from scratch on the shapes, 7 reflection slots (a prism has up
#      to 7 planes), the shipped recipe's flags, STAGE1_EPOCHS epochs (RUNS/symnet_shapes);
#   3. stage 2: from stage 1 (symnet train --init), on the shapes and REAL_DATA at once
#      (--extra-data), lr 5e-4, x0.3 every 3 epochs, STAGE2_EPOCHS epochs (RUNS/symnet_mix),
#      validated on both roots' held-out views.
# Every step resumes: run it again after an interruption.
#
#   bash scripts/train_symnet_shapes.sh          # about 7 min of rendering, then ~10 min an
#                                                # epoch (stage 1), ~16 (stage 2) on 2 CPU cores
#   bash scripts/train_symnet_shapes.sh holdout  # stage 2 on renders without 024_bowl,
#       # 006_mustard_bottle and 036_wood_block (CACHE/data_real_holdout, --seed 13: its test
#       # frames always show one of them), from the same stage 1 (RUNS/symnet_mix_holdout)
#   bash scripts/train_symnet_shapes.sh norgb    # both stages without the colour branch
#       # (--no-rgb: RUNS/symnet_shapes_norgb, RUNS/symnet_mix_norgb)
#   bash scripts/train_symnet_shapes.sh stage3   # after stage 2's first STAGE2_EPOCHS (4
#       # here) epochs: from it, on the shapes, REAL_DATA and the shipped model's random-look
#       # renders of the 21 objects (CACHE/data_all: ycb-tools synth --frames 1500 --seed 12)
#       # at once, lr 1.5e-4, x0.3 every 2 epochs, STAGE3_EPOCHS (3) epochs (RUNS/symnet_mix3)
#   bash scripts/train_symnet_shapes.sh finetune # the 21-object network (3 reflection slots;
#       # INIT, default scripts/symnet_base.sh's: RUNS/symnet_all/last.pt of
#       # scripts/train_symnet_release.sh base, else the weights shipped before the fine-tune)
#       # fine-tuned on its own random-look renders (CACHE/data_all), REAL_DATA and the shapes
#       # that fit its slots (--skip-over-slots) at once, lr FT_LR (1.5e-4), x0.3 every
#       # FT_LR_STEP (1) epochs, FINETUNE_EPOCHS (2) epochs (RUNS/FT_RUN, default symnet_ft;
#       # ~14-17 min an epoch). The shipped network: FINETUNE_EPOCHS=3 FT_LR_STEP=3
#       # (train_symnet_release.sh)
#
# Environment: CACHE (default ~/.cache/densefusion-sym), DATA (CACHE/shapes), REAL_DATA
# (CACHE/data_real_all), RUNS (CACHE/runs), STAGE1_EPOCHS (2), STAGE2_EPOCHS (5), STAGE3_EPOCHS
# (3), THREADS (2).
set -euo pipefail
cd "$(dirname "$0")/.."
WHICH=${1:-all}
VENV=${VENV:-.venv}
CACHE=${CACHE:-$HOME/.cache/densefusion-sym}
DATA=${DATA:-$CACHE/shapes}
REAL_DATA=${REAL_DATA:-$CACHE/data_real_all}
RUNS=${RUNS:-$CACHE/runs}
MODEL=() STAGE1=symnet_shapes STAGE2=symnet_mix
case "$WHICH" in
    all) ;;
    holdout)
        REAL_DATA=$CACHE/data_real_holdout STAGE2=symnet_mix_holdout
        ;;
    norgb)
        MODEL=(--no-rgb) STAGE1=symnet_shapes_norgb STAGE2=symnet_mix_norgb
        ;;
    stage3)
        STAGE2_EPOCHS=${STAGE2_EPOCHS:-4}
        ;;
    finetune) ;;
    *)
        echo "usage: $0 [all|holdout|norgb|stage3|finetune]" >&2
        exit 2
        ;;
esac
STAGE1_EPOCHS=${STAGE1_EPOCHS:-2}
STAGE2_EPOCHS=${STAGE2_EPOCHS:-5}
export OMP_NUM_THREADS=${THREADS:-2} MKL_NUM_THREADS=${THREADS:-2}
LOOK=(--sensor-noise xtion --camera-effects --specular 0.4 --distractors 6 --walls --shadows
    --mask-noise --workers 2)

shapes() {  # shapes SET COUNT SEED [FAMILY ...]
    local set=$1 count=$2 seed=$3
    shift 3
    local families=()
    [ $# = 0 ] || families=(--families "$@")
    [ -f "$DATA/$set/symmetries.json" ] ||
        "$VENV/bin/ycb-tools" shapes --out "$DATA/$set" --count "$count" --seed "$seed" \
            "${families[@]}"
}
render() {  # render SET ROOT FRAMES SEED [SYNTH ARGS]
    local set=$1 root=$2 frames=$3 seed=$4
    shift 4
    [ "$(cat "$root/image_sets/train.txt" "$root/image_sets/test.txt" 2> /dev/null | wc -l)" = "$frames" ] ||
        "$VENV/bin/ycb-tools" synth --out "$root" --frames "$frames" --seed "$seed" \
            --meshes "$DATA/$set/meshes" --symmetries "$DATA/$set/symmetries.json" "${LOOK[@]}" "$@"
}
shapes train_set 240 100
shapes val_set 60 200 superquadric stack
render train_set "$DATA/train_data" 3000 21
render val_set "$DATA/val_data" 300 22 --test-fraction 0.9
head -n 40 "$DATA/val_data/image_sets/test.txt" > "$DATA/val_data/image_sets/test40.txt"
if [ "$WHICH" = holdout ]; then
    SEED=13 bash scripts/render_realistic.sh "$REAL_DATA" 1500 \
        --holdout-objects 024_bowl 006_mustard_bottle 036_wood_block
else
    bash scripts/render_realistic.sh "$REAL_DATA" 1500
fi

if [ "$WHICH" = finetune ]; then
    "$VENV/bin/ycb-tools" synth --out "$CACHE/data_all" --frames 1500 --seed 12 --workers 2
    INIT=${INIT:-$(CACHE=$CACHE RUNS=$RUNS bash scripts/symnet_base.sh)}
    RUN=$RUNS/${FT_RUN:-symnet_ft} ALL=$CACHE/data_all
    if [ -f "$RUN/last.pt" ]; then
        exec "$VENV/bin/symnet" train --resume "$RUN" --epochs "${FINETUNE_EPOCHS:-2}"
    fi
    exec "$VENV/bin/symnet" train --out "$RUN" --epochs "${FINETUNE_EPOCHS:-2}" --init "$INIT" \
        --reflection-slots 3 --roll-deg 45 --skip-over-slots --batch-size 8 --train-points 500 \
        --points 1000 --workers 1 --max-val 150 --checkpoint-every 200 --seed 0 \
        --data "$ALL" --train-list "$ALL/image_sets/train.txt" --val-list "$ALL/image_sets/test.txt" \
        --extra-data "$REAL_DATA" "$REAL_DATA/image_sets/train.txt" "$REAL_DATA/image_sets/test.txt" \
        --extra-data "$DATA/train_data" "$DATA/train_data/image_sets/train.txt" \
        --lr "${FT_LR:-1.5e-4}" --lr-step "${FT_LR_STEP:-1}" --lr-gamma 0.3
fi

FLAGS=(--reflection-slots 7 --batch-size 8 --train-points 500 --points 1000 --workers 1
    --max-val 150 --checkpoint-every 200 --seed 0 "${MODEL[@]}")
train() {  # train RUN EPOCHS [FIRST-RUN ARGS]: resume RUN, or start it
    local run=$1 epochs=$2
    shift 2
    if [ -f "$run/last.pt" ]; then
        "$VENV/bin/symnet" train --resume "$run" --epochs "$epochs"
    else
        "$VENV/bin/symnet" train --out "$run" --epochs "$epochs" "${FLAGS[@]}" "$@"
    fi
}
TRAIN=("$DATA/train_data" "$DATA/train_data/image_sets/train.txt" "$DATA/train_data/image_sets/test.txt")
train "$RUNS/$STAGE1" "$STAGE1_EPOCHS" --data "${TRAIN[0]}" --train-list "${TRAIN[1]}" \
    --val-list "${TRAIN[2]}" --lr 1e-3 --lr-step 5 --lr-gamma 0.3
train "$RUNS/$STAGE2" "$STAGE2_EPOCHS" --init "$RUNS/$STAGE1/last.pt" \
    --data "${TRAIN[0]}" --train-list "${TRAIN[1]}" --val-list "${TRAIN[2]}" \
    --extra-data "$REAL_DATA" "$REAL_DATA/image_sets/train.txt" "$REAL_DATA/image_sets/test.txt" \
    --lr 5e-4 --lr-step 3 --lr-gamma 0.3
[ "$WHICH" = stage3 ] || exit 0
"$VENV/bin/ycb-tools" synth --out "$CACHE/data_all" --frames 1500 --seed 12 --workers 2
train "$RUNS/symnet_mix3" "${STAGE3_EPOCHS:-3}" --init "$RUNS/$STAGE2/last.pt" \
    --data "${TRAIN[0]}" --train-list "${TRAIN[1]}" --val-list "${TRAIN[2]}" \
    --extra-data "$REAL_DATA" "$REAL_DATA/image_sets/train.txt" "$REAL_DATA/image_sets/test.txt" \
    --extra-data "$CACHE/data_all" "$CACHE/data_all/image_sets/train.txt" \
    --lr 1.5e-4 --lr-step 2 --lr-gamma 0.3
