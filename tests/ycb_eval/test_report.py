"""ycb_eval.report: metrics.json / report.md / accuracy plots, symmetry.json / PR plots."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from ycb_eval.pose_metrics import PoseRecord, format_rotation_table, format_table, summarize
from ycb_eval.report import write_pose_report, write_symmetry_report
from ycb_eval.symmetry_eval import symmetry_summary
from ycb_eval.symmetry_metrics import MatchRecords

PNG = b"\x89PNG\r\n\x1a\n"


def _png_size(path: Path) -> tuple[int, int]:
    data = path.read_bytes()
    assert data[:8] == PNG and data[12:16] == b"IHDR"
    return int.from_bytes(data[16:20], "big"), int.from_bytes(data[20:24], "big")


def _records() -> list[PoseRecord]:
    rng = np.random.default_rng(0)
    out = []
    for cid in (1, 13, 21):
        for _ in range(6):
            d = rng.uniform(0.0, 0.06)
            out.append(PoseRecord(cid, d * 1.5, d))
    out.append(PoseRecord(13, np.inf, np.inf))  # missed
    return out


def test_pose_report_files(tmp_path: Path):
    import matplotlib

    backend = matplotlib.get_backend()
    records = _records()
    symmetric = (13, 16, 19, 20, 21)
    summary = summarize(records, symmetric)
    out = tmp_path / "a" / "b"
    written = write_pose_report(out, summary, records, symmetric)
    assert (
        sorted(p.name for p in out.iterdir())
        == sorted(written)
        == [
            "accuracy_add_or_s.png",
            "accuracy_add_s.png",
            "metrics.json",
            "records.json",
            "report.md",
        ]
    )  # no temporary files left
    assert json.loads((out / "metrics.json").read_text()) == summary
    instances = json.loads((out / "records.json").read_text())["instances"]
    assert len(instances) == len(records) == 19
    first, missed = instances[0], instances[-1]
    assert first == {"frame": "", "class_id": 1, "name": "002_master_chef_can",
                     "add": records[0].add, "add_s": records[0].add_s, "rotation_deg": None,
                     "control_add": None, "control_add_s": None}  # not measured here  # fmt: skip
    assert missed["class_id"] == 13 and missed["add"] is None and missed["add_s"] is None
    md = (out / "report.md").read_text()
    assert md.startswith("# YCB-Video pose evaluation\n") and format_table(summary) in md
    assert format_rotation_table(summary) in md
    assert "024_bowl" in md and "061_foam_brick" in md
    for name in ("accuracy_add_s.png", "accuracy_add_or_s.png"):
        w, h = _png_size(out / name)
        assert w >= 400 and h >= 300
    assert matplotlib.get_backend() == backend  # the process's backend is left alone


def test_pose_report_refuses_empty_records_and_a_file_as_folder(tmp_path: Path):
    records = _records()
    summary = summarize(records, ())
    with pytest.raises(ValueError, match="empty"):
        write_pose_report(tmp_path, summary, [], ())
    blocker = tmp_path / "file"
    blocker.write_text("x")
    with pytest.raises(OSError, match="cannot create"):
        write_pose_report(blocker / "out", summary, records, ())


def test_symmetry_report_with_and_without_baseline(tmp_path: Path):
    rec = MatchRecords([0.9, 0.8, 0.3], [True, False, True], num_gt=3)
    summary = {
        **symmetry_summary({"reflection": rec, "rotation": MatchRecords.empty()}),
        "skipped": 2,
    }
    base = symmetry_summary({"reflection": MatchRecords([0.5], [True], 3)})
    written = write_symmetry_report(tmp_path / "s", summary, base)
    assert sorted(written) == sorted(p.name for p in (tmp_path / "s").iterdir())
    assert {"metrics.json", "symmetry.json", "report.md"} <= set(written)
    data = json.loads((tmp_path / "s" / "symmetry.json").read_text())
    assert json.loads((tmp_path / "s" / "metrics.json").read_text()) == data
    md = (tmp_path / "s" / "report.md").read_text()
    assert "| predictor | reflection | 55.6 | 66.7 |" in md and "Convention" not in md
    assert "## Headline (paper normaliser and matching)\n" in md
    assert data["skipped"] == 2 and data["baseline"]["reflection"]["num_predictions"] == 1
    assert data["reflection"]["ap"] == pytest.approx(summary["reflection"]["ap"])
    assert data["reflection"]["recall"] == pytest.approx(2 / 3)
    for name in ("pr_reflection.png", "pr_rotation.png"):
        _png_size(tmp_path / "s" / name)

    write_symmetry_report(tmp_path / "t", summary)
    assert "baseline" not in json.loads((tmp_path / "t" / "symmetry.json").read_text())
    with pytest.raises(ValueError, match="rotation"):
        write_symmetry_report(tmp_path / "u", {"reflection": summary["reflection"]})
