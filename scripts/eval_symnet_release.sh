#!/usr/bin/env bash
# The figures of the SymmetryNet model card (README): the shipped weights (or CHECKPOINT) on
# held-out rendered views of the 21 objects (three point-sampling seeds, the geometric
# baseline on seed 0), the held-out-objects model on its three unseen objects, and the 31
# real development frames of YCB-Video (scripts/real_dev_root.sh, from $YCB_SHARED_DATA, default
# ../shared/data: the script stops at once when they are absent). Run
# scripts/train_symnet_release.sh (and its `holdout` variant) first; reports go to
# RUNS/eval/<name>/ (metrics.json, report.md).
set -euo pipefail
cd "$(dirname "$0")/.."
VENV=${VENV:-.venv}
RUNS=${RUNS:-$HOME/.cache/densefusion-sym}
CHECKPOINT=${CHECKPOINT:-symmetrynet/weights/symmetrynet_ycb.pt}
export OMP_NUM_THREADS=${OMP_NUM_THREADS:-1} MKL_NUM_THREADS=${MKL_NUM_THREADS:-1}
EVAL=("$VENV/bin/ycb-eval" symmetry)
mkdir -p "$RUNS/eval"
REAL=$(bash scripts/real_dev_root.sh "$RUNS/real_dev")  # first: stop before any work without it

DATA=$RUNS/data_all
"${EVAL[@]}" --root "$DATA" --list "$DATA/image_sets/test.txt" --checkpoint "$CHECKPOINT" \
    --baseline geometric --out "$RUNS/eval/views_seed0" --seed 0
for seed in 1 2; do
    "${EVAL[@]}" --root "$DATA" --list "$DATA/image_sets/test.txt" --checkpoint "$CHECKPOINT" \
        --out "$RUNS/eval/views_seed$seed" --seed "$seed"
done

DATA=$RUNS/data_holdout
HOLDOUT=$RUNS/runs/symnet_holdout
if [ -f "$HOLDOUT/last.pt" ]; then  # with the shipped model's inference settings
    "$VENV/bin/symnet" export --checkpoint "$HOLDOUT/last.pt" --out "$HOLDOUT/export.pt" \
        --inference-defaults
    "${EVAL[@]}" --root "$DATA" --list "$DATA/image_sets/test.txt" --checkpoint "$HOLDOUT/export.pt" \
        --baseline geometric --out "$RUNS/eval/holdout_objects" --seed 0
fi

"${EVAL[@]}" --root "$REAL" --list "$REAL/image_sets/real.txt" --checkpoint "$CHECKPOINT" \
    --baseline geometric --out "$RUNS/eval/real"
