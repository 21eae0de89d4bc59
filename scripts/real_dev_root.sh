#!/usr/bin/env bash
# The real development root: one YCB-Video root of links to the 29 real frames of
# ycbv_real_dev and the 2 real frames, 1 synthetic frame, models, cameras and classes of
# ycbv_mini (31 real frames of videos 0000-0002, training videos of YCB-Video: a development
# set, not a test set), built by `ycb-tools merge`. Prints the root (the last and only line of
# stdout); image_sets/real.txt lists the 31 real frames, image_sets/frames.txt every frame.
#
#   root=$(bash scripts/real_dev_root.sh)            # ~/.cache/densefusion-sym/real_dev
#   bash scripts/real_dev_root.sh /tmp/real_dev      # elsewhere
#
# Environment: YCB_SHARED_DATA (the shared data folder, default ../shared/data beside the
# project), VENV. Exits 1 when the shared data are absent. Running it again refreshes the links.
set -euo pipefail
absolute() { case $1 in /*) echo "$1" ;; *) echo "$PWD/$1" ;; esac; }
OUT=$(absolute "${1:-$HOME/.cache/densefusion-sym/real_dev}")
[ -z "${YCB_SHARED_DATA:-}" ] || YCB_SHARED_DATA=$(absolute "$YCB_SHARED_DATA")
cd "$(dirname "$0")/.."
VENV=${VENV:-.venv}
SHARED=${YCB_SHARED_DATA:-../shared/data}
for root in "$SHARED/ycbv_real_dev" "$SHARED/ycbv_mini"; do
    if [ ! -d "$root/data" ]; then
        echo "real_dev_root.sh: no YCB-Video frames at $root (set YCB_SHARED_DATA to the" \
            "folder holding ycbv_real_dev/ and ycbv_mini/)" >&2
        exit 1
    fi
done
"$VENV/bin/ycb-tools" merge "$SHARED/ycbv_real_dev" "$SHARED/ycbv_mini" --out "$OUT" >&2
real=$(grep -c . "$OUT/image_sets/real.txt" || true)
echo "real_dev_root.sh: $real real frames in $OUT/image_sets/real.txt" >&2
echo "$OUT"
