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
    summary = {
        "ALL": {**figures, "add_auc_asymmetric": None, "n": 7},
        "024_bowl": {**figures, "n": 3},
    }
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


def test_compare_per_class_over_the_last_checkpoints(script, tmp_path: Path, monkeypatch, capsys):
    """The last 2 of each mode: joint 3, 5 and none 1, 2 (an older joint 100 left out)."""
    for name, auc in [
        ("joint_e1_real", 100.0),
        ("joint_e8_real", 3.0),
        ("joint_e9_real", 5.0),
        ("none_e8_real", 1.0),
        ("none_e9_real", 2.0),
        ("none_e9_views", 50.0),
    ]:
        _scored(tmp_path, name, auc)  # fmt: skip
    a = script.class_figures(tmp_path, "real", "joint", 2)
    b = script.class_figures(tmp_path, "real", "none", 2)
    assert [f["ALL"]["add_s_auc"] for f in a] == [3.0, 5.0]
    lines = script.compare_classes(a, b, ("joint", "none")).splitlines()
    assert [line.split(" | ")[0] for line in lines[2:]] == ["| 024_bowl", "| ALL"]
    assert lines[3].startswith("| ALL | 7 | 4.0 ± 1.0 | 1.5 ± 0.5 | 2.5 ± 0.5 | 4.0 ± 1.0 |")
    monkeypatch.setattr(
        "sys.argv", ["pose_trend.py", str(tmp_path), "--compare", "joint", "none", "--last", "2"]
    )
    assert script.main() == 0
    assert (tmp_path / "classes_real.md").read_text().splitlines() == lines
    assert "| views | none | 10 |" in (tmp_path / "trend.md").read_text()


def test_compare_with_unequal_checkpoints_is_an_error(script, tmp_path: Path, monkeypatch, capsys):
    _scored(tmp_path, "joint_e1_real", 1.0)
    monkeypatch.setattr("sys.argv", ["pose_trend.py", str(tmp_path), "--compare", "joint", "none"])
    assert script.main() == 1
    assert "joint has 1 scored checkpoints, none 0" in capsys.readouterr().err
