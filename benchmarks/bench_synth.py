"""Synthetic frames per second, end to end (render and files), 640x480, 5 objects a frame.

Usage: python benchmarks/bench_synth.py [--frames N] [--workers K] [--json OUT]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from common import emit

from ycb_tools.synth import SynthConfig, synthesize, ycb_meshes


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=60)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--json", type=Path)
    args = parser.parse_args()

    meshes = ycb_meshes()
    stamps: list[float] = []
    with tempfile.TemporaryDirectory() as tmp:
        cfg = SynthConfig(frames=args.frames, seed=0, objects_per_frame=(5, 5))
        start = time.perf_counter()
        synthesize(
            Path(tmp) / "ds",
            cfg,
            meshes,
            workers=args.workers,
            progress=lambda done, total: stamps.append(time.perf_counter()),
        )
        total = time.perf_counter() - start
    # stamps[0] is the call before any frame; the first frame includes worker start-up
    steady = (len(stamps) - 2) / (stamps[-1] - stamps[1]) if len(stamps) > 2 else float("nan")
    result = {
        "benchmark": "synth_frames_per_second",
        "frames": args.frames,
        "workers": args.workers,
        "objects_per_frame": 5,
        "size": "640x480",
        "frames_per_second_steady": steady,
        "frames_per_second_including_setup": args.frames / total,
        "setup_seconds": stamps[1] - start if len(stamps) > 1 else float("nan"),
        "total_seconds": total,
    }
    emit(result, args.json)


if __name__ == "__main__":
    main()
