"""``dfsym demo`` end to end on a tiny budget: data, three trainings, evaluation, report."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from densefusion_sym.cli import main
from densefusion_sym.demo import DemoConfig, run_demo


def test_demo_writes_the_report(tmp_path: Path, render_dataset):
    root = render_dataset(
        tmp_path / "data", ("003_cracker_box", "024_bowl", "061_foam_brick"), 6, 4
    )
    cfg = DemoConfig(
        out=str(tmp_path / "run"), root=str(root), symnet_epochs=1, pose_epochs=1, points=64,
        model_points=100, batch_size=4, max_test_frames=2, overlays=1,
    )  # fmt: skip
    result = run_demo(cfg)
    report = tmp_path / "run" / "report"
    metrics = json.loads((report / "metrics.json").read_text())
    assert set(metrics["pose"]) == {"joint", "none"}
    for summary in metrics["pose"].values():
        assert {"ALL", "MEAN"} <= set(summary)
        assert all(0 <= summary["ALL"][k] <= 100 for k in ("add_s_auc", "add_or_s_auc"))
    n_test = sum(1 for _ in (root / "image_sets" / "test.txt").read_text().split())
    assert metrics["data"]["test_frames"] == min(2, n_test)
    assert set(metrics["symmetry"]) == {
        "SymmetryNet", "SymmetryNet after joint training", "geometric baseline",
    }  # fmt: skip
    for name in ("report.md", "pose_joint/metrics.json", "pose_none/accuracy_add_s.png",
                 "symmetry/pr_reflection.png", "symmetry/symmetry.json"):  # fmt: skip
        assert (report / name).is_file(), name
    assert len(metrics["overlays"]) == 1
    assert Path(metrics["overlays"][0]).read_bytes().startswith(b"\x89PNG")
    md = (report / "report.md").read_text()
    assert "joint: ADD-S AUC" in md and "none: ADD-S AUC" in md and "| ALL |" in md
    assert "geometric baseline" in result["table"]


def test_demo_bad_input(tmp_path: Path, capsys):
    assert main(["demo", "--root", str(tmp_path / "missing"), "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "list file not found" in err[0]
    with pytest.raises(ValueError, match="pose_epochs"):
        DemoConfig(pose_epochs=0)
