"""densefusion_sym.loss: ADD / ADD-S point distances, the estimator loss and the refiner's."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from pytorch_kinematics.transforms import random_rotations

from densefusion_sym import loss as loss_module
from densefusion_sym.loss import point_distances, pose_distance, pose_loss
from densefusion_sym.pose import Pose


def _brute_force(R, t, model, target, symmetric):
    out = np.zeros(R.shape[:2])
    for b in range(R.shape[0]):
        for p in range(R.shape[1]):
            posed = model[b] @ R[b, p].T + t[b, p]
            if symmetric[b]:
                d = [min(np.linalg.norm(x - y) for y in target[b]) for x in posed]
            else:
                d = [np.linalg.norm(x - y) for x, y in zip(posed, target[b], strict=True)]
            out[b, p] = np.mean(d)
    return out


def _random_case(seed: int = 1):
    g = torch.Generator().manual_seed(seed)
    b, p, m = 3, 4, 30
    R = random_rotations(b * p, dtype=torch.float64).reshape(b, p, 3, 3)
    t = torch.randn(b, p, 3, generator=g, dtype=torch.float64) * 0.02
    model = torch.randn(b, m, 3, generator=g, dtype=torch.float64) * 0.05
    Rg = random_rotations(b, dtype=torch.float64)
    target = model @ Rg.transpose(1, 2) + 0.01
    return R, t, model, target, torch.tensor([True, False, True])


def test_point_distances_equal_brute_force():
    R, t, model, target, symmetric = _random_case()
    got = point_distances(R, t, model, target, symmetric)
    want = _brute_force(R.numpy(), t.numpy(), model.numpy(), target.numpy(), symmetric.numpy())
    np.testing.assert_allclose(got.numpy(), want, rtol=1e-10, atol=1e-12)
    assert (got[~symmetric] >= 0).all()


def test_the_tree_and_the_brute_force_find_the_same_neighbours(monkeypatch):
    """The k-d tree (CPU) and torch.cdist (other devices) agree, and the brute force does not
    depend on its chunk size."""
    g = torch.Generator().manual_seed(7)
    target = torch.randn(200, 3, generator=g) * 0.05
    pred = target[None] + torch.randn(40, 200, 3, generator=g) * 0.02
    by_tree = loss_module.nearest_by_tree(pred, target)
    assert by_tree.dtype == torch.int64 and by_tree.shape == (40, 200)
    assert torch.equal(by_tree, loss_module.nearest_by_cdist(pred, target))
    monkeypatch.setattr(loss_module, "CDIST_BLOCK", 1)
    assert torch.equal(by_tree, loss_module.nearest_by_cdist(pred, target))


def test_add_of_a_pure_translation_error_is_its_length():
    model = torch.randn(1, 25, 3, dtype=torch.float64) * 0.05
    offset = torch.tensor([0.03, -0.04, 0.0], dtype=torch.float64)  # 5 cm
    pose = Pose(torch.eye(3, dtype=torch.float64)[None], offset[None])
    d = pose_distance(pose, model, model.clone(), torch.tensor([False]))
    assert d.shape == (1,) and float(d[0]) == pytest.approx(0.05, rel=1e-12)


def test_add_s_loss_is_invariant_to_a_true_symmetry():
    """A GT rotated by a symmetry of the model (pi about z for a point set closed under it)
    leaves ADD-S unchanged and changes ADD."""
    g = torch.Generator().manual_seed(2)
    half = torch.randn(40, 3, generator=g, dtype=torch.float64) * torch.tensor([0.05, 0.03, 0.08])
    flip = torch.diag(torch.tensor([-1.0, -1.0, 1.0], dtype=torch.float64))  # pi about z
    model = torch.cat([half, half @ flip.T])[None]
    Rg = random_rotations(1, dtype=torch.float64)
    tg = torch.tensor([[0.1, -0.05, 0.9]], dtype=torch.float64)
    target = Pose(Rg, tg).apply(model)
    target_sym = Pose(Rg @ flip, tg).apply(model)
    R = random_rotations(5, dtype=torch.float64)[None]
    t = tg[:, None] + torch.randn(1, 5, 3, generator=g, dtype=torch.float64) * 0.01
    sym, asym = torch.tensor([True]), torch.tensor([False])
    torch.testing.assert_close(
        point_distances(R, t, model, target, sym), point_distances(R, t, model, target_sym, sym)
    )
    assert not torch.allclose(
        point_distances(R, t, model, target, asym), point_distances(R, t, model, target_sym, asym)
    )
    # the GT itself scores 0 under either labelling
    exact = pose_distance(Pose(Rg, tg), model, target_sym, sym)
    assert float(exact) < 1e-12


def test_pose_loss_parts():
    R = torch.eye(3).expand(1, 3, 3, 3).clone()
    t = torch.tensor([[[0.0, 0, 0], [0.01, 0, 0], [0.03, 0, 0]]])
    model = torch.randn(1, 20, 3) * 0.05
    conf = torch.tensor([[0.2, 0.9, 0.5]], requires_grad=True)
    pl = pose_loss(R, t, conf, model, model.clone(), torch.tensor([False]), w=0.015)
    d = torch.tensor([0.0, 0.01, 0.03])
    want = (d * conf[0] - 0.015 * torch.log(conf[0])).mean()
    torch.testing.assert_close(pl.loss, want)
    assert int(pl.best) == 1 and math.isclose(float(pl.distance), 0.01, rel_tol=1e-5)
    pl.loss.backward()
    assert torch.isfinite(conf.grad).all()
