"""symmetrynet.losses: slot assignment, the robust and squared loss shapes, the multi-task loss."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from symmetrynet.losses import LossConfig, assign, direction_loss, distance_loss, symmetry_loss
from symmetrynet.model import ModelConfig, SymmetryNet
from symmetrynet.targets import build_targets

SMALL = ModelConfig(color_channels=16, global_dim=64, embed_dim=8)


def test_assignment_recovers_shuffled_slots():
    rng = np.random.default_rng(0)
    k = 3
    base = torch.tensor(rng.uniform(0, 1, (k, k)) + 10 * np.eye(k))[None]  # slot m ~ GT m
    perm = torch.tensor([2, 0, 1])
    out = assign(base[:, perm], torch.ones(1, k, dtype=torch.bool))
    assert out[0].tolist() == perm.tolist()
    out = assign(base[:, perm], torch.tensor([[True, False, True]]))
    assert sorted(out[0].tolist()) == [-1, 0, 2]
    assert out[0, 1] == 0 and out[0, 0] == 2  # slot holding GT 2 and GT 0 keep them


def test_assignment_without_gt_leaves_every_slot_unassigned():
    out = assign(torch.ones(2, 3, 3), torch.zeros(2, 3, dtype=torch.bool))
    assert out.tolist() == [[-1, -1, -1], [-1, -1, -1]]


def test_every_loss_has_finite_gradients(symnet_batch):
    batch = symnet_batch
    model = SymmetryNet(SMALL)
    pred = model(batch.img, batch.points, batch.choose)
    targets = build_targets(batch.points, batch, SMALL.max_order)
    parts = symmetry_loss(batch.points, pred, targets, LossConfig())
    for name in ("type", "presence", "ref_reg", "ref_cp", "rot_reg", "rot_cp"):
        model.zero_grad()
        assert torch.isfinite(parts[name]) and parts[name] > 0, name
        parts[name].backward(retain_graph=True)
        grads = [p.grad for p in model.parameters() if p.grad is not None]
        assert grads and all(torch.isfinite(g).all() for g in grads), name


def test_robust_distance_is_huber_in_units_of_delta():
    cfg = LossConfig()  # robust, delta 1 cm
    err = torch.tensor([[0.005, 0.0, 0.0], [0.0, 0.03, 0.0], [0.0, 0.0, 0.0]], requires_grad=True)
    loss = distance_loss(err, cfg)
    torch.testing.assert_close(loss, torch.tensor([0.125, 2.5, 0.0]), atol=1e-6, rtol=0)
    loss.sum().backward()
    assert torch.isfinite(err.grad).all() and err.grad[2].abs().max() == 0


def test_squared_distance_is_in_distance_units():
    # the gradient does not vanish as the error shrinks with the robust shape (squared: it does)
    small = torch.tensor([[0.02, 0.0, 0.0]])
    sq = distance_loss(small, LossConfig(shape="squared"))
    torch.testing.assert_close(sq, torch.tensor([0.04]), atol=1e-7, rtol=0)


@pytest.mark.parametrize("n", [[1.0, 0.0, 0.0], [-1.0, 0.0, 0.0]], ids=["n", "-n"])
def test_robust_direction_loss_is_the_sign_free_angle_in_angle_units(n: list[float]):
    cfg = LossConfig()  # angles in 0.1 rad
    a = math.radians(3)
    tilted = torch.tensor([[math.cos(a), math.sin(a), 0.0]])
    got = direction_loss(tilted, torch.tensor([n]), cfg)
    torch.testing.assert_close(got, torch.tensor([a / 0.1]), atol=1e-5, rtol=0)


def test_loss_config_refuses_an_unknown_shape():
    with pytest.raises(ValueError, match="shape"):
        LossConfig(shape="l2")


def test_without_heat_maps_the_counterpart_regression_stays(symnet_batch):
    batch = symnet_batch
    cfg = ModelConfig(**{**SMALL.__dict__, "counterparts": False})
    pred = SymmetryNet(cfg)(batch.img, batch.points, batch.choose)
    assert pred.ref_match is None and pred.rot_match is None
    targets = build_targets(batch.points, batch, cfg.max_order, matches=False)
    parts = symmetry_loss(batch.points, pred, targets, LossConfig())
    assert parts["ref_cp"] > 0 and parts["centre"] > 0
