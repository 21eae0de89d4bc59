"""Tests of the shipped pose weights (densefusion_sym/weights/dfsym_joint_ycb.pt and
dfsym_plain_ycb.pt): they are small and load with weights_only, estimate the objects of a real
YCB-Video frame and of freshly rendered realistic frames within the stated ADD-S and rotation
error, and ``dfsym predict`` uses them when no checkpoint is given. The estimator aligns each
object's model to its depth points by ICP after the networks (:data:`DEFAULT_ICP`) unless told
otherwise; the figures quoted are with it, and without it where a test compares."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from densefusion_sym.build import CHECKPOINT_KIND
from densefusion_sym.estimator import (
    DEFAULT_ICP,
    PRETRAINED,
    PRETRAINED_DEPTH_GATE,
    PoseEstimator,
)
from symmetrynet.engine.checkpoint import load_checkpoint
from ycb_eval.pose_metrics import add_s, rotation_error_deg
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


def test_shipped_weights_predict_model_coordinates_of_a_centred_cloud(estimator):
    assert estimator.config.network.output == "coordinates"
    assert estimator.config.network.centre


def test_the_estimator_runs_in_float32(estimator):
    assert next(estimator.model.parameters()).dtype == torch.float32


def test_real_frame(estimator, ycb_sample_root):
    """Real YCB-Video frame 0000/000001 (GT masks): every object within 3 cm ADD-S."""
    errors = _add_s(estimator, YCBVideo(ycb_sample_root), "0000/000001")
    assert len(errors) == 3 and max(errors.values()) < 0.03, errors


def test_real_frames_joint_within_2cm(ycb_sample_root):
    """The shipped joint model (``dfsym predict``'s default) puts every object of both real
    frames within 2 cm ADD-S (measured 0.06 to 0.37 cm; 0.51 to 1.10 without ICP)."""
    joint, dataset = PoseEstimator.pretrained("joint"), YCBVideo(ycb_sample_root)
    for name in ("0000/000001", "0000/000002"):
        errors = _add_s(joint, dataset, name)
        assert len(errors) == 3 and max(errors.values()) < 0.02, (name, errors)


@pytest.mark.parametrize("variant", ["joint", "plain"])
def test_icp_brings_the_real_objects_closer(ycb_sample_root, variant):
    """ICP after the networks: the six objects of both real frames within 2 cm ADD-S and on
    average at most 0.6 times as far as without it (measured joint 0.20 against 0.89 cm,
    plain 0.28 against 0.78; the largest 0.37 and 0.68 cm)."""
    dataset = YCBVideo(ycb_sample_root)
    errors = {}
    for icp in (DEFAULT_ICP, None):
        estimator = PoseEstimator.pretrained(variant, icp=icp)
        found = [_add_s(estimator, dataset, n) for n in ("0000/000001", "0000/000002")]
        errors[icp] = np.array([e for f in found for e in f.values()])
    with_icp, without = errors[DEFAULT_ICP], errors[None]
    assert len(with_icp) == 6 and with_icp.max() < 0.02, with_icp
    assert with_icp.mean() <= 0.6 * without.mean(), (with_icp, without)


def test_the_depth_gate_on_real_frames(shared_data: Path):
    """Real frame 0001/000001: the GT masks of its cracker box and mustard bottle hold depth up
    to half a metre apart. The shipped joint model estimates with :data:`PRETRAINED_DEPTH_GATE`
    (0.15 m; its file keeps the 0.1 m it was trained with): the mustard bottle within 2 cm
    ADD-S (measured 0.28 cm with ICP, 1.2 without), closer than with the 0.1 m gate (1.8 cm,
    2.8 without ICP); the cracker box within 4 cm (0.37 cm, 2.2 without ICP). Over all 133
    real objects and the 1226 held-out views the 0.15 m gate is ahead (the constant's
    figures)."""
    real = shared_data / "ycbv_real_dev"
    if not (real / "data").is_dir():
        pytest.skip(f"real dev frames not found at {real}")
    dataset = YCBVideo(real)  # frames here; model points from ycbv_mini
    mini = YCBVideo(shared_data / "ycbv_mini")
    frame = dataset.frame("0001/000001")
    joint = PoseEstimator.pretrained("joint")
    assert joint.depth_gate == PRETRAINED_DEPTH_GATE == 0.15
    assert joint.config.depth_gate == 0.1
    errors = {}
    for gate in (0.15, 0.1):
        joint.depth_gate = gate
        for cid in (2, 5):  # 003_cracker_box, 006_mustard_bottle
            (pose,) = joint.estimate(
                frame.rgb, frame.depth, None, frame.K, [(cid, frame.label == cid)]
            )
            model = mini.model_points(cid)
            errors[gate, cid] = add_s(pose.R, pose.t, frame.R(cid), frame.t(cid), model)
    assert errors[0.15, 5] < 0.02 and errors[0.15, 5] < errors[0.1, 5], errors
    assert errors[0.15, 2] < 0.04, errors


NAMES = ("003_cracker_box", "005_tomato_soup_can", "006_mustard_bottle", "024_bowl",
         "035_power_drill")  # fmt: skip
ASYMMETRIC = ("003_cracker_box", "006_mustard_bottle", "035_power_drill")
"""Of NAMES, the objects whose shape and texture fix the rotation."""


@pytest.fixture(scope="module")
def rendered(shared_data: Path, tmp_path_factory) -> Path:
    """Four frames of NAMES rendered as the training data were (YCB-Video's textures, Xtion
    depth, camera effects, highlights, distractors, walls, shadows, imperfect masks), with a
    seed no training set used; skips without the textured models or an OpenGL renderer."""
    render = pytest.importorskip("ycb_tools.render")
    from ycb_tools.synth import SynthConfig, synthesize
    from ycb_tools.textures import textured_sources

    models, points = shared_data / "ycbv_textures" / "models", shared_data / "ycbv_mini" / "models"
    if not models.is_dir() or not points.is_dir():
        pytest.skip(f"textured YCB-Video models not found at {models}")
    try:
        render.Renderer(16, 16).release()
    except render.RendererUnavailable as e:
        pytest.skip(str(e))
    sources = {s.name: s for s in textured_sources(models, NAMES, points)}
    cfg = SynthConfig(
        frames=4, seed=77, test_fraction=0.3, appearance="real", sensor_noise=True,
        depth_model="xtion", camera_effects=True, specular=0.4, distractors=6, walls=True,
        shadows=True, mask_noise=True,
    )  # fmt: skip
    root = tmp_path_factory.mktemp("pretrained_pose") / "data"
    synthesize(root, cfg, [sources[n] for n in NAMES])
    return root


def _all_errors(estimator: PoseEstimator, root: Path) -> tuple[np.ndarray, np.ndarray]:
    """ADD-S (metres) of every object of every frame, and the rotation errors (degrees) of
    the ASYMMETRIC ones."""
    dataset = YCBVideo(root)
    adds, rotations = [], []
    for name in dataset.frame_names():
        frame = dataset.frame(name)
        for pose in estimator.estimate(frame.rgb, frame.depth, frame.label, frame.K):
            cid = pose.class_id
            assert pose.estimated, (name, pose.name, pose.reason)
            points = dataset.model_points(cid)
            adds.append(add_s(pose.R, pose.t, frame.R(cid), frame.t(cid), points))
            if pose.name in ASYMMETRIC:
                rotations.append(rotation_error_deg(pose.R, frame.R(cid)))
    return np.array(adds), np.array(rotations)


def test_rendered_fixed_object_within_2cm(rendered):
    """A fixed seeded object, the bowl (a symmetric class) of the first frame, within 2 cm
    ADD-S by the shipped joint model (measured 0.23 cm; 0.35 without ICP)."""
    errors = _add_s(PoseEstimator.pretrained("joint"), YCBVideo(rendered), "data_syn/000000")
    assert errors["024_bowl"] < 0.02, errors


def test_rendered_frames_mostly_within_2cm(estimator, rendered):
    """Of the 19 objects of the four frames, at least half within 2 cm ADD-S and the median
    under 1.5 cm (measured 17 of 19 and 0.24 cm plain, 16 and 0.24 cm joint; without ICP
    16 and 0.35, 16 and 0.49; on the 1226 held-out views of the release, see the README)."""
    errors, _ = _all_errors(estimator, rendered)
    assert len(errors) == 19
    assert np.mean(errors < 0.02) >= 0.5 and np.median(errors) < 0.015, errors


def test_rendered_frames_rotation(estimator, rendered):
    """The models estimate rotation: the median rotation error of the cracker box, mustard
    bottle and drill (11 instances) under 10 degrees (measured 2.8 plain, 1.6 joint; without
    ICP 9.9 and 13.0; a uniformly random rotation's median is 132 degrees)."""
    _, rotations = _all_errors(estimator, rendered)
    assert len(rotations) == 11 and np.median(rotations) < 10, rotations


def test_dfsym_predict_without_checkpoint(ycb_sample_root, tmp_path: Path):
    from densefusion_sym.cli import main

    out = tmp_path / "pose.json"
    argv = ["predict", "--root", str(ycb_sample_root), "--frame", "0000/000001"]
    assert main([*argv, "--out", str(out)]) == 0
    objects = json.loads(out.read_text())["objects"]
    assert len(objects) == 3 and all(o.get("estimated", True) for o in objects)
    assert all(np.isclose(np.linalg.det(np.array(o["R"])), 1.0, atol=1e-4) for o in objects)
    assert all(o["symmetries"] for o in objects)  # the joint model reports what it used
