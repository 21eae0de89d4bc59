"""densefusion_sym.demo: one tiny run_demo (data, trainings, report), summary_table, DemoConfig."""

from __future__ import annotations

import json
from pathlib import Path
from types import SimpleNamespace

import cv2
import pytest

from densefusion_sym.demo import DemoConfig, run_demo, summary_table
from densefusion_sym.estimator import PRETRAINED
from ycb_eval.pose_metrics import FEW_NOTE

SYMMETRY_ROWS = ("SymmetryNet", "SymmetryNet after joint training", "geometric baseline")


@pytest.fixture(scope="module")
def demo(tmp_path_factory, render_dataset):
    """One demo run on a rendered root of three objects (6 frames), one epoch each, in an
    installation that ships no pose weights."""
    base = tmp_path_factory.mktemp("demo")
    with pytest.MonkeyPatch.context() as patch:
        for variant in PRETRAINED:
            patch.setitem(PRETRAINED, variant, base / "not_shipped.pt")
        return _run_demo(base, render_dataset)


def _run_demo(base: Path, render_dataset) -> SimpleNamespace:
    root = render_dataset(base / "data", ("003_cracker_box", "024_bowl", "061_foam_brick"), 6, 4)
    cfg = DemoConfig(
        out=str(base / "run"), root=str(root), symnet_epochs=1, pose_epochs=1, points=64,
        model_points=100, batch_size=4, max_test_frames=2, overlays=1,
    )  # fmt: skip
    result = run_demo(cfg)
    report = base / "run" / "report"
    metrics = json.loads((report / "metrics.json").read_text())
    return SimpleNamespace(root=root, cfg=cfg, result=result, report=report, metrics=metrics)


def test_pose_metrics_of_both_models(demo):
    pose = demo.metrics["pose"]
    assert set(pose) == {"joint", "none"} and demo.metrics["shipped"] == {}
    for summary in pose.values():
        assert {"ALL", "MEAN"} <= set(summary)
        assert all(0 <= summary["ALL"][k] <= 100 for k in ("add_s_auc", "add_or_s_auc"))
    assert pose["joint"]["ALL"]["n"] == pose["none"]["ALL"]["n"] > 0


def test_test_frames_are_capped_by_max_test_frames(demo):
    n_test = sum(1 for _ in (demo.root / "image_sets" / "test.txt").read_text().split())
    assert demo.metrics["data"]["test_frames"] == min(2, n_test)
    assert demo.metrics["data"]["root"] == str(demo.root)


def test_symmetry_rows_of_the_three_predictors(demo):
    symmetry = demo.metrics["symmetry"]
    assert set(symmetry) == set(SYMMETRY_ROWS)
    for entry in symmetry.values():
        assert set(entry) == {"reflection", "rotation"}
        for kind in entry.values():
            assert set(kind) == {"ap", "best_f1", "precision", "recall"}
            assert 0.0 <= kind["ap"] <= 1.0


def test_report_folder_files(demo):
    for name in ("report.md", "pose_joint/metrics.json", "pose_none/accuracy_add_s.png",
                 "symmetry/pr_reflection.png", "symmetry/symmetry.json"):  # fmt: skip
        assert (demo.report / name).is_file(), name
    joint = json.loads((demo.report / "pose_joint" / "metrics.json").read_text())
    assert joint == demo.metrics["pose"]["joint"]


def test_one_overlay_of_the_first_test_frame(demo):
    overlays = demo.metrics["overlays"]
    assert len(overlays) == 1
    assert Path(overlays[0]).read_bytes().startswith(b"\x89PNG")
    first = (demo.root / "image_sets" / "test.txt").read_text().split()[0]
    from ycb_tools.reader import YCBVideo

    frame = YCBVideo(demo.root).frame(first)
    assert Path(overlays[0]).name == frame.name.replace("/", "_") + ".png"
    assert cv2.imread(overlays[0]).shape == frame.rgb.shape


def test_report_md_holds_both_tables(demo):
    md = (demo.report / "report.md").read_text()
    assert md.startswith("# densefusion-sym demo\n")
    assert "joint: ADD-S AUC" in md and "none: ADD-S AUC" in md and "| ALL |" in md
    assert demo.result["table"] in md


def test_result_is_metrics_json_plus_the_table(demo):
    assert "geometric baseline" in demo.result["table"]
    assert {k: v for k, v in demo.result.items() if k != "table"} == demo.metrics
    assert demo.metrics["config"]["pose_epochs"] == 1
    assert demo.metrics["timings_s"]["total_s"] > 0


def test_summary_table_known_answer():
    entry = {"add_s_auc": 90.0, "add_or_s_auc": 80.0, "add_s_lt_2cm": 70.0, "n": 2}
    pose = {"a": {"024_bowl": entry, "ALL": entry, "MEAN": entry}}
    sym = {"reflection": {"ap": 0.5, "best_f1": 0.25}, "rotation": {"ap": 1.0, "best_f1": 0.0}}
    table = summary_table(pose, {"p": sym})
    lines = table.splitlines()
    assert lines[0] == "| object | a: ADD-S AUC | a: ADD(-S) AUC | a: <2cm | n |"
    assert lines[2] == "| 024_bowl | (90.0) | (80.0) | (70.0) | 2 |"  # 2 instances: marked
    assert lines[3] == "| ALL | (90.0) | (80.0) | (70.0) | 2 |" and lines[4].startswith("| MEAN |")
    assert FEW_NOTE in lines
    assert "| p | 50.0 | 25.0 | 100.0 | 0.0 |" in lines


def test_summary_table_has_each_models_rotation_and_control():
    plain = {"add_s_auc": 90.0, "add_or_s_auc": 80.0, "add_s_lt_2cm": 70.0, "n": 20}
    full = {**plain, "add_auc_asymmetric": 60.0, "rotation_median_deg": 123.4,
            "rotation_lt_45deg": 5.0, "control_add_s_auc": 85.0,
            "control_add_or_s_auc": 40.0}  # fmt: skip
    pose = {"a": {"ALL": full, "MEAN": full}, "b": {"ALL": plain, "MEAN": plain}}
    empty = {"reflection": {"ap": 0.0, "best_f1": 0.0}, "rotation": {"ap": 0.0, "best_f1": 0.0}}
    lines = summary_table(pose, {"p": empty}).splitlines()
    assert "| a | 60.0 | 123 | 5.0 | 85.0 | 40.0 |" in lines
    assert "| b | - | - | - | - | - |" in lines  # a summary without these figures


def test_summary_table_marks_a_class_one_model_lacks():
    entry = {"add_s_auc": 1.0, "add_or_s_auc": 2.0, "add_s_lt_2cm": 3.0, "n": 1}
    pose = {"a": {"x": entry, "ALL": entry, "MEAN": entry}, "b": {"ALL": entry, "MEAN": entry}}
    empty = {"reflection": {"ap": 0.0, "best_f1": 0.0}, "rotation": {"ap": 0.0, "best_f1": 0.0}}
    assert "| x | (1.0) | (2.0) | (3.0) | - | - | - | 1 |" in summary_table(pose, {"p": empty})


def test_demo_config_validation():
    with pytest.raises(ValueError, match="pose_epochs"):
        DemoConfig(pose_epochs=0)
    with pytest.raises(ValueError, match="overlays must be >= 0, got -1"):
        DemoConfig(overlays=-1)
    with pytest.raises(ValueError, match="pose_lr must be > 0"):
        DemoConfig(pose_lr=0.0)


def test_quick_config_and_its_overrides():
    q = DemoConfig.quick(seed=3)
    assert (q.frames, q.symnet_epochs, q.pose_epochs, q.points, q.max_test_frames) == (
        24, 1, 1, 128, 6,
    )  # fmt: skip
    assert q.seed == 3 and DemoConfig.quick(points=64).points == 64


def test_a_root_without_list_files_is_refused_before_any_work(tmp_path):
    cfg = DemoConfig(out=str(tmp_path / "run"), root=str(tmp_path / "missing"))
    with pytest.raises(ValueError, match="list file not found"):
        run_demo(cfg)
    assert not (tmp_path / "run").exists()


def test_shipped_weights_are_evaluated_beside_the_runs(tmp_path, render_dataset, trained_run):
    """With shipped weights (here the trained run's last.pt as both), their columns come
    first, on the same test instances, and the overlays are the shipped joint model's."""
    root = render_dataset(tmp_path / "data", ("003_cracker_box", "024_bowl"), 4, 5)
    cfg = DemoConfig(
        out=str(tmp_path / "run"), root=str(root), symnet_epochs=1, pose_epochs=1, points=32,
        model_points=50, batch_size=4, max_test_frames=1, overlays=1, baseline=False,
    )  # fmt: skip
    with pytest.MonkeyPatch.context() as patch:
        for variant in PRETRAINED:
            patch.setitem(PRETRAINED, variant, trained_run.out / "last.pt")
        result = run_demo(cfg)
    assert list(result["pose"]) == ["shipped joint", "shipped plain", "joint"]
    assert result["shipped"] == {"shipped joint": str(trained_run.out / "last.pt"),
                                 "shipped plain": str(trained_run.out / "last.pt")}  # fmt: skip
    ns = {m: s["ALL"]["n"] for m, s in result["pose"].items()}
    assert len(set(ns.values())) == 1 and ns["joint"] > 0
    assert result["pose"]["shipped joint"] == result["pose"]["shipped plain"]  # the same file
    assert (tmp_path / "run" / "report" / "pose_shipped_joint" / "metrics.json").is_file()
    md = (tmp_path / "run" / "report" / "report.md").read_text()
    assert "shipped joint: ADD-S AUC" in md and "test frames are new to them" in md
