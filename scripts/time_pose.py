"""Per-frame and per-object time of trained pose estimators on real frames, the protocol of
the model card's speed figures: every object of each frame at once (``ms_per_frame``) and
each object alone (``single_object_ms``), with the refiner's iterations, median over the
frames and repeats. The estimators are timed in turn within each repeat, so that the
machine's slow spells fall on all of them alike and their ratio holds.

Usage:
    python scripts/time_pose.py --root REAL_DEV NAME=CHECKPOINT [NAME=CHECKPOINT ...]
        [--frames 0000/000001 0000/000002] [--repeats 5] [--out timing.json]

A CHECKPOINT of ``shipped:joint`` or ``shipped:plain`` times the package's weights.
Threads: set OMP_NUM_THREADS (the model card's figures use 2).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import torch

from densefusion_sym.estimator import PoseEstimator
from ycb_tools.reader import YCBVideo


def _interleaved_ms(calls: dict[str, Callable[[], object]], repeats: int) -> dict[str, float]:
    """Median wall time in ms of each of ``calls`` over ``repeats`` rounds, after one warm-up
    call each; every round calls each once in turn, so that a slow spell of the machine
    falls on all of them alike."""
    for fn in calls.values():
        fn()
    times: dict[str, list[float]] = {name: [] for name in calls}
    for _ in range(repeats):
        for name, fn in calls.items():
            t0 = time.perf_counter()
            fn()
            times[name].append((time.perf_counter() - t0) * 1e3)
    return {name: float(np.median(t)) for name, t in times.items()}


def time_estimators(
    estimators: dict[str, PoseEstimator], frames: list, repeats: int
) -> dict[str, dict[str, float]]:
    """``ms_per_frame`` (every object of a frame at once) and ``single_object_ms`` (each
    object alone), medians over ``frames`` and their objects, of each of ``estimators``,
    timed interleaved (:func:`_interleaved_ms`)."""
    per_frame: dict[str, list[float]] = {name: [] for name in estimators}
    single: dict[str, list[float]] = {name: [] for name in estimators}
    with torch.inference_mode():
        for f in frames:
            labels = [(per_frame, f.label)] + [
                (single, np.where(f.label == cid, f.label, 0).astype(f.label.dtype))
                for cid in f.class_ids
            ]
            for into, label in labels:
                calls = {
                    name: lambda e=e, f=f, lab=label: e.estimate(f.rgb, f.depth, lab, f.K)
                    for name, e in estimators.items()
                }
                for name, ms in _interleaved_ms(calls, repeats).items():
                    into[name].append(ms)
    return {
        name: {
            "ms_per_frame": float(np.median(per_frame[name])),
            "single_object_ms": float(np.median(single[name])),
        }
        for name in estimators
    }


def load(spec: str) -> PoseEstimator:
    if spec.startswith("shipped:"):
        return PoseEstimator.pretrained(spec.split(":", 1)[1])
    return PoseEstimator.from_checkpoint(spec)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("models", nargs="+", help="NAME=CHECKPOINT (or NAME=shipped:joint)")
    parser.add_argument("--root", required=True, help="YCB-Video root of the frames")
    parser.add_argument("--frames", nargs="+", default=["0000/000001", "0000/000002"])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--out", type=Path, help="also write the figures here (JSON)")
    args = parser.parse_args(argv)
    try:
        specs = dict(m.split("=", 1) for m in args.models)
    except ValueError:
        sys.stderr.write(f"error: models must be NAME=CHECKPOINT, got {args.models}\n")
        return 2
    if args.repeats < 1:
        sys.stderr.write(f"error: --repeats must be >= 1, got {args.repeats}\n")
        return 2
    try:
        dataset = YCBVideo(args.root)
        frames = [dataset.frame(f) for f in args.frames]
        estimators = {name: load(spec) for name, spec in specs.items()}
    except (OSError, ValueError) as e:
        sys.stderr.write(f"error: {e}\n")
        return 1
    result: dict[str, object] = dict(time_estimators(estimators, frames, args.repeats))
    result["threads"] = torch.get_num_threads()
    text = json.dumps(result, indent=1)
    sys.stdout.write(text + "\n")
    if args.out:
        tmp = args.out.with_suffix(".tmp")
        tmp.write_text(text + "\n")
        tmp.replace(args.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
