"""ycb_tools.reprojection: the GT pose and K of each frame explain its label mask and depth."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import trimesh

from ycb_tools import registry
from ycb_tools.camera import mask_box
from ycb_tools.meshes import load_model_mesh
from ycb_tools.reader import YCBVideo
from ycb_tools.reprojection import Agreement, agreement, ray_depth, silhouette

NAMES = ["data/0000/000001", "data/0000/000002", "data_syn/000000"]
MIN_INSIDE = 0.95
MAX_MEDIAN_DEPTH = 0.005  # metres
MIN_MASK_PIXELS = 500  # objects hidden almost entirely say little about the pose


@pytest.fixture(scope="module")
def roots(ycb_sample_root: Path, written_root: Path) -> dict[str, Path]:
    return {"real files": ycb_sample_root, "written by the project": written_root}


# every object of a real frame and of the synthetic frame (its soup can shows 45 pixels)
OBJECTS = [(NAMES[0], c) for c in (8, 14, 21)] + [(NAMES[2], c) for c in (20, 6, 2, 16, 8)]


@pytest.mark.parametrize("which", ["real files", "written by the project"])
@pytest.mark.parametrize(("name", "class_id"), OBJECTS)
def test_gt_pose_explains_mask_and_depth(roots, which: str, name: str, class_id: int):
    frame = YCBVideo(roots[which]).frame(name)
    mesh = load_model_mesh(registry.class_name(class_id))
    result = agreement(frame, class_id, mesh, max_depth_pixels=400)
    assert result.mask_pixels >= MIN_MASK_PIXELS
    assert result.inside_fraction >= MIN_INSIDE
    assert result.depth_hits >= 0.95 * result.depth_pixels
    assert result.depth_median_abs < MAX_MEDIAN_DEPTH


def _moved(ycb_sample_root: Path, shift) -> Agreement:
    """The mug (class 14) of frame 000001 checked with its GT pose moved by ``shift``."""
    frame = YCBVideo(ycb_sample_root).frame(NAMES[0])
    frame.poses[14] = frame.poses[14].copy()
    frame.poses[14][:, 3] += np.asarray(shift)
    return agreement(frame, 14, load_model_mesh("025_mug"), max_depth_pixels=400)


def test_pose_2_cm_aside_is_detected(ycb_sample_root: Path):
    """The same check fails for a pose 2 cm off, so the passing cases mean something."""
    assert _moved(ycb_sample_root, [0.02, 0.0, 0.0]).inside_fraction < MIN_INSIDE


def test_pose_2_cm_deeper_is_detected(ycb_sample_root: Path):
    assert _moved(ycb_sample_root, [0.0, 0.0, 0.02]).depth_median_abs > MAX_MEDIAN_DEPTH


# a 20 cm square 2 m in front of a camera with f = 100 px, principal point (10, 10): it spans
# u, v = 100 * (+-0.1) / 2 + 10 = 5 to 15
SMALL_K = np.array([[100.0, 0.0, 10.0], [0.0, 100.0, 10.0], [0.0, 0.0, 1.0]])
SQUARE = np.array([[-0.1, -0.1, 2.0], [0.1, -0.1, 2.0], [0.1, 0.1, 2.0], [-0.1, 0.1, 2.0]])
SQUARE_FACES = np.array([[0, 1, 2], [0, 2, 3]])


def test_silhouette_of_a_square_known_answer():
    mask = silhouette(SQUARE, SQUARE_FACES, SMALL_K, (21, 21))
    assert mask.dtype == bool and mask.shape == (21, 21)
    assert mask_box(mask) == (5, 16, 5, 16) and mask.sum() == 11 * 11


def test_ray_depth_of_a_square_known_answer():
    mesh = trimesh.Trimesh(SQUARE, SQUARE_FACES, process=False)
    z = ray_depth(mesh, np.array([10, 0, 10, 3]), np.array([10, 0, 14, 12]), SMALL_K)
    np.testing.assert_array_equal(z, [2.0, np.nan, 2.0, np.nan])  # NaN: the ray misses
