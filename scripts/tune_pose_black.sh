#!/usr/bin/env bash
# An experiment on the shipped pose weights, not how they were made: both models, joint and
# plain, fine-tuned on renders whose black parts lose their depth as the real sensor's do
# (ycb-tools synth --sensor-noise xtion from this version on: the large marker's black cap),
# to see whether that closes the joint model's gap to plain on the real large marker
# (docs/densefusion_sym.md, "Fine-tuning on renders with black-material holes": it does
# not, and the joint model loses on the real frames, so the weights were not replaced).
#   1. DATA rendered if missing: FRAMES (2000) realistic frames of new scenes (seed 14; the
#      test split is their held-out views);
#   2. both continued from JOINT_INIT / PLAIN_INIT (dfsym train --init; defaults the shipped
#      files), model-coordinate outputs, 500 points, batch 8, lr 9e-5, x0.3 from epoch 1, 2
#      epochs, float32, one thread each, side by side (joint about 20 min an epoch, plain
#      13, on a 2-core AMD EPYC);
#   3. each, and what it started from, evaluated on DATA's held-out views and the real
#      development frames (GT masks, the shipped depth gate 0.15 m; RUNS/eval_<mode>[_init]);
#   4. with EXPORT=1 (default 0), exported over the shipped files.
#
#   bash scripts/tune_pose_black.sh
#
# Every step resumes (the runs continue from last.pt). Environment: CACHE (default
# ~/.cache/densefusion-sym), RUNS (default CACHE/runs/tune_black), DATA (default
# CACHE/data_black), FRAMES, EPOCHS (2), JOINT_INIT, PLAIN_INIT, EXPORT (0), YCB_SHARED_DATA.
set -euo pipefail
if [ $# != 0 ]; then
    echo "usage: bash scripts/tune_pose_black.sh (no arguments; settings by environment:" \
        "CACHE RUNS DATA FRAMES EPOCHS JOINT_INIT PLAIN_INIT EXPORT)" >&2
    exit 2
fi
cd "$(dirname "$0")/.."
VENV=${VENV:-.venv}
CACHE=${CACHE:-$HOME/.cache/densefusion-sym}
RUNS=${RUNS:-$CACHE/runs/tune_black}
DATA=${DATA:-$CACHE/data_black}
FRAMES=${FRAMES:-2000}
EPOCHS=${EPOCHS:-2}
JOINT_INIT=${JOINT_INIT:-densefusion_sym/weights/dfsym_joint_ycb.pt}
PLAIN_INIT=${PLAIN_INIT:-densefusion_sym/weights/dfsym_plain_ycb.pt}
EXPORT=${EXPORT:-0}
export OMP_NUM_THREADS=1 MKL_NUM_THREADS=1

SEED=14 bash scripts/render_realistic.sh "$DATA" "$FRAMES"
mkdir -p "$RUNS"
# the inits are copied first: the export below replaces the shipped files they may be
declare -A INIT=([joint]=$JOINT_INIT [none]=$PLAIN_INIT)
pids=()
for mode in joint none; do
    run=$RUNS/$mode
    if [ -f "$run/last.pt" ]; then
        args=(--resume "$run")
    else
        cp "${INIT[$mode]}" "$RUNS/${mode}_init.pt"
        args=(--data "$DATA" --train-list "$DATA/image_sets/train.txt" --out "$run"
              --sym "$mode" --init "$RUNS/${mode}_init.pt" --output coordinates --seed 0
              --points 500 --lr 9e-5 --batch-size 8 --checkpoint-every 100 --amp none)
    fi
    "$VENV/bin/dfsym" train "${args[@]}" --epochs "$EPOCHS" --decay-start-epoch 1 \
        --refine-start-epoch -1 > "$RUNS/$mode.log" 2>&1 &
    pids+=($!)
done
for pid in "${pids[@]}"; do
    wait "$pid" || { echo "a fine-tuning run failed: see $RUNS/*.log" >&2; exit 1; }
done

REAL=$(bash scripts/real_dev_root.sh "$CACHE/real_dev")
evaluate() {  # evaluate CHECKPOINT OUT: DATA's held-out views and the real frames
    [ "$2/views/metrics.json" -nt "$1" ] ||
        "$VENV/bin/ycb-eval" pose --root "$DATA" --list "$DATA/image_sets/test.txt" \
            --checkpoint "$1" --masks gt --depth-gate 0.15 --out "$2/views"
    [ "$2/real/metrics.json" -nt "$1" ] ||
        "$VENV/bin/ycb-eval" pose --root "$REAL" --list "$REAL/image_sets/real.txt" \
            --checkpoint "$1" --masks gt --depth-gate 0.15 --out "$2/real"
}
for mode in joint none; do
    evaluate "$RUNS/${mode}_init.pt" "$RUNS/eval_${mode}_init"  # the starting point
    evaluate "$RUNS/$mode/last.pt" "$RUNS/eval_$mode"
done

[ "$EXPORT" = 1 ] || exit 0
"$VENV/bin/dfsym" export --checkpoint "$RUNS/joint/last.pt" \
    --out densefusion_sym/weights/dfsym_joint_ycb.pt
"$VENV/bin/dfsym" export --checkpoint "$RUNS/none/last.pt" \
    --out densefusion_sym/weights/dfsym_plain_ycb.pt
