"""Depth refinement by trimmed ICP: recovery of known poses, outliers, batching, settings."""

import math

import numpy as np
import pytest
import torch
from pytorch_kinematics.transforms import axis_angle_to_quaternion, quaternion_to_matrix
from scipy.spatial import cKDTree

from densefusion_sym.icp import (
    ICPConfig,
    icp_refine,
    inlier_distance,
    inlier_fraction,
    nearest,
    restart_poses,
)
from ycb_tools.meshes import model_surface_points

DRILL = 15  # 035_power_drill: no symmetry, so ICP has one answer


def axis_angle_to_matrix(v: torch.Tensor) -> torch.Tensor:
    return quaternion_to_matrix(axis_angle_to_quaternion(v))


def _rotation_deg(A: torch.Tensor, B: torch.Tensor) -> torch.Tensor:
    cos = ((A.transpose(-1, -2) @ B).diagonal(dim1=-2, dim2=-1).sum(-1) - 1) / 2
    return torch.rad2deg(torch.arccos(cos.clamp(-1, 1)))


def _scene(batch: int, seed: int = 0, degrees: float = 10.0):
    """GT poses, perturbed starts (``degrees``, 2 cm) and the visible half of a second surface
    sample of the drill, with 1 mm depth noise: (R_gt, t_gt, R0, t0, observed, model).
    The model is sampled densely (3000 points, 4 mm apart): point-to-point ICP is no more
    accurate than the model's sampling."""
    g = torch.Generator().manual_seed(seed)
    model = torch.from_numpy(np.array(model_surface_points(DRILL, 3000, seed=0)))
    other = torch.from_numpy(np.array(model_surface_points(DRILL, 1000, seed=1)))
    axes = torch.nn.functional.normalize(torch.randn(batch, 3, generator=g), dim=1)
    R_gt = axis_angle_to_matrix(axes * torch.rand(batch, 1, generator=g) * math.pi)
    t_gt = torch.tensor([0.0, 0.0, 0.8]) + 0.1 * torch.randn(batch, 3, generator=g)
    cam = other @ R_gt.transpose(1, 2) + t_gt[:, None]  # (B, M, 3)
    observed = []
    for b in range(batch):  # the half facing the camera (smaller depth), 400 points of it
        front = cam[b][cam[b, :, 2] < cam[b, :, 2].median()][:400]
        observed.append(front + 0.001 * torch.randn(front.shape, generator=g))
    observed = torch.stack(observed)
    perturb = torch.nn.functional.normalize(torch.randn(batch, 3, generator=g), dim=1)
    R0 = axis_angle_to_matrix(perturb * math.radians(degrees)) @ R_gt
    shift = torch.nn.functional.normalize(torch.randn(batch, 3, generator=g), dim=1)
    t0 = t_gt + 0.02 * shift
    return R_gt, t_gt, R0, t0, observed, model.expand(batch, -1, -1)


def test_icp_recovers_perturbed_poses_of_a_batch():
    R_gt, t_gt, R0, t0, observed, model = _scene(4)
    assert (_rotation_deg(R0, R_gt) > 9.9).all()
    R, t = icp_refine(R0, t0, observed, model, ICPConfig())
    assert (_rotation_deg(R, R_gt) < 1.5).all(), _rotation_deg(R, R_gt)
    assert ((t - t_gt).norm(dim=1) < 0.002).all(), (t - t_gt).norm(dim=1)
    assert torch.allclose(R @ R.transpose(1, 2), torch.eye(3).expand(4, 3, 3), atol=1e-5)
    # one object at a time gives the same poses
    for b in range(4):
        Rb, tb = icp_refine(R0[b : b + 1], t0[b : b + 1], observed[b : b + 1],
                            model[b : b + 1], ICPConfig())  # fmt: skip
        assert torch.allclose(Rb[0], R[b], atol=1e-4) and torch.allclose(tb[0], t[b], atol=1e-5)


def test_far_outliers_in_the_mask_do_not_pull_the_pose():
    """A fifth of the points 15-20 cm behind the object's front (background in the mask)."""
    R_gt, t_gt, R0, t0, observed, model = _scene(2, seed=1)
    g = torch.Generator().manual_seed(2)
    behind = torch.tensor([0, 0, 0.15]) + 0.05 * torch.rand(2, 100, 3, generator=g)
    far = observed[:, :100] + behind
    noisy = torch.cat([observed, far], dim=1)
    R, t = icp_refine(R0, t0, noisy, model, ICPConfig())
    assert (_rotation_deg(R, R_gt) < 2).all() and ((t - t_gt).norm(dim=1) < 0.003).all()
    # without trimming (an inlier distance no pair exceeds) the outliers drag it away
    loose = ICPConfig(start_distance=10.0, end_distance=10.0)
    R_l, t_l = icp_refine(R0, t0, noisy, model, loose)
    assert ((t_l - t_gt).norm(dim=1) > 0.005).all(), (t_l - t_gt).norm(dim=1)


def test_nearest_is_the_brute_force_nearest_model_point():
    g = torch.Generator().manual_seed(0)
    model, points = (
        torch.rand(2, 300, 3, generator=g) * 0.1,
        torch.rand(2, 64, 3, generator=g) * 0.1,
    )
    dist, matched = nearest(points, model)
    all_dist = (points[:, :, None] - model[:, None]).norm(dim=3)
    brute, index = all_dist.min(dim=2)
    assert (dist - brute).abs().max() < 1e-6
    assert torch.equal(matched, torch.gather(model, 1, index[..., None].expand(-1, -1, 3)))


def test_icp_with_k_d_trees_gives_the_distance_matrix_poses():
    R_gt, t_gt, R0, t0, observed, model = _scene(3, seed=5)
    trees = [cKDTree(m.numpy()) for m in model]
    R, t = icp_refine(R0, t0, observed, model, ICPConfig())
    R_k, t_k = icp_refine(R0, t0, observed, model, ICPConfig(), trees)
    assert R_k.dtype == R.dtype == torch.float32
    assert (_rotation_deg(R_k, R) < 0.1).all() and ((t_k - t).norm(dim=1) < 1e-4).all()


def test_an_object_without_enough_inliers_keeps_its_pose():
    R_gt, t_gt, R0, t0, observed, model = _scene(2, seed=3)
    t0 = t0.clone()
    t0[1] += torch.tensor([0.5, 0.0, 0.0])  # half a metre off: no pair within 4 cm
    R, t = icp_refine(R0, t0, observed, model, ICPConfig())
    assert torch.equal(R[1], R0[1]) and torch.equal(t[1], t0[1])
    assert _rotation_deg(R[:1], R_gt[:1]).item() < 1.5


def test_zero_iterations_is_the_identity_and_inputs_are_not_changed():
    _, _, R0, t0, observed, model = _scene(2)
    before = R0.clone(), t0.clone()
    R, t = icp_refine(R0, t0, observed, model, ICPConfig(iterations=0))
    assert torch.equal(R, R0) and torch.equal(t, t0)
    icp_refine(R0, t0, observed, model, ICPConfig())
    assert torch.equal(R0, before[0]) and torch.equal(t0, before[1])


def test_float64_in_float64_out_and_no_gradient():
    _, _, R0, t0, observed, model = _scene(1)
    R0 = R0.double().requires_grad_()
    R, t = icp_refine(R0, t0.double(), observed.double(), model.double(), ICPConfig())
    assert R.dtype == t.dtype == torch.float64 and not R.requires_grad


def test_inlier_distance_shrinks_linearly():
    cfg = ICPConfig(iterations=5, start_distance=0.05, end_distance=0.01)
    assert [round(inlier_distance(cfg, i), 6) for i in range(5)] == [0.05, 0.04, 0.03, 0.02, 0.01]
    assert inlier_distance(ICPConfig(iterations=1, start_distance=0.03), 0) == 0.03


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"iterations": -1}, "iterations must be >= 0"),
        ({"start_distance": 0.0}, "start_distance must be > 0"),
        ({"end_distance": float("inf")}, "end_distance must be > 0"),
        ({"min_inliers": 2}, "min_inliers must be >= 3"),
        ({"model_points": 0}, "model_points must be >= 3"),
        ({"restart_fit": 1.5}, r"restart_fit must be in \[0, 1\]"),
        ({"restart_angle": 0.0}, r"restart_angle must be in \(0, 180\]"),
        ({"restart_screen": 0}, "restart_screen must be >= 1"),
    ],
)
def test_bad_settings_are_refused_by_name(kwargs, match):
    with pytest.raises(ValueError, match=match):
        ICPConfig(**kwargs)


# ------------------------------------------------------------------ restarts


def test_restart_poses_turn_about_the_camera_axes_through_the_model_centre():
    _, _, R0, t0, _, model = _scene(2)
    R_s, t_s = restart_poses(R0, t0, model, 30.0)
    assert R_s.shape == (2, 6, 3, 3) and t_s.shape == (2, 6, 3)
    centre = model.mean(dim=1)
    before = (R0 @ centre[..., None])[..., 0] + t0
    after = (R_s @ centre[:, None, :, None])[..., 0] + t_s
    torch.testing.assert_close(after, before[:, None].expand(-1, 6, -1), atol=1e-6, rtol=0)
    turns = R_s @ R0[:, None].transpose(-1, -2)  # camera-frame turns
    angles = _rotation_deg(turns, torch.eye(3).expand(2, 6, 3, 3))
    torch.testing.assert_close(angles, torch.full_like(angles, 30.0), atol=1e-3, rtol=0)
    # about x, y, z, each way: the turns' axes are the camera's
    axes = torch.stack([turns[..., 2, 1] - turns[..., 1, 2], turns[..., 0, 2] - turns[..., 2, 0],
                        turns[..., 1, 0] - turns[..., 0, 1]], dim=-1)  # fmt: skip
    expected = torch.cat([torch.eye(3), -torch.eye(3)]).to(R0.dtype)
    order = torch.tensor([0, 3, 1, 4, 2, 5])
    torch.testing.assert_close(torch.sign(axes.round(decimals=3))[0], expected[order])


def test_inlier_fraction_counts_the_observed_points_near_the_model():
    R_gt, t_gt, _, _, observed, model = _scene(2)
    fit = inlier_fraction(R_gt, t_gt, observed, model, 0.01)
    torch.testing.assert_close(fit, torch.ones(2, dtype=fit.dtype))
    moved = observed.clone()
    moved[:, :100] += torch.tensor([0.0, 0.0, 0.5])  # 100 of 400 points half a metre off
    fit = inlier_fraction(R_gt, t_gt, moved, model, 0.01)
    trees = [cKDTree(m.numpy()) for m in model]
    torch.testing.assert_close(fit, torch.full((2,), 0.75, dtype=fit.dtype))
    torch.testing.assert_close(inlier_fraction(R_gt, t_gt, moved, model, 0.01, trees), fit)


def test_restarts_recover_starts_that_converge_to_a_wrong_fit():
    """Starts 60 degrees and 2 cm off the drill: of 32, ICP alone ends 11 more than 5 degrees
    off (its fits of the observed points down to 0.64), with restarts 8 (measured); no object
    ends worse, and the k-d trees give the same poses."""
    R_gt, t_gt, R0, t0, observed, model = _scene(32, degrees=60.0)
    alone = icp_refine(R0, t0, observed, model, ICPConfig(restart_fit=0.0))[0]
    R, t = icp_refine(R0, t0, observed, model, ICPConfig())
    failed_alone = int((_rotation_deg(alone, R_gt) > 5).sum())
    failed = int((_rotation_deg(R, R_gt) > 5).sum())
    assert failed_alone >= 10 and failed <= failed_alone - 3, (failed_alone, failed)
    assert (_rotation_deg(R, R_gt) <= _rotation_deg(alone, R_gt) + 1.0).all()
    trees = [cKDTree(model[0].numpy())] * 32
    R_k, _ = icp_refine(R0, t0, observed, model, ICPConfig(), trees)
    assert (_rotation_deg(R_k, R) < 1.0).float().mean() >= 0.9
