"""densefusion_sym.symfeatures: the summary of SymmetryNet's predictions and its frames."""

from __future__ import annotations

import torch
from pytorch_kinematics.transforms import random_rotations

from densefusion_sym.symfeatures import (
    LENGTH_UNIT,
    SymmetrySummary,
    point_features,
    summarize,
    summary_size,
)
from symmetrynet.model import SymmetryNet

SYM_INPUT = summary_size(3, 1, 10)


def test_summary_in_frame_matches_rotating_the_inputs(net_inputs, small_sym):
    """Summarising and then changing frame equals summarising the rotated predictions."""
    torch.manual_seed(5)
    net = SymmetryNet(small_sym).eval()
    img, points, choose = net_inputs(2, 30)
    with torch.no_grad():
        pred = net(img, points, choose, matches=False)
    s = summarize(points, pred)
    assert s.vector().shape == (2, SYM_INPUT)
    R = random_rotations(2)
    rotated = s.in_frame(R)
    # directions d -> R^T d: the top eigenvector of outer follows
    for b in range(2):
        top = torch.linalg.eigh(s.outer[b, 0]).eigenvectors[:, -1]
        top_r = torch.linalg.eigh(rotated.outer[b, 0]).eigenvectors[:, -1]
        assert abs(float(top_r @ (R[b].T @ top))) > 1 - 1e-4
    torch.testing.assert_close(rotated.point.norm(dim=-1), s.point.norm(dim=-1))


def test_summary_size_known_answers():
    """(reflection + rotation slots) x (confidence 1 + outer 9 + point 3 + R orders)."""
    assert SYM_INPUT == 4 * 23 == 92
    assert summary_size(2, 1, 4) == 3 * 17
    assert summary_size(0, 0, 10) == 0


def _summary() -> SymmetrySummary:
    """One sample, two slots: a reflection with normal x, a rotation about z of order 2."""
    outer = torch.zeros(1, 2, 3, 3)
    outer[0, 0, 0, 0] = 0.8
    outer[0, 1, 2, 2] = 0.5
    order = torch.zeros(1, 2, 3)
    order[0, 1] = torch.tensor([1.0, 0.0, 0.0])
    return SymmetrySummary(
        confidence=torch.tensor([[0.8, 0.5]]),
        outer=outer,
        point=torch.tensor([[[0.01, 0.0, 0.0], [0.0, 0.02, 0.0]]]),
        order=order,
    )


def test_vector_layout_per_slot():
    s = _summary()
    v = s.vector()
    assert v.shape == (1, 2 * (1 + 9 + 3 + 3))
    slot0, slot1 = v[0, :16], v[0, 16:]
    torch.testing.assert_close(slot0[0], torch.tensor(0.8))
    torch.testing.assert_close(slot0[1:10], s.outer[0, 0].reshape(9))
    torch.testing.assert_close(slot0[10:13], torch.tensor([0.01 / LENGTH_UNIT, 0.0, 0.0]))
    torch.testing.assert_close(slot0[13:], torch.zeros(3))
    torch.testing.assert_close(slot1[10:13], torch.tensor([0.0, 0.02 / LENGTH_UNIT, 0.0]))
    torch.testing.assert_close(slot1[13:], torch.tensor([1.0, 0.0, 0.0]))


def test_in_frame_rotates_directions_and_points_only():
    """A frame turned 90 degrees about z (its x axis is the camera's y): the normal x becomes
    R^T x = (0, -1, 0), so outer xx -> yy; confidence and orders are kept."""
    s = _summary()
    R = torch.tensor([[[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]])
    r = s.in_frame(R)
    want_outer = torch.zeros(3, 3)
    want_outer[1, 1] = 0.8
    torch.testing.assert_close(r.outer[0, 0], want_outer)
    torch.testing.assert_close(r.outer[0, 1], s.outer[0, 1])  # the z axis is unmoved
    torch.testing.assert_close(r.point[0, 0], torch.tensor([0.0, -0.01, 0.0]))
    torch.testing.assert_close(r.point[0, 1], torch.tensor([0.02, 0.0, 0.0]))
    assert torch.equal(r.confidence, s.confidence) and torch.equal(r.order, s.order)
    same = s.in_frame(torch.eye(3)[None])
    torch.testing.assert_close(same.vector(), s.vector())


def test_summary_is_differentiable_in_the_predictions(net_inputs, small_sym):
    torch.manual_seed(9)
    net = SymmetryNet(small_sym).train()
    img, points, choose = net_inputs(2, 20)
    pred = net(img, points, choose, matches=False)
    summarize(points, pred).vector().sum().backward()
    grads = [p.grad for p in net.parameters() if p.grad is not None]
    assert grads and sum(float(g.abs().sum()) for g in grads) > 0


def _predictions(net_inputs, small_sym, seed: int = 5):
    torch.manual_seed(seed)
    net = SymmetryNet(small_sym).eval()
    img, points, choose = net_inputs(2, 30)
    with torch.no_grad():
        return points, net(img, points, choose, matches=False)


def test_point_features_are_what_the_summary_averages(net_inputs, small_sym):
    """The summary is the confidence-weighted mean of the per-point features (feet from the
    centroid), the mean confidence and the weighted orders."""
    points, pred = _predictions(net_inputs, small_sym)
    f = point_features(pred)
    s = summarize(points, pred)
    w = f.confidence / f.confidence.sum(dim=1, keepdim=True)  # (B, N, S)
    torch.testing.assert_close(s.confidence, f.confidence.mean(dim=1))
    torch.testing.assert_close(s.outer, (f.outer * w[..., None, None]).sum(dim=1))
    feet = points[:, :, None] - points.mean(dim=1)[:, None, None] + f.offset
    torch.testing.assert_close(s.point, (feet * w[..., None]).sum(dim=1))
    torch.testing.assert_close(s.vector(), summarize(points, pred, f).vector())
    assert f.vector().shape == (2, 30, SYM_INPUT)
    torch.testing.assert_close(f.vector()[..., 10:13], f.offset[:, :, 0] / LENGTH_UNIT)


def test_point_features_in_frame_rotate_directions_and_offsets(net_inputs, small_sym):
    """In the frame of R: n n^T -> R^T n n^T R (its unit normal n -> R^T n), offsets -> R^T
    offset; confidences and orders are frame-free."""
    points, pred = _predictions(net_inputs, small_sym, seed=8)
    f = point_features(pred)
    R = random_rotations(2)
    g = f.in_frame(R)
    n = pred.ref_normal[:, :, 1]  # (B, N, 3) of slot 1
    n_local = torch.einsum("bji,bnj->bni", R, n)
    torch.testing.assert_close(g.outer[:, :, 1], n_local[..., :, None] * n_local[..., None, :])
    off = torch.einsum("bji,bnj->bni", R, f.offset[:, :, 0])
    torch.testing.assert_close(g.offset[:, :, 0], off)
    assert torch.equal(g.confidence, f.confidence) and torch.equal(g.order, f.order)
    back = g.in_frame(R.transpose(1, 2))
    torch.testing.assert_close(back.outer, f.outer, atol=1e-6, rtol=0)


def test_point_offsets_are_bounded_and_short_ones_kept(net_inputs, small_sym):
    """A foot predicted far off (a stray point's) is shortened to MAX_OFFSET, direction kept;
    offsets within the bound are the network's own."""
    import dataclasses

    from densefusion_sym.symfeatures import MAX_OFFSET

    torch.manual_seed(6)
    net = SymmetryNet(small_sym).eval()
    img, points, choose = net_inputs(1, 20)
    with torch.no_grad():
        pred = net(img, points, choose, matches=False)
    foot = torch.zeros_like(pred.ref_foot)
    foot[0, 0, 0] = torch.tensor([3.0, 4.0, 0.0])  # 5 m
    foot[0, 1, 0] = torch.tensor([0.03, 0.04, 0.0])  # 5 cm
    f = point_features(dataclasses.replace(pred, ref_foot=foot))
    torch.testing.assert_close(f.offset[0, 0, 0], torch.tensor([0.6, 0.8, 0.0]) * MAX_OFFSET)
    torch.testing.assert_close(f.offset[0, 1, 0], torch.tensor([0.03, 0.04, 0.0]))
