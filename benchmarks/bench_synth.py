"""Synthetic frames per second (render and files, 640x480, 5 objects a frame): the start-up and
the steady rate apart, and ``ycb-tools synth`` end to end (its wall time, as a user sees it),
with a cold and a warm mesh cache.

With ``--textures DIR`` (a YCB-Video models/ folder, ``--points`` its points.xyz folder) the
objects are YCB-Video's textured models drawn with their textures (``--appearance real``).

Usage: python benchmarks/bench_synth.py [--frames N] [--workers K] [--classes C] [--objects O]
       [--textures DIR [--points DIR]] [--json OUT]
"""

from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from common import emit

from ycb_tools import registry
from ycb_tools.synth import SynthConfig, synthesize, ycb_sources
from ycb_tools.textures import textured_sources

_STEP = re.compile(r"([a-zA-Z][a-zA-Z ]*?) (\d+\.\d+) s")


def start_up_steps(log: str) -> dict[str, float]:
    """The start-up steps of ``ycb-tools -v synth``'s log (seconds): the parent's imports and
    mesh preparation, and each worker step's largest time over the workers."""
    steps: dict[str, float] = {}
    for line in log.splitlines():
        if "start-up: imports" in line:
            steps["parent imports (CPU)"] = float(line.split("imports ")[1].split(" s")[0])
        elif "meshes prepared in" in line:
            steps["meshes prepared"] = float(line.split("prepared in ")[1].split(" s")[0])
        elif "start-up of worker" in line:
            for name, value in _STEP.findall(line.split(":", 3)[-1]):
                key = f"worker {name.strip()}"
                steps[key] = max(steps.get(key, 0.0), float(value))
    return steps


def _texture_flags(textures: Path | None, points: Path | None) -> list[str]:
    if textures is None:
        return []
    return ["--textures", str(textures)] + ([] if points is None else ["--points", str(points)])


def _cli(out: Path, frames: int, workers: int, classes: int, objects: int, cache: Path,
         textures: list[str]):  # fmt: skip
    """``ycb-tools -v synth`` as a user runs it: (wall seconds, its log)."""
    argv = [sys.executable, "-m", "ycb_tools.cli", "-v", "synth", "--out", str(out),
            "--frames", str(frames), "--workers", str(workers),
            "--objects", str(objects), str(objects), *textures]  # fmt: skip
    if classes < len(registry.CLASS_NAMES):
        argv += ["--classes", *registry.CLASS_NAMES[:classes]]
    env = {**os.environ, "YCB_TOOLS_CACHE": str(cache)}
    start = time.perf_counter()
    done = subprocess.run(argv, capture_output=True, text=True, env=env)
    seconds = time.perf_counter() - start
    if done.returncode != 0:
        raise RuntimeError(f"ycb-tools synth failed: {done.stderr[-2000:]}")
    return seconds, done.stderr


def run(
    frames: int = 60,
    workers: int = 2,
    classes: int = 21,
    objects: int = 5,
    textures: Path | None = None,
    points: Path | None = None,
) -> dict:
    """Render ``frames`` frames of ``objects`` objects each, drawn from the first ``classes``
    YCB-Video objects, with ``workers`` processes, into temporary folders: the CLI with an
    empty mesh cache, the CLI again (the cache filled), then in this process for the rate.

    Returns:
        ``cli_seconds`` / ``cli_frames_per_second`` (end to end, warm cache: the usual run),
        their ``..._cold_cache`` twins (a machine's first run), ``start_up`` (the warm run's
        steps, seconds), ``frames_per_second_steady`` (after the first frame),
        ``setup_seconds`` (call to first frame, in process) and
        ``frames_per_second_including_setup`` (the whole in-process call).
    """
    stamps: list[float] = []
    with tempfile.TemporaryDirectory() as tmp:
        base, cache = Path(tmp), Path(tmp) / "cache"
        flags = _texture_flags(textures, points)
        cold, _ = _cli(base / "cold", frames, workers, classes, objects, cache, flags)
        warm, log = _cli(base / "warm", frames, workers, classes, objects, cache, flags)
        appearance = "random" if textures is None else "real"
        cfg = SynthConfig(frames=frames, seed=0, objects_per_frame=(objects, objects),
                          appearance=appearance)  # fmt: skip
        sources = ycb_sources(registry.CLASS_NAMES[:classes])
        if textures is not None:
            textured = {t.name: t for t in textured_sources(textures, None, points)}
            sources = [textured.get(m.name, m) for m in sources]
        start = time.perf_counter()
        synthesize(
            base / "ds",
            cfg,
            sources,
            workers=workers,
            progress=lambda done, total: stamps.append(time.perf_counter()),
            cache_dir=cache,
        )
        total = time.perf_counter() - start
    # stamps[0] is the call before any frame; the first frame includes worker start-up
    steady = (len(stamps) - 2) / (stamps[-1] - stamps[1]) if len(stamps) > 2 else float("nan")
    return {
        "benchmark": "synth_frames_per_second",
        "frames": frames,
        "workers": workers,
        "classes": classes,
        "objects_per_frame": objects,
        "size": "640x480",
        "appearance": appearance,
        "cli_seconds": warm,
        "cli_frames_per_second": frames / warm,
        "cli_seconds_cold_cache": cold,
        "cli_frames_per_second_cold_cache": frames / cold,
        "start_up": start_up_steps(log),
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
    parser.add_argument("--textures", type=Path, help="YCB-Video models/ folder with textures")
    parser.add_argument("--points", type=Path, help="folder of NAME/points.xyz")
    parser.add_argument("--json", type=Path)
    args = parser.parse_args()
    result = run(args.frames, args.workers, args.classes, args.objects, args.textures, args.points)
    emit(result, args.json)


if __name__ == "__main__":
    main()
