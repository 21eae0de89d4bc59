"""densefusion_sym.estimator: PoseEstimator from a checkpoint, on a real frame, and its checks."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation as ScipyRotation

from densefusion_sym.build import build_model
from densefusion_sym.config import TrainConfig
from densefusion_sym.estimator import (
    PRETRAINED_DEPTH_GATE,
    ObjectPose,
    PoseEstimator,
)
from densefusion_sym.icp import ICPConfig
from symmetrynet.engine.checkpoint import CheckpointError
from symmetrynet.geometry import Reflection
from ycb_tools import registry

MUG = 14  # 025_mug, one of the objects of frame 0000/000001 (8, 14, 21)


@pytest.fixture(scope="module")
def real_estimates(ycb_sample_root, trained_estimator):
    """The trained run's estimates of the real frame 0000/000001 (GT label masks)."""
    from ycb_tools.reader import YCBVideo

    frame = YCBVideo(ycb_sample_root).frame("0000/000001")
    return frame, trained_estimator.estimate(frame.rgb, frame.depth, frame.label, frame.K)


@pytest.fixture(scope="module")
def untrained() -> PoseEstimator:
    """A plain-DenseFusion estimator with random weights (64 points, 64 px crops)."""
    cfg = TrainConfig(sym="none", num_points=64, crop_size=64, device="cpu")
    return PoseEstimator(build_model(cfg), cfg)


# --------------------------------------------------------------------------------------------
# Checkpoints


def test_a_symmetrynet_checkpoint_is_not_a_pose_model(symnet_checkpoint, refused):
    refused(
        CheckpointError,
        lambda: PoseEstimator.from_checkpoint(symnet_checkpoint),
        str(symnet_checkpoint),
        "holds a 'symmetrynet' model, expected 'densefusion_sym'",
    )


def test_a_truncated_checkpoint_is_refused(symnet_checkpoint, tmp_path, refused):
    broken = tmp_path / "broken.pt"
    broken.write_bytes(symnet_checkpoint.read_bytes()[:100])
    call = PoseEstimator.from_checkpoint
    refused(CheckpointError, lambda: call(broken), str(broken), "not a readable checkpoint")


@pytest.mark.parametrize(
    "case", ["random bytes", "missing file", "weights of another config", "no config"]
)
def test_unusable_checkpoints_are_refused_naming_the_file(tiny_checkpoints, refused, case):
    path, expected = tiny_checkpoints.bad["dfsym", case]
    refused(CheckpointError, lambda: PoseEstimator.from_checkpoint(path), str(path), expected)


def test_from_checkpoint_restores_the_run_configuration(trained_estimator):
    cfg = trained_estimator.config
    assert (cfg.sym, cfg.num_points, cfg.crop_size, cfg.epochs) == ("joint", 64, 64, 2)
    assert trained_estimator.model.symnet is not None and not trained_estimator.model.training
    net = trained_estimator.model.posenet.config
    assert (cfg.sym_features, net.sym_input, net.sym_point_input) == ("points", 0, 92)


# --------------------------------------------------------------------------------------------
# A real frame


def test_estimates_every_labelled_object_of_a_real_frame(real_estimates):
    frame, found = real_estimates
    assert [o.class_id for o in found] == sorted(frame.class_ids)
    assert [o.name for o in found] == [registry.class_name(c) for c in sorted(frame.class_ids)]
    assert all(o.estimated and o.reason == "" for o in found)


def test_estimated_rotations_are_proper_rotations(real_estimates):
    for o in real_estimates[1]:
        assert o.R.shape == (3, 3) and o.t.shape == (3,)
        assert np.allclose(o.R @ o.R.T, np.eye(3), atol=1e-5)
        assert np.linalg.det(o.R) == pytest.approx(1.0, abs=1e-5)


def test_confidences_are_in_the_open_unit_interval(real_estimates):
    assert all(0 < o.confidence < 1 for o in real_estimates[1])


def test_quaternions_are_standardised_and_match_the_rotations(real_estimates):
    for o in real_estimates[1]:
        assert o.quaternion_wxyz[0] >= 0
        x, y, z, w = ScipyRotation.from_matrix(o.R).as_quat()
        want = np.array([w, x, y, z]) * (1 if w >= 0 else -1)
        np.testing.assert_allclose(o.quaternion_wxyz, want, atol=1e-5)


def test_one_free_space_serves_every_object_of_a_frame(
    ycb_sample_root, monkeypatch, real_estimates
):
    """The symmetries' verification reads one seen-empty-space map per frame (a filter over
    the whole image), not one per object, and gives what per-object maps gave."""
    from densefusion_sym import estimator as module
    from symmetrynet import predictor

    joint = PoseEstimator.pretrained("joint")
    frame, _ = real_estimates
    built = []

    class Counted(predictor.FreeSpace):
        def __init__(self, *args, **kw):
            built.append(1)
            super().__init__(*args, **kw)

    monkeypatch.setattr(predictor, "FreeSpace", Counted)
    shared = joint.estimate(frame.rgb, frame.depth, frame.label, frame.K)
    assert len(built) == 1 and len(shared) == 3
    monkeypatch.setattr(module, "frame_free_space", lambda *args: None)
    alone = joint.estimate(frame.rgb, frame.depth, frame.label, frame.K)
    assert len(built) == 1 + len(alone)
    assert [o.to_dict() for o in shared] == [o.to_dict() for o in alone]
    assert any(o.symmetries for o in shared)


def test_an_object_too_small_to_sample_is_reported(sample_frame, trained_estimator):
    frame = sample_frame
    one_pixel = np.zeros_like(frame.label, dtype=bool)
    one_pixel[240, 320] = True
    small = trained_estimator.estimate(
        frame.rgb, frame.depth, None, frame.K, masks=[(5, one_pixel)]
    )
    valid = int(frame.depth[240, 320] > 0)
    assert len(small) == 1 and small[0].class_id == 5 and not small[0].estimated
    assert "fewer than" in small[0].reason
    assert small[0].reason == f"{valid} valid depth points in the mask, fewer than 50"


def test_results_follow_the_order_of_the_masks(untrained, sample_frame):
    frame = sample_frame
    ids = sorted(frame.class_ids, reverse=True)[:2]
    found = untrained.estimate(frame.rgb, frame.depth, None, frame.K,
                               masks=[(c, frame.label == c) for c in ids])  # fmt: skip
    assert [o.class_id for o in found] == ids and all(o.estimated for o in found)


def test_the_same_seed_gives_the_same_estimate(untrained, sample_frame):
    frame = sample_frame
    a = untrained.estimate(frame.rgb, frame.depth, frame.label, frame.K, seed=3)
    b = untrained.estimate(frame.rgb, frame.depth, frame.label, frame.K, seed=3)
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x.R, y.R)
        np.testing.assert_array_equal(x.t, y.t)


# --------------------------------------------------------------------------------------------
# ICP after the networks


def _poses(estimator: PoseEstimator, frame) -> dict[int, tuple[np.ndarray, np.ndarray]]:
    found = estimator.estimate(frame.rgb, frame.depth, frame.label, frame.K, seed=1)
    assert found and all(o.estimated for o in found)
    return {o.class_id: (o.R, o.t) for o in found}


SHIFT = np.array([0.012, -0.008, 0.01])  # metres


def _shifted_models(frame, poses) -> dict[int, np.ndarray]:
    """Model points of each object: its mask's depth points carried into the frame of
    ``poses`` moved by SHIFT, so that ICP from ``poses`` must find them SHIFT away."""
    out = {}
    K = frame.K
    for cid, (R, t) in poses.items():
        rows, cols = np.nonzero((frame.label == cid) & (frame.depth > 0))
        z = frame.depth[rows, cols]
        cam = np.stack([(cols - K[0, 2]) * z / K[0, 0], (rows - K[1, 2]) * z / K[1, 1], z], 1)
        out[cid] = (cam - (t + SHIFT)) @ R
    return out


def test_icp_moves_the_networks_poses_onto_the_depth(untrained, sample_frame):
    """Model points that put each object SHIFT (1.8 cm) from the networks' pose: ICP finds
    it within 3 mm and 3 degrees (measured up to 1.6 mm and 1.5 degrees, from 64 points);
    ``icp=None`` gives the networks' own poses, the same as zero iterations."""
    frame = sample_frame
    model, cfg = untrained.model, untrained.config
    bare = _poses(PoseEstimator(model, cfg, icp=None), frame)
    zero = _poses(PoseEstimator(model, cfg, icp=ICPConfig(iterations=0)), frame)
    points = _shifted_models(frame, bare)
    aligned = _poses(PoseEstimator(model, cfg, model_points=points), frame)
    assert set(bare) == set(zero) == set(aligned) == set(frame.class_ids)
    for cid, (R, t) in bare.items():
        np.testing.assert_array_equal(zero[cid][0], R)
        np.testing.assert_array_equal(zero[cid][1], t)
        Ra, ta = aligned[cid]
        assert np.linalg.norm(ta - (t + SHIFT)) < 0.003, (cid, ta - t)
        angle = np.degrees(np.arccos(np.clip((np.trace(Ra.T @ R) - 1) / 2, -1, 1)))
        assert angle < 3, (cid, angle)


def test_a_class_without_model_points_keeps_the_networks_pose(
    untrained, sample_frame, monkeypatch, caplog
):
    from densefusion_sym import estimator as module

    def missing(class_id, count, seed=0):
        raise ValueError(f"no mesh for class {class_id}")

    monkeypatch.setattr(module, "model_surface_points", missing)
    frame = sample_frame
    bare = _poses(PoseEstimator(untrained.model, untrained.config, icp=None), frame)
    with caplog.at_level("WARNING", logger="densefusion_sym.estimator"):
        kept = _poses(PoseEstimator(untrained.model, untrained.config), frame)
    for cid, (R, t) in bare.items():
        np.testing.assert_allclose(kept[cid][0], R, atol=1e-6)
        np.testing.assert_allclose(kept[cid][1], t, atol=1e-7)
    assert "not refined by ICP" in caplog.text


def test_the_cpu_trees_and_the_distance_matrix_agree(untrained, sample_frame):
    """Model points of one count use k-d trees on the CPU; of mixed counts the distance
    matrix: the same poses, up to the pairs that the matrix's float32 distances (within
    1e-6 m of the trees') move across an inlier distance."""
    frame = sample_frame
    model, cfg = untrained.model, untrained.config
    points = _shifted_models(frame, _poses(PoseEstimator(model, cfg, icp=None), frame))
    same = {c: p[:300] for c, p in points.items()}
    first = min(points)
    mixed = {**same, first: np.concatenate([same[first], same[first][:1]])}  # a duplicate
    with_trees = _poses(PoseEstimator(model, cfg, model_points=same), frame)
    with_matrix = _poses(PoseEstimator(model, cfg, model_points=mixed), frame)
    for cid, (R, t) in with_trees.items():
        np.testing.assert_allclose(with_matrix[cid][0], R, atol=1e-2)
        np.testing.assert_allclose(with_matrix[cid][1], t, atol=1e-2)


def test_bad_model_points_are_refused(untrained):
    with pytest.raises(ValueError, match=r"model_points\[3\] must be \(M >= 3, 3\)"):
        PoseEstimator(untrained.model, untrained.config, model_points={3: np.zeros((5, 2))})


# --------------------------------------------------------------------------------------------
# Bad inputs


def _bad_input(case: str, frame):
    """(args, kwargs, match) of estimate() for one bad input."""
    rgb, depth, label, K = frame.rgb, frame.depth, frame.label, frame.K
    if case == "nan depth":
        nan_depth = depth.copy()
        nan_depth[0, 0] = np.nan
        return (rgb, nan_depth, label, K), {}, "NaN"
    if case == "millimetres":
        return (rgb, depth * 1000, label, K), {}, "millimetres"
    if case == "label shape":
        return (rgb, depth, label[:10], K), {}, "label"
    if case == "K":
        return (rgb, depth, label, np.zeros((3, 3))), {}, "K"
    if case == "class id":
        return (rgb, depth, None, K), {"masks": [(30, label > 0)]}, "class id 30"
    if case == "mask shape":
        return (rgb, depth, None, K), {"masks": [(1, label[:10] > 0)]}, "mask of class 1 must be"
    return (rgb, depth, None, K), {}, "give a label image or a list"


@pytest.mark.parametrize(
    "case", ["nan depth", "millimetres", "label shape", "K", "class id", "mask shape", "no masks"]
)
def test_bad_inputs_are_refused_by_name(untrained, sample_frame, case):
    args, kwargs, match = _bad_input(case, sample_frame)
    with pytest.raises(ValueError, match=match):
        untrained.estimate(*args, **kwargs)


# The bad arrays users pass (tests/conftest.py ``bad_arrays``), each refused in one line


def _estimate(estimator, bad_arrays, rgb=None, depth=None, label=None, K=None):
    """``estimator.estimate`` of the frame's labelled objects, with the arrays given replacing
    its own."""
    f = bad_arrays.frame
    return estimator.estimate(
        f.rgb if rgb is None else rgb,
        f.depth if depth is None else depth,
        f.label if label is None else label,
        f.K if K is None else K,
    )


@pytest.mark.parametrize(
    "case", ["raw uint16 values", "metres / 10000", "inf", "negative", "all zero"]
)
def test_bad_depth_arrays(untrained, bad_arrays, refused, case):
    depth, problem = bad_arrays.depth[case]
    message = refused(ValueError, lambda: _estimate(untrained, bad_arrays, depth=depth), problem)
    assert "depth" in message


@pytest.mark.parametrize("case", ["RGBA array", "grayscale array", "2-channel array", "float RGB"])
def test_colour_arrays_must_be_rgb_uint8(untrained, bad_arrays, refused, case):
    bad = bad_arrays.rgb[case]
    refused(ValueError, lambda: _estimate(untrained, bad_arrays, rgb=bad), "rgb must be (H, W, 3)")


@pytest.mark.parametrize("case", ["NaN cx", "fx = 0", "tiny f", "2x3"])
def test_bad_intrinsics_arrays(untrained, bad_arrays, refused, case):
    bad, problem = bad_arrays.K[case]
    refused(ValueError, lambda: _estimate(untrained, bad_arrays, K=bad), "K ", problem)


def test_an_unknown_label_id_is_named(untrained, bad_arrays, refused):
    label = bad_arrays.frame.label.copy()
    label[:10, :10] = 30
    refused(ValueError, lambda: _estimate(untrained, bad_arrays, label=label), "30")


def test_empty_and_one_pixel_masks_are_reported_not_estimated(untrained, bad_arrays):
    f, one = bad_arrays.frame, bad_arrays.one
    masks = [(MUG, np.zeros_like(one)), (MUG, one)]
    found = untrained.estimate(f.rgb, f.depth, None, f.K, masks=masks)
    assert [o.estimated for o in found] == [False, False]
    assert "0 valid depth points" in found[0].reason and "1 valid" in found[1].reason


# --------------------------------------------------------------------------------------------
# ObjectPose


def test_object_pose_to_dict_of_an_estimate():
    sym = Reflection(point=np.array([0.0, 0.0, 0.5]), normal=np.array([1.0, 0.0, 0.0]))
    o = ObjectPose(13, "024_bowl", np.eye(3), np.array([0.0, 0.1, 0.8]),
                   np.array([1.0, 0, 0, 0]), 0.25, [sym])  # fmt: skip
    d = o.to_dict()
    assert d["class_id"] == 13 and d["name"] == "024_bowl" and d["confidence"] == 0.25
    assert d["R"] == np.eye(3).tolist() and d["t"] == [0.0, 0.1, 0.8]
    assert d["quaternion_wxyz"] == [1.0, 0.0, 0.0, 0.0]
    assert d["symmetries"] == [sym.to_dict()]
    assert "estimated" not in d and "reason" not in d


def test_object_pose_to_dict_of_a_missed_object():
    o = ObjectPose(5, "006_mustard_bottle", reason="0 valid depth points")
    assert not o.estimated
    assert o.to_dict() == {
        "class_id": 5, "name": "006_mustard_bottle", "estimated": False,
        "reason": "0 valid depth points",
    }  # fmt: skip


def test_pretrained_refuses_an_unknown_variant():
    with pytest.raises(ValueError, match="variant must be one of"):
        PoseEstimator.pretrained("posecnn")


def test_load_without_checkpoint_reads_the_shipped_file(trained_run, monkeypatch):
    from densefusion_sym import estimator

    monkeypatch.setitem(estimator.PRETRAINED, "plain", trained_run.out / "last.pt")
    loaded = PoseEstimator.load(None, variant="plain")
    own = PoseEstimator.load(trained_run.out / "last.pt")
    mine, theirs = loaded.model.state_dict(), own.model.state_dict()
    assert list(mine) == list(theirs)
    assert all(torch.equal(mine[k], theirs[k]) for k in mine)
    # the shipped weights estimate with the shipped depth gate, a checkpoint with its own
    assert (loaded.depth_gate, own.depth_gate) == (PRETRAINED_DEPTH_GATE, own.config.depth_gate)
    assert PoseEstimator.load(None, variant="plain", depth_gate=0.0).depth_gate == 0.0
    assert PoseEstimator.load(trained_run.out / "last.pt", depth_gate=0.3).depth_gate == 0.3


def test_the_depth_gate_drops_far_points_of_a_mask(untrained, sample_frame, monkeypatch):
    """A mask that also covers a background patch (a quarter of it) 0.5 m behind its object: the
    estimator's gate decides which points are sampled, so with a 0.15 m gate every sampled
    point is the object's own and with none the patch's points are sampled too."""
    from densefusion_sym import estimator as module

    frame = sample_frame
    cid = int(frame.class_ids[0])
    own = frame.label == cid
    depth = frame.depth.copy()
    rows, cols = np.nonzero(~own & (depth > 0))
    far = np.zeros_like(own)
    n = int(own.sum()) // 3  # a third as many background pixels as the object has
    far[rows[:n], cols[:n]] = True
    median = np.median(depth[own & (depth > 0)])
    depth[far] = median + 0.5
    sampled = []
    observe = module.observe_object

    def recording(*args, **kwargs):
        obs = observe(*args, **kwargs)
        sampled.append(obs.points[:, 2])
        return obs

    monkeypatch.setattr(module, "observe_object", recording)
    for gate in (0.15, 0.0):
        est = PoseEstimator(untrained.model, untrained.config, depth_gate=gate)
        est.estimate(frame.rgb, depth, None, frame.K, [(cid, own | far)])
    gated, every = sampled
    assert np.all(gated < median + 0.15) and np.any(every > median + 0.4)
    with pytest.raises(ValueError, match="depth_gate must be >= 0 metres"):
        PoseEstimator(untrained.model, untrained.config, depth_gate=-0.1)


def test_a_summary_features_run_loads_and_estimates(tiny, train_cfg, tmp_path, sample_frame):
    """A one-epoch run of the paper's design (sym_features "summary") restores its network
    sizes from the checkpoint and estimates every object of a real frame."""
    from densefusion_sym.train import train

    root, ckpt, _ = tiny
    train(train_cfg(root, tmp_path / "run", "joint", ckpt, sym_features="summary"))
    estimator = PoseEstimator.from_checkpoint(tmp_path / "run" / "last.pt")
    net = estimator.model.posenet.config
    assert (estimator.config.sym_features, net.sym_input, net.sym_point_input) == ("summary", 92, 0)
    f = sample_frame
    found = estimator.estimate(f.rgb, f.depth, f.label, f.K)
    assert [o.class_id for o in found] == sorted(f.class_ids) and all(o.estimated for o in found)
    assert all(np.allclose(o.R @ o.R.T, np.eye(3), atol=1e-5) for o in found)


def test_bfloat16_estimates_are_full_precision_poses(trained_run, sample_frame):
    """amp "bf16": the networks run in bfloat16, the poses come out as proper float64
    rotations; "fp16" needs CUDA and is refused on the CPU."""
    estimator = PoseEstimator.from_checkpoint(trained_run.out / "last.pt", amp="bf16")
    f = sample_frame
    found = estimator.estimate(f.rgb, f.depth, f.label, f.K)
    assert [o.class_id for o in found] == sorted(f.class_ids) and all(o.estimated for o in found)
    for o in found:
        assert o.R.dtype == np.float64 and np.allclose(o.R @ o.R.T, np.eye(3), atol=1e-5)
        assert 0 < o.confidence < 1 and np.isfinite(o.t).all()
    with pytest.raises(ValueError, match="fp16' needs CUDA"):
        PoseEstimator.from_checkpoint(trained_run.out / "last.pt", amp="fp16")
