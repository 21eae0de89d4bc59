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
#   3. both continued, stage by stage (dfsym train --init: the previous stage's networks, fresh
#      optimisers), on more frames of the same kind: for each FRAMES:EPOCHS:DECAY of STAGES
#      (default "4500:7:5 9000:3:1"), DATA's frames and FRAMES - 1500 more (the held-out views
#      of DATA stay held out: a frame's split depends only on the seed and its index), lr 3e-4
#      until epoch DECAY, then 9e-5 (STAGES="" skips this);
#   4. a new refiner for the last stage's estimators (RUNS_LAST/<mode>_refine: dfsym train
#      --init, --refine-start-epoch 0, one epoch on every third training frame, lr 9e-5);
#   5. each stage evaluated on DATA's held-out views and the real development frames (GT
#      masks), the last one exported as float16.
#
#   bash scripts/train_symnet_release.sh base  # optional: the SymmetryNet the joint model starts
#                                              # from (else scripts/symnet_base.sh's copy)
#   bash scripts/train_pose_release.sh     # stage 1 about 3 h (joint), stage 2 about 2 h,
#                                          # stage 3 about 1.7 h, the refiner 0.3 h
#
# Every step resumes (the runs continue from last.pt), so run it again after an interruption.
# Environment: RUNS (default ~/.cache/densefusion-sym/runs/release_coords), DATA (default
# ~/.cache/densefusion-sym/data_real_all), EPOCHS (28), DECAY (default EPOCHS - 6), STAGES
# (above; stage FRAMES renders into ~/.cache/densefusion-sym/data_real_FRAMES and trains into
# ~/.cache/densefusion-sym/runs/release_FRAMES), SYMNET (default the 21-object SymmetryNet of
# scripts/symnet_base.sh, which the shipped joint model started from),
# YCB_SHARED_DATA (the shared data: textures, points and the real frames), EXPORT (0: no export),
# AMP (default bf16 where the CPU has native bfloat16, else none; the shipped weights: bf16).
set -euo pipefail
cd "$(dirname "$0")/.."
VENV=${VENV:-.venv}
CACHE=${CACHE:-$HOME/.cache/densefusion-sym}
RUNS=${RUNS:-$CACHE/runs/release_coords}
DATA=${DATA:-$CACHE/data_real_all}
EPOCHS=${EPOCHS:-28}
DECAY=${DECAY:-$((EPOCHS - 6))}
SYMNET=${SYMNET:-$(CACHE=$CACHE RUNS=$CACHE/runs bash scripts/symnet_base.sh)}
EXPORT=${EXPORT:-1}
# bfloat16 forwards where the CPU computes them natively; elsewhere emulated bfloat16 is about
# 10x slower than float32 (symmetrynet.engine.precision.cpu_has_native_bf16)
AMP=${AMP:-$("$VENV/bin/python" -c 'from symmetrynet.engine.precision import cpu_has_native_bf16
print("bf16" if cpu_has_native_bf16() else "none")')}
STAGES=${STAGES-4500:7:5 9000:3:1}
export OMP_NUM_THREADS=1 MKL_NUM_THREADS=1

render() {  # render ROOT FRAMES: the realistic renders (resumes; adds frames to a smaller root)
    bash scripts/render_realistic.sh "$1" "$2"
}
render "$DATA" 1500

train_pair() {  # train_pair RUNS DATA EPOCHS DECAY REFINE_START [INIT_RUNS [LIST SUFFIX SEED]]:
    # none and joint into RUNS/<mode>SUFFIX, on LIST (default DATA's training list), from
    # INIT_RUNS/<mode>/last.pt when given
    local runs=$1 data=$2 epochs=$3 decay=$4 refine=$5 init_runs=${6:-}
    local list=${7:-$2/image_sets/train.txt} suffix=${8:-} seed=${9:-0} pids=() mode run args init
    mkdir -p "$runs"
    for mode in none joint; do
        run="$runs/$mode$suffix"
        if [ -f "$run/last.pt" ]; then
            args=(--resume "$run")
        else
            init=()
            if [ -n "$init_runs" ]; then
                init=(--init "$init_runs/$mode/last.pt")
            elif [ "$mode" != none ]; then
                init=(--symnet "$SYMNET" --sym-features points)
            fi
            args=(--data "$data" --train-list "$list" --out "$run" --sym "$mode" "${init[@]}"
                  --output coordinates --seed "$seed" --points 500 --lr 3e-4 --batch-size 8
                  --checkpoint-every 100 --amp "$AMP")
        fi
        "$VENV/bin/dfsym" train "${args[@]}" --epochs "$epochs" --decay-start-epoch "$decay" \
            --refine-start-epoch "$refine" > "$runs/$mode$suffix.log" 2>&1 &
        pids+=($!)
    done
    for pid in "${pids[@]}"; do
        wait "$pid" || { echo "a release run failed: see $runs/*.log" >&2; exit 1; }
    done
}

evaluate() {  # evaluate RUNS [SUFFIX]: each model on the held-out views of DATA and the real frames
    local mode run
    for mode in none joint; do
        run="$1/$mode${2:-}"
        [ "$run/eval_views/metrics.json" -nt "$run/last.pt" ] ||
            "$VENV/bin/ycb-eval" pose --root "$DATA" --list "$DATA/image_sets/test.txt" \
                --checkpoint "$run/last.pt" --masks gt --out "$run/eval_views"
        [ "$run/eval_real/metrics.json" -nt "$run/last.pt" ] ||
            "$VENV/bin/ycb-eval" pose --root "$REAL" --list "$REAL/image_sets/real.txt" \
                --checkpoint "$run/last.pt" --masks gt --out "$run/eval_real"
    done
}

REAL=$(bash scripts/real_dev_root.sh "$CACHE/real_dev")
train_pair "$RUNS" "$DATA" "$EPOCHS" "$DECAY" $((EPOCHS - 1))
evaluate "$RUNS"
FINAL=$RUNS
for stage in $STAGES; do
    # DATA's frames and more of the same (frame i depends only on the seed and i, so the
    # held-out views of DATA stay held out), both models continued from the stage before
    IFS=: read -r frames epochs decay <<< "$stage"
    more=$CACHE/data_real_$frames
    if [ ! -e "$more" ]; then  # hard links where it can: the frames are never rewritten
        mkdir -p "$(dirname "$more")"
        cp -al "$DATA" "$more" 2> /dev/null || cp -a "$DATA" "$more"
    fi
    render "$more" "$frames"
    train_pair "$CACHE/runs/release_$frames" "$more" "$epochs" "$decay" -1 "$FINAL"
    FINAL=$CACHE/runs/release_$frames
    evaluate "$FINAL"
done
if [ -n "$STAGES" ]; then
    # a refiner for the last stage's estimators (stage 1's was trained for stage 1's): one epoch
    # on every third training frame of the last stage, lr 9e-5, the estimator frozen
    awk 'NR % 3 == 0' "$more/image_sets/train.txt" > "$FINAL/refine_train.txt"
    train_pair "$FINAL" "$more" 1 0 0 "$FINAL" "$FINAL/refine_train.txt" _refine 1
    evaluate "$FINAL" _refine
    FINAL_SUFFIX=_refine
fi

[ "$EXPORT" = 1 ] || exit 0
mkdir -p densefusion_sym/weights
"$VENV/bin/dfsym" export --checkpoint "$FINAL/joint${FINAL_SUFFIX:-}/last.pt" \
    --out densefusion_sym/weights/dfsym_joint_ycb.pt
"$VENV/bin/dfsym" export --checkpoint "$FINAL/none${FINAL_SUFFIX:-}/last.pt" \
    --out densefusion_sym/weights/dfsym_plain_ycb.pt
