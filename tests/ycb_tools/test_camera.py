"""ycb_tools.camera: known answers of projection, back-projection, mask boxes and checks."""

from __future__ import annotations

import numpy as np
import pytest

from ycb_tools.camera import (
    backproject,
    check_intrinsics,
    implausible_depth,
    mask_box,
    pixel_rays,
    project,
)

K = np.array([[500.0, 0.0, 320.0], [0.0, 400.0, 240.0], [0.0, 0.0, 1.0]])


def test_project_known_answer():
    # u = fx x / z + cx = 500 * 0.05 + 320, v = fy y / z + cy = 400 * -0.025 + 240
    points = np.array([[0.1, -0.05, 2.0], [0.0, 0.0, 1.0]])
    np.testing.assert_allclose(project(points, K), [[345.0, 230.0], [320.0, 240.0]])


def test_backproject_known_answer():
    depth = np.zeros((480, 640))
    depth[230, 345] = 2.0
    depth[0, 0] = 0.5
    points = backproject(depth, K, np.array([230, 0]), np.array([345, 0]))
    # x = (u - cx) z / fx, y = (v - cy) z / fy: (0 - 320) 0.5 / 500, (0 - 240) 0.5 / 400
    np.testing.assert_allclose(points, [[0.1, -0.05, 2.0], [-0.32, -0.3, 0.5]])
    np.testing.assert_allclose(pixel_rays(np.array([240]), np.array([320]), K), [[0, 0, 1]])


def test_skewed_intrinsics_round_trip():
    """project and backproject invert each other when K has a skew term."""
    skewed = K.copy()
    skewed[0, 1] = 3.0
    rng = np.random.default_rng(0)
    rows, cols = rng.integers(0, 480, 50), rng.integers(0, 640, 50)
    depth = rng.uniform(0.4, 2.0, (480, 640))
    points = backproject(depth, skewed, rows, cols)
    np.testing.assert_allclose(project(points, skewed), np.stack([cols, rows], 1), atol=1e-9)
    np.testing.assert_allclose(points[:, 2], depth[rows, cols])


def test_mask_box_is_inclusive_exclusive():
    mask = np.zeros((10, 12), dtype=bool)
    mask[3:6, 2:8] = True
    mask[4, 9] = True
    assert mask_box(mask) == (3, 6, 2, 10)


def test_mask_box_of_an_empty_mask_is_none():
    assert mask_box(np.zeros((4, 4), dtype=bool)) is None


def test_mask_box_of_one_corner_pixel():
    one = np.zeros((4, 4), dtype=bool)
    one[3, 0] = True
    assert mask_box(one) == (3, 4, 0, 1)


def _depth_08() -> np.ndarray:
    depth = np.zeros((4, 4))
    depth[1:3, 1:3] = 0.8
    return depth


def test_depth_0_everywhere_is_implausible():
    assert implausible_depth(np.zeros((4, 4))) == "depth is 0 everywhere (no valid pixel)"


def test_metres_are_plausible():
    assert implausible_depth(_depth_08()) is None


def test_millimetres_are_implausible():
    problem = implausible_depth(_depth_08() * 1000)
    assert problem == (
        "median valid depth 800 m is implausible (expected 0.05 to 20 m): millimetres or raw "
        "sensor units?"
    )


def test_kilometres_are_implausible():
    assert "implausible" in implausible_depth(_depth_08() / 1000)
    assert implausible_depth(_depth_08() / 1000).endswith("too small?")


def test_depth_plausibility_inside_a_mask():
    mask = np.zeros((4, 4), dtype=bool)
    mask[0, 0] = True
    assert implausible_depth(_depth_08(), mask) == (
        "depth is 0 everywhere inside the mask (no valid pixel)"
    )


@pytest.mark.parametrize(
    ("bad", "message"),
    [
        (np.eye(2), "3x3"),
        (np.full((3, 3), np.nan), "non-finite"),
        (np.diag([-1.0, 1.0, 1.0]), "positive focal"),
        (np.array([[1.0, 0, 0], [0, 1, 0], [0, 0, 2]]), "last row"),
    ],
)
def test_check_intrinsics_names_the_problem(bad, message):
    with pytest.raises(ValueError, match=message):
        check_intrinsics(bad, "K")


def test_check_intrinsics_returns_float64():
    checked = check_intrinsics(K.tolist())
    assert checked.dtype == np.float64
    np.testing.assert_array_equal(checked, K)


def test_check_intrinsics_names_the_argument():
    with pytest.raises(ValueError, match=r"^intrinsics needs positive focal lengths"):
        check_intrinsics(np.diag([0.0, 1.0, 1.0]), "intrinsics")
