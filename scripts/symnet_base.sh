#!/usr/bin/env bash
# The 21-object SymmetryNet: the network of scripts/train_symnet_release.sh's first step (12
# epochs on 1500 random-look renders), which the shipped SymmetryNet is fine-tuned from and the
# shipped joint pose model started from. Prints its path (the last and only line of stdout):
# RUNS/symnet_all/last.pt when that run exists, else the weights the package shipped until the
# fine-tuned network replaced them (git commit 195341a), written once to CACHE/symnet_ycb21.pt.
#
#   init=$(bash scripts/symnet_base.sh)
#
# Environment: CACHE (default ~/.cache/densefusion-sym), RUNS (default CACHE/runs). Exits 1
# when neither the run nor the project's git history is there.
set -euo pipefail
cd "$(dirname "$0")/.."
CACHE=${CACHE:-$HOME/.cache/densefusion-sym}
RUNS=${RUNS:-$CACHE/runs}
COMMIT=195341a
if [ -f "$RUNS/symnet_all/last.pt" ]; then
    echo "$RUNS/symnet_all/last.pt"
    exit 0
fi
OUT=$CACHE/symnet_ycb21.pt
if [ ! -f "$OUT" ]; then
    if ! git cat-file -e "$COMMIT:symmetrynet/weights/symmetrynet_ycb.pt" 2> /dev/null; then
        echo "symnet_base.sh: no $RUNS/symnet_all/last.pt and no git history holding commit" \
            "$COMMIT (run scripts/train_symnet_release.sh base, or work in a git clone)" >&2
        exit 1
    fi
    mkdir -p "$CACHE"
    git show "$COMMIT:symmetrynet/weights/symmetrynet_ycb.pt" > "$OUT.tmp"
    mv "$OUT.tmp" "$OUT"
fi
echo "$OUT"
