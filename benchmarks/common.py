"""Shared by the benchmark scripts: the machine's name, the sample data root, timing (with a
CUDA synchronisation around every timed call), peak memory, and printing / saving a result."""

from __future__ import annotations

import json
import math
import os
import platform
import resource
import sys
import time
from collections.abc import Callable
from pathlib import Path

PROJECT_ROOT = Path(__file__).resolve().parents[1]
DEFAULT_ROOT = PROJECT_ROOT.parent / "shared" / "data" / "ycbv_mini"
"""The real YCB-Video sample root beside the project (frames 0000/000001, 0000/000002)."""


def default_root() -> Path:
    """``$YCB_SAMPLE_ROOT``, else ``../shared/data/ycbv_mini`` beside the project."""
    return Path(os.environ.get("YCB_SAMPLE_ROOT", DEFAULT_ROOT))


def cpu_model() -> str:
    """The CPU's model name (``/proc/cpuinfo`` on Linux), else what ``platform`` knows."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def machine() -> str:
    return f"{cpu_model()}, {os.cpu_count()} cores"


def synchronize(device: str) -> None:
    """Wait for the queued CUDA work of ``device`` (no-op on the CPU)."""
    if str(device).startswith("cuda"):
        import torch

        torch.cuda.synchronize(device)


def median_ms(
    fn: Callable[[], object], repeats: int, device: str = "cpu", warmup: int = 1
) -> float:
    """Median wall time of ``fn()`` over ``repeats`` calls after ``warmup`` calls, in
    milliseconds; on CUDA the device is synchronised before and after every timed call."""
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(max(1, repeats)):
        synchronize(device)
        t0 = time.perf_counter()
        fn()
        synchronize(device)
        times.append(time.perf_counter() - t0)
    times.sort()
    mid = len(times) // 2
    median = times[mid] if len(times) % 2 else 0.5 * (times[mid - 1] + times[mid])
    return 1000.0 * median


def step_times(
    step: Callable[[object], object],
    batches: dict,
    steps: int,
    device: str,
    warmup: int,
    prefix: str = "train_",
) -> dict[str, float]:
    """``{prefix}batch{b}_step_ms`` (:func:`median_ms` of ``step(batch)``) and
    ``{prefix}batch{b}_samples_per_s`` for each batch size b of ``batches`` (b -> batch)."""
    out = {}
    for b, batch in batches.items():
        ms = median_ms(lambda batch=batch: step(batch), steps, device, warmup)
        out[f"{prefix}batch{b}_step_ms"] = ms
        out[f"{prefix}batch{b}_samples_per_s"] = 1000 * b / ms
    return out


def _maxrss_mib(who: int) -> float:
    # ru_maxrss is in kilobytes on Linux, in bytes on macOS
    scale = 1.0 if sys.platform == "darwin" else 1024.0
    return resource.getrusage(who).ru_maxrss * scale / 2**20


def peak_rss_mib() -> float:
    """Peak resident set size of this process so far (``ru_maxrss``), MiB."""
    return _maxrss_mib(resource.RUSAGE_SELF)


def peak_rss_children_mib() -> float:
    """Peak resident set size of the largest finished child process (workers), MiB; 0 when
    none has finished."""
    return _maxrss_mib(resource.RUSAGE_CHILDREN)


def finite_or_none(value):
    """``value`` with every non-finite float (NaN, inf) inside it replaced by None, so that
    the JSON is strict."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: finite_or_none(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [finite_or_none(v) for v in value]
    return value


def emit(result: dict, json_path: Path | None = None) -> None:
    """Print ``result`` (with the machine added) as JSON, and write it to ``json_path``."""
    result = {**result, "machine": machine()}
    text = json.dumps(finite_or_none(result), indent=2)
    print(text)
    if json_path:
        Path(json_path).write_text(text + "\n")


def fixed_batches(dataset, sizes: tuple[int, ...], seed: int = 0) -> dict:
    """One collated batch of each size in ``sizes``, drawn once under ``torch.manual_seed``
    (items repeat when the dataset is smaller, each with fresh random points), so that the
    timed training steps do not count data loading."""
    import torch

    from ycb_tools.batch import collate

    torch.manual_seed(seed)
    return {b: collate([dataset[i % len(dataset)] for i in range(b)]) for b in sizes}
