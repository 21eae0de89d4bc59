"""densefusion_sym.viz: draw_poses on a blank image with known projections."""

from __future__ import annotations

import numpy as np
import pytest

from densefusion_sym.estimator import ObjectPose
from densefusion_sym.viz import AXIS_COLORS, draw_poses

K = np.array([[100.0, 0.0, 50.0], [0.0, 100.0, 40.0], [0.0, 0.0, 1.0]])
"""100 px focal length, principal point (u, v) = (50, 40), for an 80 x 100 image."""
Q = np.array([1.0, 0.0, 0.0, 0.0])


def _blank() -> np.ndarray:
    return np.zeros((80, 100, 3), dtype=np.uint8)


def _at(class_id: int, t, R=None) -> ObjectPose:
    return ObjectPose(class_id, "", np.eye(3) if R is None else R, np.array(t, float), Q, 0.5)


def _changed(a: np.ndarray, b: np.ndarray) -> set[tuple[int, int]]:
    rows, cols = np.nonzero((a != b).any(axis=-1))
    return set(zip(rows.tolist(), cols.tolist(), strict=True))


def test_model_points_land_on_their_projections():
    """At 1 m, (0, 0, 0) -> pixel (40, 50) and (0.1, 0, 0) -> (40, 60); (0, 0.2, 0) -> (60, 50)."""
    rgb = _blank()
    points = {3: np.array([[0.0, 0.0, 0.0], [0.1, 0.0, 0.0], [0.0, 0.2, 0.0]])}
    out = draw_poses(rgb, K, [_at(3, [0.0, 0.0, 1.0])], points)
    assert _changed(out, rgb) == {(40, 50), (40, 60), (60, 50)}
    color = out[40, 50]
    assert color.any() and (out[40, 60] == color).all() and (out[60, 50] == color).all()
    assert not rgb.any()  # the input is left alone
    assert out.dtype == np.uint8 and out.shape == rgb.shape


def test_each_class_has_its_own_color():
    points = {c: np.zeros((1, 3)) for c in (1, 2)}
    a = draw_poses(_blank(), K, [_at(1, [0.0, 0.0, 1.0])], points)[40, 50]
    b = draw_poses(_blank(), K, [_at(2, [0.0, 0.0, 1.0])], points)[40, 50]
    assert not (a == b).all()


def test_points_outside_the_image_or_behind_the_camera_are_dropped():
    rgb = _blank()
    points = {1: np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -2.0], [0.0, 0.0, 0.0]])}
    out = draw_poses(rgb, K, [_at(1, [0.0, 0.0, 1.0])], points)
    # (1, 0, 1) -> u = 150, off the image; (0, 0, -1) is behind the camera
    assert _changed(out, rgb) == {(40, 50)}


def test_objects_not_estimated_are_not_drawn():
    rgb = _blank()
    out = draw_poses(rgb, K, [ObjectPose(1, "", reason="too small")], {1: np.zeros((1, 3))})
    assert (out == rgb).all()


def test_without_model_points_the_axes_are_drawn():
    """x (red) from pixel (40, 50) to (40, 55), y (green) from (40, 50) to (45, 50)."""
    out = draw_poses(_blank(), K, [_at(1, [0.0, 0.0, 1.0])])
    red, green = np.array(AXIS_COLORS[0]), np.array(AXIS_COLORS[1])
    np.testing.assert_array_equal(out[40, 53], red)
    np.testing.assert_array_equal(out[43, 50], green)
    assert not out[10:30].any() and not out[:, 70:].any()  # nothing far from the axes


@pytest.mark.parametrize("z", [0.0, -1.0])
def test_axes_of_an_object_behind_the_camera_are_not_drawn(z):
    out = draw_poses(_blank(), K, [_at(1, [0.0, 0.0, z])])
    assert not out.any()
