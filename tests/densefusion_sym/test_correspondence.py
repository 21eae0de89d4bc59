"""The least-squares pose from model coordinates and the proper symmetry groups."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from pytorch_kinematics.transforms import random_rotations

from densefusion_sym.correspondence import (
    CONTINUOUS_STEPS,
    symmetric_coordinate_errors,
    symmetry_group,
    weighted_kabsch,
)
from ycb_tools import registry


def test_kabsch_recovers_a_batch_of_poses_and_ignores_zero_weight_outliers():
    torch.manual_seed(0)
    R = random_rotations(5, dtype=torch.float64)
    t = torch.randn(5, 3, dtype=torch.float64)
    x = torch.randn(5, 40, 3, dtype=torch.float64) * 0.1
    y = x @ R.transpose(-1, -2) + t[:, None]
    w = torch.ones(5, 40, dtype=torch.float64)
    y[:, :8] += 0.5  # outliers, weight 0
    w[:, :8] = 0
    R_fit, t_fit = weighted_kabsch(x, y, w)
    torch.testing.assert_close(R_fit, R, atol=1e-9, rtol=0)
    torch.testing.assert_close(t_fit, t, atol=1e-9, rtol=0)
    assert torch.allclose(torch.linalg.det(R_fit), torch.ones(5, dtype=torch.float64))


def test_kabsch_returns_a_rotation_for_mirrored_coordinates():
    x = torch.randn(1, 30, 3, dtype=torch.float64)
    y = x * torch.tensor([1.0, 1.0, -1.0], dtype=torch.float64)  # a reflection: no rotation fits
    R, _ = weighted_kabsch(x, y, torch.ones(1, 30, dtype=torch.float64))
    assert float(torch.linalg.det(R)) == pytest.approx(1.0)


def test_kabsch_gradients_are_finite():
    torch.manual_seed(1)
    x = torch.randn(2, 20, 3, requires_grad=True)
    R, t = weighted_kabsch(x, torch.randn(2, 20, 3), torch.rand(2, 20))
    (R.sum() + t.sum()).backward()
    assert torch.isfinite(x.grad).all()


def _group(name: str) -> np.ndarray:
    s = registry.symmetries(name)
    return symmetry_group(
        s.reflection_points, s.reflection_normals, s.rotation_points, s.rotation_axes,
        s.rotation_orders,
    )  # fmt: skip


def test_groups_of_the_symmetric_ycb_classes():
    """A box of three planes: the identity and three half turns; two planes: one half turn;
    the bowl's continuous axis: CONTINUOUS_STEPS turns; no symmetry: the identity."""
    sizes = {n: len(_group(n)) for n in ("036_wood_block", "051_large_clamp", "024_bowl")}
    assert sizes == {"036_wood_block": 4, "051_large_clamp": 2, "024_bowl": CONTINUOUS_STEPS}
    np.testing.assert_array_equal(_group("035_power_drill"), np.eye(4)[None])
    for g in _group("036_wood_block"):
        assert np.linalg.det(g[:3, :3]) == pytest.approx(1.0)
    np.testing.assert_array_equal(_group("036_wood_block")[0], np.eye(4))


@pytest.mark.parametrize("name", ["036_wood_block", "061_foam_brick", "024_bowl"])
def test_group_elements_map_the_model_onto_itself(name: str, ycb_sample_root):
    """Every element moves the object's YCB-Video points onto its own points (within a few
    millimetres, the annotations' residual): the group is made of the object's symmetries."""
    from scipy.spatial import cKDTree

    path = ycb_sample_root / "models" / name / "points.xyz"
    if not path.is_file():
        pytest.skip(f"{path} is absent")
    points = np.loadtxt(path)
    tree = cKDTree(points)
    for g in _group(name):
        moved = points @ g[:3, :3].T + g[:3, 3]
        assert np.median(tree.query(moved)[0]) < 0.004


def test_symmetric_error_takes_the_best_element_per_sample():
    x = torch.randn(2, 10, 3)
    flip = torch.diag(torch.tensor([-1.0, -1.0, 1.0, 1.0]))  # a half turn about z
    group = torch.stack([torch.eye(4), flip])[None].expand(2, 2, 4, 4)
    valid = torch.tensor([[True, True], [True, False]])
    coords = x @ flip[:3, :3].T  # both samples predict the turned coordinates
    err = symmetric_coordinate_errors(coords, x, group, valid)
    assert float(err[0].max()) < 1e-6  # the half turn is allowed for sample 0
    torch.testing.assert_close(err[1], torch.linalg.vector_norm(coords[1] - x[1], dim=-1))
