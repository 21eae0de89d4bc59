#!/usr/bin/env bash
# Render ROOT with FRAMES frames of the realistic kind the shipped pose weights and SymmetryNet
# train on: the 21 objects with their real textures, Xtion depth, camera effects, highlights,
# distractors, walls, shadows and imperfect masks (ycb-tools synth, seed 12). Resumes, and adds
# frames to a smaller root (a frame depends only on the seed and its index, and so does its
# split). Extra arguments go to synth (e.g. --meshes DIR --symmetries FILE for other objects).
#
#   bash scripts/render_realistic.sh ~/.cache/densefusion-sym/data_real_all 1500
#
# Environment: YCB_SHARED_DATA (default ../shared/data: the textures and model points), SEED.
set -euo pipefail
cd "$(dirname "$0")/.."
VENV=${VENV:-.venv}
SHARED=${YCB_SHARED_DATA:-$(cd .. && pwd)/shared/data}
ROOT=$1 FRAMES=$2
shift 2
[ "$(cat "$ROOT/image_sets/train.txt" "$ROOT/image_sets/test.txt" 2> /dev/null | wc -l)" = "$FRAMES" ] ||
    "$VENV/bin/ycb-tools" synth --out "$ROOT" --frames "$FRAMES" --seed "${SEED:-12}" --workers 2 \
        --textures "$SHARED/ycbv_textures/models" --points "$SHARED/ycbv_mini/models" \
        --sensor-noise xtion --camera-effects --specular 0.4 --distractors 6 --walls \
        --shadows --mask-noise "$@"
