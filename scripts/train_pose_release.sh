#!/usr/bin/env bash
# Reproduce the shipped pose weights (densefusion_sym/weights/dfsym_joint_ycb.pt and
# dfsym_plain_ycb.pt) from scratch: the joint-points model (SymmetryNet trained jointly, each
# point's own symmetry features) and the plain one (no SymmetryNet), side by side, on the same
# realistic renders and budget:
#   1. DATA rendered if missing: 1500 frames of the 21 objects with their real textures, Xtion
#      depth, camera effects, highlights, distractors, walls, shadows and imperfect masks
#      (ycb-tools synth; the test split is the held-out views);
#   2. both trained with model-coordinate outputs (--output coordinates) on a centred cloud,
#      bfloat16 forwards, lr 3e-4, 500 points, batch 8, EPOCHS epochs, lr and w multiplied by
#      0.3 from epoch DECAY on (DenseFusion's decay, which its 1.6 cm margin would trigger only
#      after far longer runs), the refiner trained in the last epoch (the estimator frozen, as
#      DenseFusion does once its margin is reached);
#   3. evaluated on the held-out views and the real development frames (GT masks), then
#      exported as float16.
#
#   bash scripts/train_symnet_release.sh   # first, for the SymmetryNet the joint model starts from
#   bash scripts/train_pose_release.sh     # EPOCHS=28 by default (about 3 h for the joint run)
#
# Every step resumes (the runs continue from last.pt), so run it again after an interruption.
# Environment: RUNS (default ~/.cache/densefusion-sym/runs/release_coords), DATA (default
# ~/.cache/densefusion-sym/data_real_all), EPOCHS, DECAY (default EPOCHS - 6), SYMNET (default the shipped SymmetryNet),
# YCB_SHARED_DATA (the shared data: textures, points and the real frames), EXPORT (0: no export).
set -euo pipefail
cd "$(dirname "$0")/.."
VENV=${VENV:-.venv}
CACHE=${CACHE:-$HOME/.cache/densefusion-sym}
RUNS=${RUNS:-$CACHE/runs/release_coords}
DATA=${DATA:-$CACHE/data_real_all}
EPOCHS=${EPOCHS:-28}
DECAY=${DECAY:-$((EPOCHS - 6))}
SYMNET=${SYMNET:-symmetrynet/weights/symmetrynet_ycb.pt}
SHARED=${YCB_SHARED_DATA:-$(cd .. && pwd)/shared/data}
EXPORT=${EXPORT:-1}
export OMP_NUM_THREADS=1 MKL_NUM_THREADS=1

[ -f "$DATA/image_sets/test.txt" ] ||
    "$VENV/bin/ycb-tools" synth --out "$DATA" --frames 1500 --seed 12 --workers 2 \
        --textures "$SHARED/ycbv_textures/models" --points "$SHARED/ycbv_mini/models" \
        --sensor-noise xtion --camera-effects --specular 0.4 --distractors 6 --walls \
        --shadows --mask-noise

mkdir -p "$RUNS"
pids=()
for mode in none joint; do
    run="$RUNS/$mode"
    if [ -f "$run/last.pt" ]; then
        args=(--resume "$run")
    else
        init=()
        [ "$mode" = none ] || init=(--symnet "$SYMNET" --sym-features points)
        args=(--data "$DATA" --train-list "$DATA/image_sets/train.txt" --out "$run"
              --sym "$mode" "${init[@]}" --output coordinates --centre --seed 0 --points 500
              --lr 3e-4 --batch-size 8 --checkpoint-every 100 --amp bf16)
    fi
    "$VENV/bin/dfsym" train "${args[@]}" --epochs "$EPOCHS" --decay-start-epoch "$DECAY" \
        --refine-start-epoch $((EPOCHS - 1)) > "$RUNS/$mode.log" 2>&1 &
    pids+=($!)
done
for pid in "${pids[@]}"; do
    wait "$pid" || { echo "a release run failed: see $RUNS/*.log" >&2; exit 1; }
done

REAL=$(bash scripts/real_dev_root.sh "$CACHE/real_dev")
for mode in none joint; do
    run="$RUNS/$mode"
    [ "$run/eval_views/metrics.json" -nt "$run/last.pt" ] ||
        "$VENV/bin/ycb-eval" pose --root "$DATA" --list "$DATA/image_sets/test.txt" \
            --checkpoint "$run/last.pt" --masks gt --out "$run/eval_views"
    [ "$run/eval_real/metrics.json" -nt "$run/last.pt" ] ||
        "$VENV/bin/ycb-eval" pose --root "$REAL" --list "$REAL/image_sets/real.txt" \
            --checkpoint "$run/last.pt" --masks gt --out "$run/eval_real"
done

[ "$EXPORT" = 1 ] || exit 0
mkdir -p densefusion_sym/weights
"$VENV/bin/dfsym" export --checkpoint "$RUNS/joint/last.pt" \
    --out densefusion_sym/weights/dfsym_joint_ycb.pt
"$VENV/bin/dfsym" export --checkpoint "$RUNS/none/last.pt" \
    --out densefusion_sym/weights/dfsym_plain_ycb.pt
