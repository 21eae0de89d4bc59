"""Synthetic frames per second, end to end (render and files), 640x480, 5 objects a frame.

Usage: python benchmarks/bench_synth.py [--frames N] [--workers K] [--classes C] [--objects O]
       [--json OUT]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from common import emit

from ycb_tools import registry
from ycb_tools.synth import SynthConfig, synthesize, ycb_meshes


def run(frames: int = 60, workers: int = 2, classes: int = 21, objects: int = 5) -> dict:
    """Render ``frames`` frames of ``objects`` objects each, drawn from the first ``classes``
    YCB-Video objects, with ``workers`` processes into a temporary folder.

    Returns:
        ``frames_per_second_steady`` (frames/s after the first frame, which includes the worker
        start-up), ``frames_per_second_including_setup`` (frames/s of the whole call),
        ``setup_seconds`` (meshes' stable poses, workers, first frame) and ``total_seconds``.
    """
    meshes = ycb_meshes(registry.CLASS_NAMES[:classes])
    stamps: list[float] = []
    with tempfile.TemporaryDirectory() as tmp:
        cfg = SynthConfig(frames=frames, seed=0, objects_per_frame=(objects, objects))
        start = time.perf_counter()
        synthesize(
            Path(tmp) / "ds",
            cfg,
            meshes,
            workers=workers,
            progress=lambda done, total: stamps.append(time.perf_counter()),
        )
        total = time.perf_counter() - start
    # stamps[0] is the call before any frame; the first frame includes worker start-up
    steady = (len(stamps) - 2) / (stamps[-1] - stamps[1]) if len(stamps) > 2 else float("nan")
    return {
        "benchmark": "synth_frames_per_second",
        "frames": frames,
        "workers": workers,
        "classes": len(meshes),
        "objects_per_frame": objects,
        "size": "640x480",
        "frames_per_second_steady": steady,
        "frames_per_second_including_setup": frames / total,
        "setup_seconds": stamps[1] - start if len(stamps) > 1 else float("nan"),
        "total_seconds": total,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=60)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--classes", type=int, default=21, help="first C YCB-Video objects")
    parser.add_argument("--objects", type=int, default=5, help="objects a frame")
    parser.add_argument("--json", type=Path)
    args = parser.parse_args()
    emit(run(args.frames, args.workers, args.classes, args.objects), args.json)


if __name__ == "__main__":
    main()
