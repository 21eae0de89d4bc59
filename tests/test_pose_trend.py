"""scripts/pose_trend.py: the per-epoch table of scored pose checkpoints."""

from __future__ import annotations

import json
from pathlib import Path

import pytest


@pytest.fixture(scope="module")
def script(load_script):
    return load_script("pose_trend")


def _scored(trend: Path, name: str, auc: float) -> None:
    """A ycb-eval pose metrics.json (class -> figures, with ALL) under trend/name."""
    keys = ("add_s_auc", "add_or_s_auc", "add_s_lt_2cm", "rotation_median_deg",
            "rotation_lt_45deg", "control_add_s_auc", "control_add_or_s_auc")  # fmt: skip
    figures = dict.fromkeys(keys, auc)
    folder = trend / name
    folder.mkdir(parents=True)
    summary = {"ALL": {**figures, "add_auc_asymmetric": None, "n": 7}, "024_bowl": figures}
    (folder / "metrics.json").write_text(json.dumps(summary))


def test_rows_per_split_mode_and_epoch(script, tmp_path: Path, capsys):
    for name, auc in [("none_e10_real", 3.0), ("none_e1_real", 2.0), ("joint_e0_views", 1.0)]:
        _scored(tmp_path, name, auc)
    (tmp_path / "none_e1.pt").write_bytes(b"")  # checkpoints beside them are not rows
    rows = script.rows(tmp_path)
    assert [(r[0], r[1], r[2]) for r in rows] == [("real", "none", 2), ("real", "none", 11),
                                                  ("views", "joint", 1)]  # fmt: skip
    text = script.table(rows)
    lines = text.splitlines()
    assert lines[2].startswith("| real | none | 2 | 7 | 2.0 | 2.0 | 2.0 | - | 2.0 |")
    assert len(lines) == 5


def test_an_empty_folder_is_an_error(script, tmp_path: Path, monkeypatch, capsys):
    monkeypatch.setattr("sys.argv", ["pose_trend.py", str(tmp_path)])
    assert script.main() == 1
    assert "no <mode>_e<epoch>_<split>/metrics.json in" in capsys.readouterr().err
