"""The benchmark suite: every benchmark on this machine, one JSON file.

Usage (from the repository root):
    .venv/bin/python benchmarks/run.py [--out benchmarks/results/cpu.json] [--device auto]
        [--quick] [--only SECTION ...] [--root YCB_ROOT] [--threads N] [--timeout S]

Sections (``--only`` picks some; see ``SECTIONS``): synth (synthetic frames/s), render (ms per
off-screen render), dataset (training samples/s per DataLoader worker), symnet (SymmetryNet
forward / aggregation / verification ms per object), symnet_train (``symmetrynet.train``
step ms at batch 1 and 8), pose (PoseNet parts, and ``PoseEstimator`` ms per object with and
without symmetry features and refinement), pose_train (``densefusion_sym.train`` step ms at
batch 1 and 8, modes none / frozen / joint), eval (pose and symmetry evaluation ms per 1000).

Each section runs in its own process (forked from a server process that has imported torch
and the benchmark modules), so that its peak RSS is its own and a crash or error of one section
is recorded in the JSON while the others still run. The command exits 1 when any section
failed. The JSON is written atomically (temporary file, then rename).
"""

from __future__ import annotations

import argparse
import datetime
import json
import multiprocessing
import os
import platform
import subprocess
import sys
import tempfile
import time
import traceback
from collections.abc import Callable
from pathlib import Path

from common import (
    PROJECT_ROOT,
    cpu_model,
    default_root,
    finite_or_none,
    peak_rss_mib,
)

FULL_SIZES = {
    "synth": {"frames": 60, "workers": 2, "classes": 21, "objects": 5},
    "render": {"objects": 9, "renders": 20},
    "dataset": {"samples": 200},
    "symnet": {"repeats": 10, "points": 1000},
    "symnet_train": {"steps": 5, "points": 1000, "crop": 160},
    "pose": {"repeats": 10, "points": 1000, "crop": 160},
    "pose_train": {"steps": 3, "points": 1000, "crop": 160},
    "eval": {"estimates": 1000, "symmetry_objects": 200},
}
"""The keyword arguments of each section's function in a normal run (the figures)."""
QUICK_SIZES = {
    "synth": {"frames": 4, "workers": 2, "classes": 2, "objects": 2},
    "render": {"objects": 2, "renders": 2},
    "dataset": {"samples": 10},
    "symnet": {"repeats": 1, "points": 64, "warmup": 0},
    "symnet_train": {"steps": 1, "points": 64, "crop": 64, "warmup": 0},
    "pose": {"repeats": 1, "points": 64, "crop": 64, "warmup": 0},
    "pose_train": {"steps": 1, "points": 64, "crop": 64, "warmup": 0},
    "eval": {"estimates": 50, "symmetry_objects": 5},
}
"""Tiny sizes of ``--quick``: a smoke test of every code path, not figures."""


def _synth(root: Path, device: str, size: dict) -> dict:
    import bench_synth

    return bench_synth.run(**size)


def _render(root: Path, device: str, size: dict) -> dict:
    import bench_render

    return bench_render.run(**size)


def _dataset(root: Path, device: str, size: dict) -> dict:
    import bench_dataset

    return bench_dataset.run(root, **size)


def _symnet(root: Path, device: str, size: dict) -> dict:
    import bench_symnet

    return bench_symnet.run(root, device=device, **size)


def _symnet_train(root: Path, device: str, size: dict) -> dict:
    import bench_symnet

    return bench_symnet.run_train(root, device=device, **size)


def _pose(root: Path, device: str, size: dict) -> dict:
    import bench_pose

    return bench_pose.run_inference(root, device=device, **size)


def _pose_train(root: Path, device: str, size: dict) -> dict:
    import bench_pose

    return bench_pose.run_train(root, device=device, **size)


def _eval(root: Path, device: str, size: dict) -> dict:
    import bench_eval

    return bench_eval.run(root, **size)


SECTIONS: dict[str, Callable[[Path, str, dict], dict]] = {
    "synth": _synth,
    "render": _render,
    "dataset": _dataset,
    "symnet": _symnet,
    "symnet_train": _symnet_train,
    "pose": _pose,
    "pose_train": _pose_train,
    "eval": _eval,
}
"""Section name -> function (sample root, device "cpu" / "cuda", sizes) -> result dict."""


# --------------------------------------------------------------------------------------------
# One section, inside its own process

SECTION_MODULES = {
    "synth": "bench_synth",
    "render": "bench_render",
    "dataset": "bench_dataset",
    "symnet": "bench_symnet",
    "symnet_train": "bench_symnet",
    "pose": "bench_pose",
    "pose_train": "bench_pose",
    "eval": "bench_eval",
}
"""The benchmark module of each section, imported once by the fork server."""


def section_context(sections: list[str]) -> multiprocessing.context.BaseContext:
    """Processes forked from a fresh server process that imported torch and the modules of
    ``sections`` (and did nothing else: no CUDA or OpenGL context exists there), so that a
    section's process starts in milliseconds; spawned processes where forkserver is missing."""
    if "forkserver" not in multiprocessing.get_all_start_methods():
        return multiprocessing.get_context("spawn")
    ctx = multiprocessing.get_context("forkserver")
    modules = sorted({SECTION_MODULES[s] for s in sections})
    ctx.set_forkserver_preload(["torch", "common", *modules])
    warm_up = ctx.Process(target=_nothing)  # starts the server: its imports are not timed
    warm_up.start()
    warm_up.join()
    return ctx


def _nothing() -> None:
    pass


def run_child(section: str, root: Path, device: str, quick: bool, threads: int, out: Path):
    """Run one section in this (fresh) process and write ``{"result", "peak_rss_mib", ...}``
    or ``{"error", "traceback", ...}`` to ``out`` as JSON."""
    import torch

    if threads:
        torch.set_num_threads(threads)
    cuda = device == "cuda"
    record: dict = {"peak_rss_before_mib": peak_rss_mib()}
    try:
        if cuda:
            torch.cuda.reset_peak_memory_stats()
        size = (QUICK_SIZES if quick else FULL_SIZES)[section]
        record["result"] = SECTIONS[section](root, device, size)
    except BaseException as e:  # recorded, so that the suite goes on with the next section
        record["error"] = f"{type(e).__name__}: {e}"
        record["traceback"] = traceback.format_exc()
    record["peak_rss_mib"] = peak_rss_mib()
    record["cuda_max_memory_allocated_mib"] = (
        torch.cuda.max_memory_allocated() / 2**20 if cuda and torch.cuda.is_initialized() else None
    )
    out.write_text(json.dumps(finite_or_none(record)))


def run_section(
    ctx, section: str, root: Path, device: str, quick: bool, threads: int, timeout: float
) -> dict:
    """Run one section in its own process of ``ctx``; its JSON entry: ``ok``,
    ``wall_seconds``, ``peak_rss_before_mib`` (the process at its start), ``peak_rss_mib``,
    ``cuda_max_memory_allocated_mib`` (None on the CPU) and ``result``, or ``error``."""
    with tempfile.TemporaryDirectory(prefix=f"bench_{section}_") as tmp:
        out = Path(tmp) / "section.json"
        proc = ctx.Process(target=run_child, args=(section, root, device, quick, threads, out),
                           name=f"bench-{section}")  # fmt: skip
        t0 = time.perf_counter()
        proc.start()
        proc.join(timeout)
        if proc.is_alive():
            proc.kill()
            proc.join()
        wall = time.perf_counter() - t0
        record = json.loads(out.read_text()) if out.is_file() else {}
    entry: dict = {"ok": "result" in record, "wall_seconds": wall, **record}
    if not record:
        if wall >= timeout:
            entry["error"] = f"timed out after {timeout:.0f} s"
        else:
            entry["error"] = f"the section's process died (exit code {proc.exitcode})"
    return entry


# --------------------------------------------------------------------------------------------
# The suite


def _git_commit() -> str | None:
    try:
        out = subprocess.run(["git", "-C", str(PROJECT_ROOT), "rev-parse", "HEAD"],
                             capture_output=True, text=True, timeout=10)  # fmt: skip
        dirty = subprocess.run(["git", "-C", str(PROJECT_ROOT), "status", "--porcelain"],
                               capture_output=True, text=True, timeout=10)  # fmt: skip
    except (OSError, subprocess.TimeoutExpired):
        return None
    if out.returncode:
        return None
    return out.stdout.strip() + ("+dirty" if dirty.stdout.strip() else "")


def machine_info(device: str, threads: int) -> dict:
    """The machine and software the figures belong to."""
    import torch

    gpu = torch.cuda.get_device_name(0) if device == "cuda" else None
    usable = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    return {
        "device": device,
        "device_name": gpu or cpu_model(),
        "cpu_model": cpu_model(),
        "cpu_cores": os.cpu_count(),
        "cpu_cores_usable": usable,
        "gpu_name": gpu,
        "cuda_version": torch.version.cuda if device == "cuda" else None,
        "torch_version": torch.__version__,
        "torch_threads": threads or torch.get_num_threads(),
        "python_version": platform.python_version(),
        "platform": platform.platform(),
        "git_commit": _git_commit(),
    }


def resolve_device(name: str) -> str:
    """The device of ``--device`` (:func:`symmetrynet.engine.device.resolve_device`); a
    missing CUDA ends the run with its message."""
    from symmetrynet.engine.device import resolve_device as resolve

    try:
        return str(resolve(name))
    except ValueError as e:
        raise SystemExit(f"--device {name}: {e}") from None


def run_suite(
    sections: list[str], root: Path, device: str, quick: bool, threads: int, timeout: float
) -> dict:
    """Run ``sections`` one after the other, each in its own process; the suite's JSON."""
    start = time.perf_counter()
    ctx = section_context(sections)
    report: dict = {
        "suite": "densefusion-sym benchmarks",
        "date": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
        "command": " ".join(sys.argv),
        "quick": quick,
        "sample_root": str(root),
        **machine_info(device, threads),
        "startup_seconds": time.perf_counter() - start,
        "sections": {},
    }
    for i, name in enumerate(sections, 1):
        print(f"[{i}/{len(sections)}] {name} ...", end=" ", file=sys.stderr, flush=True)
        entry = run_section(ctx, name, root, device, quick, threads, timeout)
        report["sections"][name] = entry
        state = "ok" if entry["ok"] else f"FAILED ({entry['error']})"
        print(f"{state}, {entry['wall_seconds']:.1f} s", file=sys.stderr, flush=True)
    report["failed"] = [n for n, e in report["sections"].items() if not e["ok"]]
    report["wall_seconds"] = time.perf_counter() - start
    return report


def write_report(report: dict, path: Path) -> None:
    """Write the report as strict JSON (non-finite numbers as null), atomically."""
    from ycb_tools.files import write_bytes_atomic

    text = json.dumps(finite_or_none(report), indent=2, allow_nan=False) + "\n"
    path.parent.mkdir(parents=True, exist_ok=True)
    write_bytes_atomic(path, text.encode())


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--out", type=Path, help="JSON file (default benchmarks/results/DEVICE.json)"
    )
    parser.add_argument("--device", default="auto", choices=("auto", "cpu", "cuda"))
    parser.add_argument("--quick", action="store_true", help="tiny sizes: a smoke test")
    parser.add_argument("--only", nargs="+", choices=tuple(SECTIONS), metavar="SECTION",
                        help=f"run only these sections, of: {' '.join(SECTIONS)}")  # fmt: skip
    parser.add_argument("--root", type=Path, default=default_root(),
                        help="YCB-Video sample root (default $YCB_SAMPLE_ROOT or "
                        "../shared/data/ycbv_mini)")  # fmt: skip
    parser.add_argument("--threads", type=int, default=0,
                        help="torch threads of each section (0 = torch's default)")  # fmt: skip
    parser.add_argument("--timeout", type=float, default=3600.0,
                        help="seconds one section may take")  # fmt: skip
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    device = resolve_device(args.device)
    out = args.out or PROJECT_ROOT / "benchmarks" / "results" / f"{device}.json"
    sections = [s for s in SECTIONS if not args.only or s in args.only]
    report = run_suite(sections, args.root, device, args.quick, args.threads, args.timeout)
    write_report(report, out)
    failed = report["failed"]
    print(f"{len(sections) - len(failed)}/{len(sections)} sections ok in "
          f"{report['wall_seconds']:.0f} s; wrote {out}", file=sys.stderr)  # fmt: skip
    if failed:
        print(f"failed: {', '.join(failed)}", file=sys.stderr)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
