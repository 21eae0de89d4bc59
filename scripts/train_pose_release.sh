#!/usr/bin/env bash
# Reproduce the shipped pose weights (densefusion_sym/weights/dfsym_joint_ycb.pt and
# dfsym_plain_ycb.pt) from scratch: they are the seed-0 joint-points (joint training, each
# point's own symmetry features: the default design) and none runs of
# scripts/compare_pose_modes.sh, continued to EPOCHS, then exported as float16.
#
#   bash scripts/train_symnet_release.sh   # first, for the SymmetryNet the joint model starts from
#   bash scripts/train_pose_release.sh     # EPOCHS=8 by default
#
# Every step resumes (the runs continue from last.pt, up to EPOCHS in all), so run it again
# after an interruption, or with a larger EPOCHS to train on. RUNS, DATA and the other settings
# are those of compare_pose_modes.sh (the same run folders: a comparison at seed 0 and the
# release share their runs).
set -euo pipefail
cd "$(dirname "$0")/.."
VENV=${VENV:-.venv}
CACHE=${CACHE:-$HOME/.cache/densefusion-sym}
export RUNS=${RUNS:-$CACHE/runs/pose_modes}
export EPOCHS=${EPOCHS:-8}

SEEDS=0 MODES="none joint-points" bash scripts/compare_pose_modes.sh
mkdir -p densefusion_sym/weights

"$VENV/bin/dfsym" export --checkpoint "$RUNS/joint-points_s0/last.pt" \
    --out densefusion_sym/weights/dfsym_joint_ycb.pt
"$VENV/bin/dfsym" export --checkpoint "$RUNS/none_s0/last.pt" \
    --out densefusion_sym/weights/dfsym_plain_ycb.pt
