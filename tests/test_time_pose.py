"""scripts/time_pose.py: per-frame and per-object time of pose estimators on real frames."""

from __future__ import annotations

import json
from pathlib import Path

import pytest


@pytest.fixture(scope="module")
def script(load_script):
    return load_script("time_pose")


def test_times_the_shipped_plain_model_on_a_real_frame(script, ycb_sample_root: Path, tmp_path):
    out = tmp_path / "timing.json"
    argv = ["plain=shipped:plain", "--root", str(ycb_sample_root), "--frames", "0000/000001",
            "--repeats", "1", "--out", str(out)]  # fmt: skip
    assert script.main(argv) == 0
    result = json.loads(out.read_text())
    plain = result["plain"]
    # three objects at once take longer than the median object alone, and both take time
    assert 0 < plain["single_object_ms"] < plain["ms_per_frame"] < 60_000
    assert result["threads"] >= 1
    assert not list(tmp_path.glob("*.tmp"))


def test_bad_arguments_exit_non_zero_naming_them(script, tmp_path: Path, capsys):
    assert script.main(["no-equals-sign", "--root", str(tmp_path)]) == 2
    assert "NAME=CHECKPOINT" in capsys.readouterr().err
    missing = tmp_path / "missing.pt"
    assert script.main([f"a={missing}", "--root", str(tmp_path), "--frames", "x/1"]) == 1
    assert "error:" in capsys.readouterr().err
    assert script.main(["a=shipped:plain", "--root", str(tmp_path), "--repeats", "0"]) == 2
    assert "--repeats" in capsys.readouterr().err
