"""The GT pose and K of each frame explain its label mask and depth (real and written frames)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from ycb_tools import registry
from ycb_tools.meshes import load_model_mesh
from ycb_tools.reader import YCBVideo
from ycb_tools.reprojection import agreement
from ycb_tools.writer import write_frame

NAMES = ["data/0000/000001", "data/0000/000002", "data_syn/000000"]
MIN_INSIDE = 0.95
MAX_MEDIAN_DEPTH = 0.005  # metres
MIN_MASK_PIXELS = 500  # objects hidden almost entirely say little about the pose


@pytest.fixture(scope="module")
def roots(ycb_sample_root: Path, tmp_path_factory) -> dict[str, Path]:
    written = tmp_path_factory.mktemp("written")
    source = YCBVideo(ycb_sample_root)
    for name in NAMES:
        write_frame(written, source.frame(name))
    return {"real files": ycb_sample_root, "written by the project": written}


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


def test_wrong_pose_is_detected(ycb_sample_root: Path):
    """The same check fails for a pose 2 cm off, so the passing cases mean something."""
    frame = YCBVideo(ycb_sample_root).frame(NAMES[0])
    mesh = load_model_mesh("025_mug")
    frame.poses[14] = frame.poses[14].copy()
    frame.poses[14][:, 3] += np.array([0.02, 0.0, 0.0])
    shifted = agreement(frame, 14, mesh, max_depth_pixels=400)
    assert shifted.inside_fraction < MIN_INSIDE
    frame = YCBVideo(ycb_sample_root).frame(NAMES[0])
    frame.poses[14] = frame.poses[14].copy()
    frame.poses[14][2, 3] += 0.02
    deeper = agreement(frame, 14, mesh, max_depth_pixels=400)
    assert deeper.depth_median_abs > MAX_MEDIAN_DEPTH
