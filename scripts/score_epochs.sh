#!/usr/bin/env bash
# Score every epoch of running pose trainings as it ends: each time a run's log.jsonl gains an
# epoch, its last.pt is copied to TREND/<mode>_e<epoch>.pt and scored with GT masks on the real
# development frames (scripts/real_dev_root.sh) and on the first VIEWS frames of DATA's test
# split; scripts/pose_trend.py then tabulates them. Stops when no `dfsym train` runs (after
# scoring what is there) or when TREND/stop exists.
#
#   bash scripts/score_epochs.sh                  # RUNS=~/.cache/densefusion-sym/runs/release_coords
#   python scripts/pose_trend.py $RUNS/trend      # the table
#
# Environment: RUNS (run folders, one per mode: none, joint), MODES (default "none joint"),
# DATA (default ~/.cache/densefusion-sym/data_real_all), VIEWS (default 60), TREND (default
# RUNS/trend), SCORE (0: only take the snapshots, to score them later with the cores free; a
# later run scores every snapshot not yet scored). One thread, so that it takes little from
# the trainings.
set -euo pipefail
cd "$(dirname "$0")/.."
VENV=${VENV:-.venv}
CACHE=${CACHE:-$HOME/.cache/densefusion-sym}
RUNS=${RUNS:-$CACHE/runs/release_coords}
MODES=${MODES:-none joint}
DATA=${DATA:-$CACHE/data_real_all}
VIEWS=${VIEWS:-60}
TREND=${TREND:-$RUNS/trend}
SCORE=${SCORE:-1}
export OMP_NUM_THREADS=1 MKL_NUM_THREADS=1
REAL=$(bash scripts/real_dev_root.sh "$CACHE/real_dev")
mkdir -p "$TREND"
head -n "$VIEWS" "$DATA/image_sets/test.txt" > "$TREND/views.txt"
score() {  # score CHECKPOINT OUT ROOT LIST
    [ -f "$2/metrics.json" ] ||
        "$VENV/bin/ycb-eval" pose --root "$3" --list "$4" --checkpoint "$1" --masks gt \
            --out "$2" > /dev/null
}
snapshot() {  # copy each run's last.pt as the epoch's checkpoint once its log line is there
    for mode in $MODES; do
        log="$RUNS/$mode/log.jsonl"
        [ -f "$log" ] || continue
        epoch=$(($(wc -l < "$log") - 1))
        ckpt="$TREND/${mode}_e$epoch.pt"
        # the trainer writes the epoch's log line before its last.pt: wait for the latter
        if [ ! -f "$ckpt" ] && [ "$RUNS/$mode/last.pt" -nt "$log" ]; then
            cp "$RUNS/$mode/last.pt" "$ckpt.tmp"
            mv "$ckpt.tmp" "$ckpt"
        fi
    done
}
running() { pgrep -f "dfsym train" > /dev/null && [ ! -f "$TREND/stop" ]; }
snapshots() { while running; do snapshot; sleep 2; done; }
# last.pt is the epoch's end only until the next step checkpoint (--checkpoint-every), which
# can come before a scoring call ends: a loop of its own takes the snapshots every 2 s.
if [ "$SCORE" != 1 ]; then
    snapshots
    exit 0
fi
snapshots &
while true; do
    snapshot
    for ckpt in "$TREND"/*_e*.pt; do
        [ -f "$ckpt" ] || continue
        name=$(basename "$ckpt" .pt)
        score "$ckpt" "$TREND/${name}_real" "$REAL" "$REAL/image_sets/real.txt"
        score "$ckpt" "$TREND/${name}_views" "$DATA" "$TREND/views.txt"
    done
    running || break
    sleep 20
done
wait
