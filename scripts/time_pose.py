"""Per-frame and per-object time of trained pose estimators on real frames, the protocol of
the model card's speed figures: every object of each frame at once (``ms_per_frame``) and
each object alone (``single_object_ms``), with the refiner's iterations, median over the
frames and repeats.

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
from pathlib import Path

import numpy as np
import torch

from densefusion_sym.estimator import PoseEstimator
from ycb_tools.reader import YCBVideo


def median_ms(fn, repeats: int) -> float:
    """Median wall time of ``fn()`` over ``repeats`` calls after one warm-up call, in ms."""
    fn()
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append((time.perf_counter() - t0) * 1e3)
    return float(np.median(times))


def time_estimator(estimator: PoseEstimator, frames: list, repeats: int) -> dict[str, float]:
    """``ms_per_frame`` and ``single_object_ms`` (medians over ``frames``) of ``estimator``."""
    per_frame, single = [], []
    with torch.inference_mode():
        for f in frames:
            per_frame.append(
                median_ms(lambda f=f: estimator.estimate(f.rgb, f.depth, f.label, f.K), repeats)
            )
            for cid in f.class_ids:
                alone = np.where(f.label == cid, f.label, 0).astype(f.label.dtype)
                single.append(
                    median_ms(
                        lambda f=f, a=alone: estimator.estimate(f.rgb, f.depth, a, f.K), repeats
                    )  # fmt: skip
                )
    return {
        "ms_per_frame": float(np.median(per_frame)),
        "single_object_ms": float(np.median(single)),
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
    result = {name: time_estimator(est, frames, args.repeats) for name, est in estimators.items()}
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
