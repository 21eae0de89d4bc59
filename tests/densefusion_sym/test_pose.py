"""densefusion_sym.pose: composing, inverting and applying poses, quaternions, selection."""

from __future__ import annotations

import math

import pytest
import torch
from pytorch_kinematics.transforms import Transform3d, random_rotations

from densefusion_sym.pose import Pose, quaternion_rotation, select


def _random_poses(b: int, seed: int) -> Pose:
    g = torch.Generator().manual_seed(seed)
    return Pose(
        random_rotations(b, dtype=torch.float64),
        torch.randn(b, 3, generator=g, dtype=torch.float64),
    )


def _rot_z(angle: float) -> torch.Tensor:
    c, s = math.cos(angle), math.sin(angle)
    return torch.tensor([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]], dtype=torch.float64)


def test_refinement_composes_like_applying_both_transforms():
    g = torch.Generator().manual_seed(3)
    Re, Rr = random_rotations(2, dtype=torch.float64), random_rotations(2, dtype=torch.float64)
    te, tr = (torch.randn(2, 3, generator=g, dtype=torch.float64) for _ in range(2))
    x = torch.randn(2, 10, 3, generator=g, dtype=torch.float64)
    est, res = Pose(Re, te), Pose(Rr, tr)
    composed = est.compose(res)
    torch.testing.assert_close(composed.apply(x), est.apply(res.apply(x)))
    # the same with pytorch-kinematics' column-vector transforms
    m = torch.eye(4, dtype=torch.float64).repeat(2, 1, 1)
    m[:, :3, :3], m[:, :3, 3] = Re, te
    n = torch.eye(4, dtype=torch.float64).repeat(2, 1, 1)
    n[:, :3, :3], n[:, :3, 3] = Rr, tr
    torch.testing.assert_close(composed.R, (m @ n)[:, :3, :3])
    torch.testing.assert_close(composed.t, (m @ n)[:, :3, 3])
    pk = Transform3d(matrix=m @ n, dtype=torch.float64).transform_points(x)
    torch.testing.assert_close(composed.apply(x), pk)
    torch.testing.assert_close(est.inverse_apply(est.apply(x)), x)


def test_apply_known_answer():
    """90 degrees about z then 1 m along x: (1, 0, 0) -> (1, 1, 0), (0, 1, 0) -> (0, 0, 0)."""
    pose = Pose(_rot_z(math.pi / 2)[None], torch.tensor([[1.0, 0.0, 0.0]], dtype=torch.float64))
    x = torch.tensor([[[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 2.0]]], dtype=torch.float64)
    want = torch.tensor([[[1.0, 1.0, 0.0], [0.0, 0.0, 0.0], [1.0, 0.0, 2.0]]], dtype=torch.float64)
    torch.testing.assert_close(pose.apply(x), want)
    torch.testing.assert_close(pose.inverse_apply(want), x)


def test_composing_with_the_identity_changes_nothing():
    pose = _random_poses(3, 10)
    eye = Pose(torch.eye(3, dtype=torch.float64).expand(3, 3, 3), torch.zeros(3, 3).double())
    for composed in (pose.compose(eye), eye.compose(pose)):
        torch.testing.assert_close(composed.R, pose.R)
        torch.testing.assert_close(composed.t, pose.t)


def test_composing_with_the_inverse_gives_the_identity():
    """T @ T^-1 = I with T^-1 = (R^T, -R^T t)."""
    pose = _random_poses(4, 11)
    Rt = pose.R.transpose(-1, -2)
    inverse = Pose(Rt, -(Rt @ pose.t[..., None])[..., 0])
    for composed in (pose.compose(inverse), inverse.compose(pose)):
        torch.testing.assert_close(composed.R, torch.eye(3, dtype=torch.float64).expand(4, 3, 3))
        torch.testing.assert_close(composed.t, torch.zeros(4, 3, dtype=torch.float64))
    # inverse_apply is applying the inverse pose
    x = torch.randn(4, 6, 3, dtype=torch.float64)
    torch.testing.assert_close(pose.inverse_apply(x), inverse.apply(x))


def test_composition_is_associative():
    a, b, c = (_random_poses(2, s) for s in (12, 13, 14))
    left, right = a.compose(b).compose(c), a.compose(b.compose(c))
    torch.testing.assert_close(left.R, right.R)
    torch.testing.assert_close(left.t, right.t)


def test_quaternion_of_a_known_rotation_is_standardised():
    """90 degrees about z is (cos 45, 0, 0, sin 45); the other sign is flipped to w >= 0."""
    R = _rot_z(math.pi / 2)[None]
    half = math.sqrt(0.5)
    torch.testing.assert_close(
        Pose(R, torch.zeros(1, 3)).quaternion(),
        torch.tensor([[half, 0.0, 0.0, half]], dtype=torch.float64),
    )
    flipped = torch.tensor([[-half, 0.0, 0.0, -half]], dtype=torch.float64)
    torch.testing.assert_close(quaternion_rotation(flipped), R)


def test_quaternion_rotation_normalises_network_outputs():
    """An unnormalised (2, 0, 0, 0) is the identity; (1, 1, 0, 0) is 90 degrees about x."""
    q = torch.tensor([[2.0, 0.0, 0.0, 0.0], [1.0, 1.0, 0.0, 0.0]], dtype=torch.float64)
    R = quaternion_rotation(q)
    torch.testing.assert_close(R[0], torch.eye(3, dtype=torch.float64))
    rx = torch.tensor([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]], dtype=torch.float64)
    torch.testing.assert_close(R[1], rx)
    with pytest.raises(ValueError, match=r"quaternions must be \(\.\.\., 4\), got \(2, 3\)"):
        quaternion_rotation(torch.zeros(2, 3))


def test_quaternion_round_trip_of_random_rotations():
    pose = _random_poses(5, 15)
    q = pose.quaternion()
    assert (q[:, 0] >= 0).all()
    torch.testing.assert_close(quaternion_rotation(q), pose.R)


def test_select_takes_one_point_per_sample():
    x = torch.arange(2 * 4 * 3).reshape(2, 4, 3)
    got = select(x, torch.tensor([3, 1]))
    assert got.tolist() == [[9, 10, 11], [15, 16, 17]]
    assert select(x[..., 0], torch.tensor([0, 2])).tolist() == [0, 18]


def test_detach_keeps_the_values_and_drops_the_graph():
    R = torch.eye(3, requires_grad=True)[None]
    t = torch.ones(1, 3, requires_grad=True)
    d = Pose(R * 2, t * 3).detach()
    assert not d.R.requires_grad and not d.t.requires_grad
    torch.testing.assert_close(d.R, 2 * torch.eye(3)[None])
    torch.testing.assert_close(d.t, torch.full((1, 3), 3.0))


def test_pose_arithmetic_stays_float32_under_bfloat16_autocast():
    """Inside an autocast region the products run in the tensors' own float32, identical to
    outside it; a bfloat16 network quaternion is widened before becoming a matrix."""
    torch.manual_seed(3)
    pose = Pose(random_rotations(2), torch.randn(2, 3) * 0.1 + torch.tensor([0.0, 0.0, 0.8]))
    step = Pose(random_rotations(2), torch.randn(2, 3) * 0.01)
    points = torch.randn(2, 50, 3) * 0.05 + 0.8
    q = torch.randn(2, 4).bfloat16()
    plain = (pose.apply(points), pose.inverse_apply(points), pose.compose(step))
    with torch.autocast("cpu", dtype=torch.bfloat16):
        mixed = (pose.apply(points), pose.inverse_apply(points), pose.compose(step))
        R = quaternion_rotation(q)
    for a, b in ((plain[0], mixed[0]), (plain[1], mixed[1]), (plain[2].R, mixed[2].R)):
        assert b.dtype == torch.float32 and torch.equal(a, b)
    assert torch.equal(plain[2].t, mixed[2].t)
    assert R.dtype == torch.float32
    torch.testing.assert_close(R @ R.transpose(1, 2), torch.eye(3).expand(2, 3, 3))
