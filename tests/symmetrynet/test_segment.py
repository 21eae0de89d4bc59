"""Symmetry-induced segmentation: supports of point-wise predictions, segments, pixels, the
predictor's ``segment`` and ``symnet predict --segment``."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
import trimesh

from symmetrynet.geometry import Reflection, Rotation
from symmetrynet.predictor import Candidates, SymmetryPredictor
from symmetrynet.segment import (
    follow_supports,
    label_pixels,
    point_supports,
    segments_of,
    symmetry_distance,
)
from ycb_tools.reader import YCBVideo

Z = np.array([0.0, 0.0, 1.0])
X = np.array([1.0, 0.0, 0.0])


def _oracle(points: np.ndarray, part_a: np.ndarray, axis_a: Rotation, plane_b: Reflection,
            noise: float = 0.0, seed: int = 0) -> Candidates:  # fmt: skip
    """Candidates as a network would give them for an object of two parts: the points of part
    A (``part_a`` (N,) bool) vote for ``axis_a`` only, the others for ``plane_b`` only (one
    reflection and one rotation slot), directions tilted by ``noise`` radians."""
    n = len(points)
    rng = np.random.default_rng(seed)

    def tilted(d):
        return d + noise * rng.normal(size=(n, 3))

    conf_a, conf_b = part_a.astype(float) * 0.9, (~part_a).astype(float) * 0.9
    return Candidates(
        centre=np.zeros(3),
        ref_points=np.broadcast_to(plane_b.point, (n, 1, 3)).copy(),
        ref_normals=tilted(plane_b.normal)[:, None],
        ref_conf=conf_b[:, None],
        rot_points=np.broadcast_to(axis_a.point, (n, 1, 3)).copy(),
        rot_axes=tilted(axis_a.axis)[:, None],
        rot_conf=conf_a[:, None],
        rot_order_probs=np.ones((n, 1, 3)) / 3,
    )


def _two_parts(n: int = 400, seed: int = 0):
    """A can (z > 0) on a box (z < 0): points, part A (the can) mask."""
    rng = np.random.default_rng(seed)
    top = n // 2
    a = rng.uniform(0, 2 * np.pi, top)
    can = np.column_stack([0.03 * np.cos(a), 0.03 * np.sin(a), rng.uniform(0, 0.06, top)])
    box = rng.uniform([-0.05, -0.04, -0.06], [0.05, 0.04, 0.0], (n - top, 3))
    points = np.vstack([can, box]) + np.array([0.0, 0.0, 0.8])
    return points, np.arange(n) < top


AXIS = Rotation(np.array([0.0, 0.0, 0.8]), Z, 0, 0.9)
PLANE = Reflection(np.array([0.0, 0.0, 0.8]), X, 0.8)


def test_the_parts_of_an_object_support_their_own_symmetries():
    points, part_a = _two_parts()
    cand = _oracle(points, part_a, AXIS, PLANE, noise=0.02)
    supports = point_supports(points, cand, [PLANE, AXIS])
    np.testing.assert_array_equal(supports[0], ~part_a)
    np.testing.assert_array_equal(supports[1], part_a)
    labels, segments = segments_of(supports)
    assert segments == [(1,), (2,)] or segments == [(2,), (1,)]
    assert set(labels[part_a]) == {segments.index((2,)) + 1}
    assert set(labels[~part_a]) == {segments.index((1,)) + 1}


def test_far_predictions_and_weak_ones_support_nothing():
    points, part_a = _two_parts()
    cand = _oracle(points, part_a, AXIS, PLANE)
    cand.rot_axes[:20] = X  # 20 can points predict an axis 90 degrees off
    cand.ref_conf[-30:] = 0.05  # 30 box points are unsure
    supports = point_supports(points, cand, [PLANE, AXIS])
    assert not supports[:, :20].any() and not supports[:, -30:].any()
    labels, segments = segments_of(supports)
    assert (labels[:20] == 0).all() and (labels[-30:] == 0).all() and len(segments) == 2
    # a segment of fewer than min_share of the points is an outlier too
    few = np.zeros((1, 100), bool)
    few[0, :4] = True
    assert segments_of(few, min_share=0.05)[1] == []
    assert segments_of(few, min_share=0.04)[1] == [(1,)]
    with pytest.raises(ValueError, match="support must be > 0"):
        point_supports(points, cand, [PLANE], support=0.0)


def test_final_symmetries_take_the_supports_of_the_nearest_vote():
    points, part_a = _two_parts()
    supports = np.stack([~part_a, part_a])
    tilt = math.radians(2)
    near = Reflection(PLANE.point, np.array([math.cos(tilt), math.sin(tilt), 0.0]))
    far = Reflection(PLANE.point, np.array([0.5, 0.5 * math.sqrt(3), 0.0]))  # 60 degrees off
    implied_axis = Rotation(PLANE.point, X, 2)  # an axis no vote proposed
    assert (
        symmetry_distance(points, PLANE, near) < 0.1 < 0.5 < symmetry_distance(points, PLANE, far)
    )
    assert symmetry_distance(points, PLANE, AXIS) == math.inf
    out = follow_supports(points, [PLANE, AXIS], supports, [AXIS, near, far, implied_axis])
    np.testing.assert_array_equal(out[0], part_a)
    np.testing.assert_array_equal(out[1], ~part_a)
    assert not out[2].any() and not out[3].any()


def test_pixels_take_the_label_of_their_nearest_sample():
    mask = np.zeros((6, 8), bool)
    mask[1:5, 1:7] = True
    rows, cols = np.array([1, 4]), np.array([1, 6])
    labels = label_pixels(mask, rows, cols, np.array([1, 2]))
    assert labels.dtype == np.int16 and (labels[~mask] == -1).all()
    assert labels[1, 2] == 1 and labels[4, 5] == 2 and set(np.unique(labels[mask])) == {1, 2}
    assert (label_pixels(np.zeros((6, 8), bool), rows, cols, np.array([1, 2])) == -1).all()


@pytest.fixture(scope="module")
def two_part_frame(render_dataset, tmp_path_factory):
    """A rendered frame of one object made of a can standing on a box (a solid, one mesh)."""
    can = trimesh.creation.cylinder(radius=0.03, height=0.06, sections=64)
    can.apply_translation([0, 0, 0.03])
    box = trimesh.creation.box(extents=(0.1, 0.08, 0.06))
    box.apply_translation([0, 0, -0.03])
    mesh = trimesh.util.concatenate([can, box])
    root = tmp_path_factory.mktemp("two_parts")
    render_dataset(root, (), 4, 5, meshes={"can_on_box": mesh}, objects=(1, 1))
    dataset = YCBVideo(root)
    frames = [dataset.frame(n) for n in dataset.frame_names()]
    return max(frames, key=lambda f: int(((f.label == 1) & (f.depth > 0)).sum()))


def test_a_rendered_two_part_object_splits_into_its_parts(two_part_frame):
    """Point-wise votes as a perfect network would give them (the can's points for its axis,
    the box's for its plane, tilted by noise), on the points observed in a render: the two
    segments cover the can's and the box's pixels (at least 95 % of each; measured 96.1 % of
    the can's 11179 and 99.6 % of the box's 28334: pixels along the seam take the label of a
    sample across it)."""
    from ycb_tools.observation import observe_object

    f = two_part_frame
    mask = f.label == 1
    obs = observe_object(f.rgb, f.depth, f.K, mask, 500, 64, np.random.default_rng(0))
    R, t = f.R(1), f.t(1)
    in_model = (obs.points - t) @ R
    part_a = in_model[:, 2] > 0  # the can
    axis = Rotation(t, R @ Z, 0, 0.9)
    plane = Reflection(t, R @ X, 0.8)
    cand = _oracle(obs.points, part_a, axis, plane, noise=0.03)
    labels, segments = segments_of(point_supports(obs.points, cand, [plane, axis]))
    pixels = label_pixels(mask, obs.rows, obs.cols, labels)
    rows, cols = np.nonzero(mask & (f.depth > 0))
    from ycb_tools.camera import backproject

    truth_a = ((backproject(f.depth, f.K, rows, cols) - t) @ R)[:, 2] > 0
    got = pixels[rows, cols]
    can_label, box_label = segments.index((2,)) + 1, segments.index((1,)) + 1
    assert truth_a.any() and (~truth_a).any()
    share_a, share_b = np.mean(got[truth_a] == can_label), np.mean(got[~truth_a] == box_label)
    assert share_a >= 0.95 and share_b >= 0.95, (share_a, share_b)


def test_the_shipped_predictor_segments_a_real_object(ycb_sample_root):
    """The mug of real frame 0000/000001: the segmentation's symmetries are ``predict``'s,
    every pixel of the mask is in a segment or an outlier, and the segments name symmetries
    of the list (measured: three planes and an axis, one segment of all four, 18633 of the
    20100 pixels, and one of the planes alone, 1467)."""
    frame = YCBVideo(ycb_sample_root).frame("0000/000001")
    mask = frame.label == 14
    predictor = SymmetryPredictor.pretrained()
    seg = predictor.segment(frame.rgb, frame.depth, mask, frame.K)
    found = predictor.predict(frame.rgb, frame.depth, mask, frame.K)
    assert [s.to_dict() for s in seg.symmetries] == [s.to_dict() for s in found]
    assert (seg.labels[~mask] == -1).all() and (seg.labels[mask] >= 0).all()
    assert sum(seg.counts()) + int((seg.labels == 0).sum()) == int(mask.sum())
    assert all(1 <= k <= len(found) for syms in seg.segments for k in syms)
    assert seg.segments and seg.counts()[0] >= 0.5 * mask.sum()


def test_symnet_predict_writes_the_segmentation(ycb_sample_root, tmp_path: Path):
    from symmetrynet.cli import main

    out, picture = tmp_path / "sym.json", tmp_path / "seg.png"
    argv = ["predict", "--root", str(ycb_sample_root), "--frame", "0000/000001", "--class-id", "14"]
    assert main([*argv, "--out", str(out), "--segment", str(picture)]) == 0
    result = json.loads(out.read_text())
    assert result["symmetries"] and result["segments"]
    assert sum(s["pixels"] for s in result["segments"]) + result["outlier_pixels"] == 20100
    import cv2

    image = cv2.imread(str(picture))
    assert image is not None and image.shape == (480, 640, 3)
