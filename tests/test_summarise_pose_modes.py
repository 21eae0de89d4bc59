"""scripts/summarise_pose_modes.py: the mode table's means and spreads over seeds, SYM as the
mean of the five symmetric classes, and the marking of classes under 10 instances."""

from __future__ import annotations

import json
import statistics
from pathlib import Path

import pytest

from ycb_eval.pose_metrics import PoseRecord, summarize
from ycb_tools import registry


@pytest.fixture(scope="module")
def script(load_script):
    return load_script("summarise_pose_modes")


def _summary(error: float) -> dict:
    """12 instances of the bowl (symmetric) at ``error`` m, 4 of the cracker box at 2x."""
    sym = registry.symmetric_class_list("posecnn").class_ids
    records = [PoseRecord(13, error, error)] * 12 + [PoseRecord(2, 2 * error, 2 * error)] * 4
    return summarize(records, sym)


def _write(root: Path, run: str, split: str, summary: dict) -> None:
    folder = root / run / f"eval_{split}"
    folder.mkdir(parents=True)
    (folder / "metrics.json").write_text(json.dumps(summary))


def test_means_and_spreads_over_seeds(script, tmp_path):
    errors = {("none", 0): 0.02, ("none", 1): 0.04, ("joint", 0): 0.01, ("joint", 1): 0.03}
    for (mode, seed), e in errors.items():
        _write(tmp_path, f"{mode}_s{seed}", "views", _summary(e))
    (tmp_path / "notes").mkdir()  # other folders are ignored
    text, data = script.summarise(tmp_path)
    for mode in ("none", "joint"):
        alls = [_summary(errors[mode, s])["ALL"]["add_s_auc"] for s in (0, 1)]
        bowls = [_summary(errors[mode, s])["024_bowl"]["add_s_auc"] for s in (0, 1)]
        entry = data["views"][mode]
        assert entry["seeds"] == [0, 1] and entry["instances"] == 16
        assert entry["add_s_auc"]["ALL"] == pytest.approx(alls)
        # SYM: the mean over the symmetric classes present (the bowl alone here)
        assert entry["add_s_auc"]["SYM"] == pytest.approx(bowls)
        mean, sd = statistics.fmean(alls), statistics.stdev(alls)
        assert f"| {mode} | 0 1 | 16 | {mean:.1f} ± {sd:.1f} |" in text
    assert "frozen" not in data["views"] and "occluded" not in data
    assert "| 003_cracker_box | 4* |" in text and "| 024_bowl (sym) | 12 |" in text


def test_a_single_seed_has_no_spread(script, tmp_path):
    _write(tmp_path, "frozen_s3", "occluded", _summary(0.02))
    _write(tmp_path, "joint-points_s1", "occluded", _summary(0.01))  # a design after the dash
    text, data = script.summarise(tmp_path)
    value = _summary(0.02)["ALL"]["add_s_auc"]
    assert f"| frozen | 3 | 16 | {value:.1f} |" in text  # no "± 0.0" as if measured
    assert list(data) == ["occluded"] and list(data["occluded"])[:2] == ["frozen", "joint-points"]


def test_the_rotation_table_over_seeds(script, tmp_path):
    sym = registry.symmetric_class_list("posecnn").class_ids
    for seed, rot in ((0, 30.0), (1, 90.0)):
        records = [PoseRecord(2, 0.02, 0.01, "", rot, 0.08, 0.03)] * 10
        records += [PoseRecord(13, 0.02, 0.01, "", 170.0, 0.02, 0.01)] * 2  # symmetric: no rot
        _write(tmp_path, f"joint_s{seed}", "views", summarize(records, sym))
    _write(tmp_path, "none_s0", "views", _summary(0.02))  # no rotation figures: "-"
    text, data = script.summarise(tmp_path)
    entry = data["views"]["joint"]
    assert entry["rotation_median_deg"] == [30.0, 90.0]
    assert entry["rotation_lt_45deg"] == [100.0, 0.0]
    assert "| joint | " in text and "60.0 ± 42.4" in text  # the median's mean ± sd
    # the older summary has its ADD AUC, and "-" for what it did not measure
    none_row = next(line for line in text.splitlines() if line.startswith("| none | ") and
                    line.count("|") == 7)  # fmt: skip
    assert none_row.endswith("| - | - | - | - |") and "| none | - |" not in none_row
