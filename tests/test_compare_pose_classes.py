"""scripts/compare_pose_classes.py: per-class differences of two pose estimators, exact and
averaged over eroded / dilated masks and sampling seeds."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from ycb_eval.pose_metrics import auc


@pytest.fixture(scope="module")
def script(load_script):
    return load_script("compare_pose_classes")


def test_compares_the_shipped_models_on_a_real_frame(script, ycb_sample_root: Path, tmp_path):
    listing = tmp_path / "one.txt"
    listing.write_text("data/0000/000001\n")
    out = tmp_path / "cmp"
    argv = ["joint=shipped:joint", "plain=shipped:plain", "--root", str(ycb_sample_root),
            "--list", str(listing), "--out", str(out), "--adjust", "0", "2", "--seeds", "0",
            "--resamples", "50"]  # fmt: skip
    assert script.main(argv) == 0
    result = json.loads((out / "gap.json").read_text())
    assert "| ALL |" in (out / "gap.md").read_text()
    # the exact run's ADD(-S) gap is the AUC difference of the two reports' records
    runs = {n: script.read_instances(script.run_folder(out, n, 0, 0)) for n in ("joint", "plain")}
    assert set(runs["joint"]) == set(runs["plain"]) and len(runs["joint"]) >= 2
    symmetric = script.registry.symmetric_class_list("posecnn").class_ids
    keys = sorted(runs["joint"])

    def add_or_s(name):
        return np.array([runs[name][k][1 if k[1] in symmetric else 0] for k in keys])

    exact = result["ALL"]["add_or_s"]["exact"]
    assert exact["gap"] == pytest.approx(auc(add_or_s("joint")) - auc(add_or_s("plain")))
    averaged = result["ALL"]["add_or_s"]["averaged"]
    assert len(averaged["runs"]) == 2 and averaged["runs"][0] == pytest.approx(exact["gap"])
    assert averaged["gap"] == pytest.approx(np.mean(averaged["runs"]))
    assert result["ALL"]["instances"]["n"] == len(keys)
    # the dilated masks give other estimates than the exact ones
    dilated = script.read_instances(script.run_folder(out, "joint", 2, 0))
    assert any(dilated[k] != runs["joint"][k] for k in keys)
    # a second call reuses the runs' reports
    stamp = (script.run_folder(out, "joint", 0, 0) / "metrics.json").stat().st_mtime_ns
    assert script.main(argv) == 0
    assert (script.run_folder(out, "joint", 0, 0) / "metrics.json").stat().st_mtime_ns == stamp
    assert not list(out.glob("*.tmp"))


def test_bad_arguments_exit_non_zero_naming_them(script, tmp_path: Path, capsys):
    common = ["--root", str(tmp_path), "--list", str(tmp_path / "l.txt"), "--out", str(tmp_path)]
    assert script.main(["a", "b=shipped:plain", *common]) == 2
    assert "NAME=CHECKPOINT" in capsys.readouterr().err
    assert script.main(["a=shipped:joint", "a=shipped:plain", *common]) == 2
    assert "two models" in capsys.readouterr().err
    assert script.main(["a=shipped:joint", "b=shipped:plain", *common, "--adjust", "1"]) == 2
    assert "--adjust must include 0" in capsys.readouterr().err
    missing = tmp_path / "missing.pt"
    assert (
        script.main([f"a={missing}", "b=shipped:plain", *common, "--out", str(tmp_path / "o")]) == 1
    )
    assert "error:" in capsys.readouterr().err
