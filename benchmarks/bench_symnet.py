"""SymmetryNet per-object inference time at N = 1000, batch 1: network forward, aggregation
(DBSCAN over every point's slot outputs) and visibility verification, in milliseconds.

Usage: python benchmarks/bench_symnet.py [--checkpoint RUN/best.pt] [--repeats N] [--json OUT]
Without a checkpoint an untrained network is timed (the work per object is the same; the
aggregation time depends somewhat on how the candidates cluster).
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

import numpy as np
import torch
from common import emit

from symmetrynet.model import SymmetryNet
from symmetrynet.predictor import SymmetryPredictor, aggregate, candidates
from symmetrynet.verify import verify
from ycb_tools.dataset import observe_object
from ycb_tools.reader import YCBVideo

DEFAULT_ROOT = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "ycbv_mini"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--checkpoint", type=Path)
    parser.add_argument(
        "--root", type=Path, default=Path(os.environ.get("YCB_SAMPLE_ROOT", DEFAULT_ROOT))
    )
    parser.add_argument("--repeats", type=int, default=10)
    parser.add_argument("--json", type=Path)
    args = parser.parse_args()

    if args.checkpoint:
        predictor = SymmetryPredictor.from_checkpoint(args.checkpoint)
    else:
        predictor = SymmetryPredictor(SymmetryNet())
    cfg = predictor.config
    frame = YCBVideo(args.root).frame("0000/000001")
    times = {"forward": [], "aggregation": [], "verification": []}
    for i in range(args.repeats + 1):
        obs = observe_object(frame.rgb, frame.depth, frame.K, frame.mask(8), 1000,
                             cfg.crop_size, np.random.default_rng(i))  # fmt: skip
        points = torch.from_numpy(obs.points).float()[None]
        t0 = time.perf_counter()
        with torch.no_grad():
            pred = predictor.model(
                torch.from_numpy(obs.img)[None], points, torch.from_numpy(obs.choose)[None],
                matches=False,
            )  # fmt: skip
        t1 = time.perf_counter()
        found = aggregate(obs.points, candidates(points, pred)[0], cfg.aggregation)
        t2 = time.perf_counter()
        verify(found, obs.points, frame.depth, frame.K, cfg.verification)
        t3 = time.perf_counter()
        if i:  # the first round warms up
            times["forward"].append(t1 - t0)
            times["aggregation"].append(t2 - t1)
            times["verification"].append(t3 - t2)
    result = {
        "benchmark": "symmetrynet_ms_per_object",
        **{f"{k}_ms": 1000 * float(np.median(v)) for k, v in times.items()},
        "points": 1000,
        "torch_threads": torch.get_num_threads(),
        "checkpoint": str(args.checkpoint) if args.checkpoint else None,
    }
    emit(result, args.json)


if __name__ == "__main__":
    main()
