"""The benchmark suite (benchmarks/run.py) end to end at --quick sizes on the CPU: one JSON
with every section, finite positive timings and the peak-memory fields; a failing section is
recorded and makes the command exit non-zero."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import pytest

RUN = Path(__file__).resolve().parents[1] / "benchmarks" / "run.py"

HEADLINES = {
    "synth": [
        "frames_per_second_steady",
        "frames_per_second_including_setup",
        "cli_frames_per_second",
        "cli_frames_per_second_cold_cache",
    ],
    "render": ["render_ms"],
    "dataset": ["samples_per_second", "ms_per_sample"],
    "symnet": ["forward_ms", "aggregation_ms", "verification_ms"],
    "symnet_train": ["train_batch1_step_ms", "train_batch8_step_ms"],
    "pose": [
        f"estimator_{sym}{refined}_{unit}"
        for sym in ("plain", "sym")
        for refined in ("", "_refined")
        for unit in ("ms_per_object", "single_object_ms")
    ],
    "pose_train": [
        f"train_{mode}_batch{b}_step_ms"
        for mode in ("none", "frozen", "joint", "none_asym", "none_sym")
        for b in (1, 8)
    ],
    "eval": ["pose_eval_ms_per_1000_estimates", "symmetry_eval_ms_per_1000_objects"],
}
"""Per section, figures the JSON must hold."""
RENDER_SECTIONS = ("synth", "render")


def _renderer_problem() -> str:
    """Why no OpenGL renderer runs here ("" when one does)."""
    try:
        from ycb_tools import render
    except ImportError as e:
        return str(e)
    try:
        render.Renderer(16, 16).release()
    except render.RendererUnavailable as e:
        return str(e)
    return ""


def _is_timing(key: str) -> bool:
    return any(tag in key for tag in ("_ms", "per_s", "second"))


def _run(args: list[str], out: Path) -> subprocess.CompletedProcess:
    cmd = [sys.executable, str(RUN), "--device", "cpu", "--out", str(out), *args]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=600)


@pytest.mark.slow
def test_quick_suite_writes_every_section(ycb_sample_root: Path, tmp_path: Path):
    sections = list(HEADLINES)
    problem = _renderer_problem()
    if problem:  # the other sections still run; the rendering ones are skipped here
        sections = [s for s in sections if s not in RENDER_SECTIONS]
    out = tmp_path / "quick.json"
    proc = _run(["--quick", "--root", str(ycb_sample_root), "--only", *sections], out)
    assert proc.returncode == 0, proc.stderr[-3000:]
    report = json.loads(out.read_text())

    assert report["device"] == "cpu" and report["quick"] is True
    assert report["device_name"] and report["cpu_cores"] >= 1
    assert report["torch_version"] and report["torch_threads"] >= 1
    assert report["date"][:2] == "20" and report["failed"] == []
    assert list(report["sections"]) == sections
    for name in sections:
        entry = report["sections"][name]
        assert entry["ok"], (name, entry.get("error"), entry.get("traceback"))
        assert math.isfinite(entry["peak_rss_mib"]) and entry["peak_rss_mib"] > 0, name
        assert entry["peak_rss_mib"] >= entry["peak_rss_before_mib"] > 0, name
        assert entry["cuda_max_memory_allocated_mib"] is None, name  # CPU run
        result = entry["result"]
        assert set(HEADLINES[name]) <= set(result), (name, sorted(result))
        timings = {k: v for k, v in result.items() if _is_timing(k)}
        for key, value in timings.items():
            assert isinstance(value, int | float) and math.isfinite(value), (name, key, value)
            assert value > 0, (name, key, value)
        if name == "synth":  # the start-up's steps, parsed from ycb-tools -v synth
            steps = result["start_up"]
            assert {"parent imports (CPU)", "meshes prepared", "worker spawn"} <= set(steps)
            assert all(math.isfinite(v) and v >= 0 for v in steps.values()), steps
    if problem:
        pytest.skip(f"sections {RENDER_SECTIONS} not run: {problem}")


def test_a_failing_section_is_recorded_and_the_rest_run(tmp_path: Path):
    out = tmp_path / "failed.json"
    missing = tmp_path / "no_such_root"
    proc = _run(["--quick", "--root", str(missing), "--only", "dataset", "eval"], out)
    assert proc.returncode == 1
    report = json.loads(out.read_text())
    assert report["failed"] == ["dataset", "eval"]
    for name in ("dataset", "eval"):
        entry = report["sections"][name]
        assert not entry["ok"] and "no_such_root" in entry["error"] + entry["traceback"]
        assert entry["peak_rss_mib"] > 0
