#!/usr/bin/env bash
# Reproduce the shipped pose weights (densefusion_sym/weights/dfsym_joint_ycb.pt and
# dfsym_plain_ycb.pt) from scratch: the seed-0 joint-points (joint training, each point's own
# symmetry features: the default design) and none (plain DenseFusion) runs, side by side:
#   1. the first epoch exactly as scripts/compare_pose_modes.sh trains it (float32);
#   2. continued in bfloat16 to EPOCHS, the refiner trained in the last epoch (the estimator
#      frozen, as DenseFusion does once its margin is reached);
#   3. evaluated on the held-out views, the heavy-occlusion split and the real frames
#      (compare_pose_modes.sh's splits and table), then exported as float16.
#
#   bash scripts/train_symnet_release.sh   # first, for the SymmetryNet the joint model starts from
#   bash scripts/train_pose_release.sh     # EPOCHS=10 by default
#
# Every step resumes (the runs continue from last.pt), so run it again after an interruption.
# RUNS (default ~/.cache/densefusion-sym/runs/release), DATA and the other settings are those
# of compare_pose_modes.sh.
set -euo pipefail
cd "$(dirname "$0")/.."
VENV=${VENV:-.venv}
CACHE=${CACHE:-$HOME/.cache/densefusion-sym}
export RUNS=${RUNS:-$CACHE/runs/release}
EPOCHS=${EPOCHS:-10}
MODES="none joint-points"

SEEDS=0 MODES=$MODES EPOCHS=1 EVALUATE=0 bash scripts/compare_pose_modes.sh
pids=()
for mode in $MODES; do
    OMP_NUM_THREADS=1 MKL_NUM_THREADS=1 "$VENV/bin/dfsym" train --resume "$RUNS/${mode}_s0" \
        --epochs "$EPOCHS" --refine-start-epoch $((EPOCHS - 1)) --amp bf16 \
        > "$RUNS/${mode}_s0.release.log" 2>&1 &
    pids+=($!)
done
for pid in "${pids[@]}"; do
    wait "$pid" || { echo "a release run failed: see $RUNS/*_s0.release.log" >&2; exit 1; }
done
SEEDS=0 MODES=$MODES EPOCHS=$EPOCHS bash scripts/compare_pose_modes.sh

mkdir -p densefusion_sym/weights
"$VENV/bin/dfsym" export --checkpoint "$RUNS/joint-points_s0/last.pt" \
    --out densefusion_sym/weights/dfsym_joint_ycb.pt
"$VENV/bin/dfsym" export --checkpoint "$RUNS/none_s0/last.pt" \
    --out densefusion_sym/weights/dfsym_plain_ycb.pt
