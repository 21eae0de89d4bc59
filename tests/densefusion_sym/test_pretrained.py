"""Tests of the shipped pose weights (densefusion_sym/weights/dfsym_joint_ycb.pt and
dfsym_plain_ycb.pt): they are small and load with weights_only, estimate the objects of a real
YCB-Video frame and of freshly rendered frames within the stated ADD-S, and ``dfsym predict``
uses them when no checkpoint is given."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from densefusion_sym.build import CHECKPOINT_KIND
from densefusion_sym.estimator import PRETRAINED, PoseEstimator
from symmetrynet.engine.checkpoint import load_checkpoint
from ycb_eval.pose_metrics import add_s
from ycb_tools.reader import YCBVideo


@pytest.fixture(scope="module", params=["joint", "plain"])
def estimator(request) -> PoseEstimator:
    return PoseEstimator.pretrained(request.param)


def _add_s(estimator: PoseEstimator, dataset: YCBVideo, name: str) -> dict[str, float]:
    """ADD-S (metres) of every object of frame ``name`` from its GT mask, by class name."""
    frame = dataset.frame(name)
    out = {}
    for pose in estimator.estimate(frame.rgb, frame.depth, frame.label, frame.K):
        cid = pose.class_id
        assert pose.estimated, (name, pose.name, pose.reason)
        points = dataset.model_points(cid)
        out[pose.name] = add_s(pose.R, pose.t, frame.R(cid), frame.t(cid), points)
    return out


def test_shipped_weights_are_small_float16_and_load_weights_only():
    """Both files together <= 30 MB; weights only (no optimiser, RNG or local paths)."""
    assert sum(PRETRAINED[v].stat().st_size for v in PRETRAINED) <= 30e6
    for variant, sym in (("joint", "joint"), ("plain", "none")):
        data = load_checkpoint(PRETRAINED[variant], CHECKPOINT_KIND)  # weights_only=True
        assert set(data) == {"kind", "config", "model", "val", "epoch"}
        assert data["config"]["sym"] == sym and "/" not in data["config"]["data"]
        floats = [v for v in data["model"].values() if v.is_floating_point()]
        assert floats and all(v.dtype == torch.float16 for v in floats)
    assert load_checkpoint(PRETRAINED["joint"], CHECKPOINT_KIND)["config"]["sym_features"] == (
        "points"
    )


def test_the_estimator_runs_in_float32(estimator):
    assert next(estimator.model.parameters()).dtype == torch.float32


def test_real_frame(estimator, ycb_sample_root):
    """Real YCB-Video frame 0000/000001 (GT masks): every object within 3 cm ADD-S."""
    errors = _add_s(estimator, YCBVideo(ycb_sample_root), "0000/000001")
    assert len(errors) == 3 and max(errors.values()) < 0.03, errors


def test_real_frames_joint_within_2cm(ycb_sample_root):
    """The shipped joint model (``dfsym predict``'s default) puts every object of both real
    frames within 2 cm ADD-S (measured 0.7 to 1.7 cm)."""
    joint, dataset = PoseEstimator.pretrained("joint"), YCBVideo(ycb_sample_root)
    for name in ("0000/000001", "0000/000002"):
        errors = _add_s(joint, dataset, name)
        assert len(errors) == 3 and max(errors.values()) < 0.02, (name, errors)


def test_the_depth_gate_on_real_frames(shared_data: Path):
    """The cracker box of real frame 0001/000001: its GT mask holds depth up to half a metre
    apart; with the estimator's 0.1 m depth gate (the default) the shipped joint model puts it
    within 4 cm ADD-S (measured 3.4 cm), with every point 11.3 cm."""
    from dataclasses import replace

    real = shared_data / "ycbv_real_dev"
    if not (real / "data").is_dir():
        pytest.skip(f"real dev frames not found at {real}")
    dataset = YCBVideo(real)  # frames here; model points from ycbv_mini
    mini = YCBVideo(shared_data / "ycbv_mini")
    frame = dataset.frame("0001/000001")
    cid = 2  # 003_cracker_box
    joint = PoseEstimator.pretrained("joint")
    assert joint.config.depth_gate == 0.1
    errors = []
    for gate in (0.1, 0.0):
        joint.config = replace(joint.config, depth_gate=gate)
        (pose,) = joint.estimate(frame.rgb, frame.depth, None, frame.K, [(cid, frame.label == cid)])
        errors.append(add_s(pose.R, pose.t, frame.R(cid), frame.t(cid), mini.model_points(cid)))
    assert errors[0] < 0.04 < 0.08 < errors[1], errors


@pytest.fixture(scope="module")
def rendered(render_dataset, tmp_path_factory) -> Path:
    """Four frames of five objects, rendered with a seed no training set used."""
    names = ("003_cracker_box", "005_tomato_soup_can", "006_mustard_bottle",
             "024_bowl", "035_power_drill")  # fmt: skip
    return render_dataset(tmp_path_factory.mktemp("pretrained_pose") / "data", names, 4, 77)


def _all_errors(estimator: PoseEstimator, root: Path) -> np.ndarray:
    dataset = YCBVideo(root)
    names = dataset.frame_names()
    return np.array([e for n in names for e in _add_s(estimator, dataset, n).values()])


def test_rendered_fixed_object_within_2cm(rendered):
    """A fixed seeded object, the bowl (a symmetric class) of the first frame, within 2 cm
    ADD-S by the shipped joint model (measured 0.3 cm)."""
    errors = _add_s(PoseEstimator.pretrained("joint"), YCBVideo(rendered), "data_syn/000000")
    assert errors["024_bowl"] < 0.02, errors


def test_rendered_frames_joint_mostly_within_2cm(rendered):
    """Of the 18 objects of the four frames, at least half within 2 cm ADD-S by the joint
    model (measured 13 of 18; on the 1232 held-out views of the release, see the README)."""
    errors = _all_errors(PoseEstimator.pretrained("joint"), rendered)
    assert len(errors) == 18
    assert np.mean(errors < 0.02) >= 0.5, errors


def test_rendered_frames_plain_within_5cm(rendered):
    """The plain baseline: every object within 5 cm, the median under 3 cm (measured 2.2)."""
    errors = _all_errors(PoseEstimator.pretrained("plain"), rendered)
    assert len(errors) == 18 and errors.max() < 0.05 and np.median(errors) < 0.03, errors


def test_dfsym_predict_without_checkpoint(ycb_sample_root, tmp_path: Path):
    from densefusion_sym.cli import main

    out = tmp_path / "pose.json"
    argv = ["predict", "--root", str(ycb_sample_root), "--frame", "0000/000001"]
    assert main([*argv, "--out", str(out)]) == 0
    objects = json.loads(out.read_text())["objects"]
    assert len(objects) == 3 and all(o.get("estimated", True) for o in objects)
    assert all(np.isclose(np.linalg.det(np.array(o["R"])), 1.0, atol=1e-4) for o in objects)
    assert all(o["symmetries"] for o in objects)  # the joint model reports what it used
