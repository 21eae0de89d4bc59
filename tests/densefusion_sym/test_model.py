"""densefusion_sym.model: DenseFusionSym's modes, refinement step and estimate loop."""

from __future__ import annotations

import pytest
import torch

from densefusion_sym.loss import pose_loss
from densefusion_sym.model import DenseFusionSym
from densefusion_sym.posenet import PoseNetConfig
from densefusion_sym.symfeatures import summary_size
from symmetrynet.model import SymmetryNet

SYM_INPUT = summary_size(3, 1, 10)


def _model(mode: str, small_sym, num_objects: int = 2) -> DenseFusionSym:
    cfg = PoseNetConfig(num_objects=num_objects, sym_input=SYM_INPUT if mode != "none" else 0)
    return DenseFusionSym(cfg, mode, SymmetryNet(small_sym) if mode != "none" else None)


def test_refine_step_composes_the_refiner_output(net_inputs, small_sym):
    torch.manual_seed(4)
    model = _model("joint", small_sym).eval()
    img, points, choose = net_inputs(2, 30)
    cls = torch.tensor([0, 1])
    with torch.no_grad():
        output = model(img, points, choose, cls)
        new = model.refine_step(points, output, cls, output.pose)
        local = output.pose.inverse_apply(points)
        sym = output.summary.in_frame(output.pose.R).vector()
        residual = model.refiner(local, output.dense.embedding, cls, sym)
    torch.testing.assert_close(new.R, output.pose.compose(residual).R)
    torch.testing.assert_close(new.apply(points), output.pose.apply(residual.apply(points)))


def test_refine_step_carries_point_features_into_the_estimate_frame(net_inputs, small_sym):
    """The per-point design: PoseNet and the refiner get every point's features, the
    refiner's in the estimate's frame; the summary is not computed."""
    torch.manual_seed(9)
    cfg = PoseNetConfig(num_objects=2, sym_point_input=SYM_INPUT)
    model = DenseFusionSym(cfg, "joint", SymmetryNet(small_sym)).eval()
    img, points, choose = net_inputs(2, 30)
    cls = torch.tensor([1, 0])
    with torch.no_grad():
        output = model(img, points, choose, cls)
        assert output.summary is None and output.point_features is not None
        new = model.refine_step(points, output, cls, output.pose)
        local = output.pose.inverse_apply(points)
        per_point = output.point_features.in_frame(output.pose.R).vector()
        residual = model.refiner(local, output.dense.embedding, cls, None, per_point)
    torch.testing.assert_close(new.apply(points), output.pose.apply(residual.apply(points)))


def test_pose_loss_reaches_symmetrynet_in_joint_mode_only(net_inputs, small_sym):
    torch.manual_seed(6)
    img, points, choose = net_inputs(2, 30)
    cls = torch.tensor([0, 1])
    model_pts = torch.randn(2, 20, 3) * 0.05
    target = model_pts + torch.tensor([0.0, 0.0, 0.8])
    for mode in ("joint", "frozen"):
        model = _model(mode, small_sym).train()
        output = model(img, points, choose, cls)
        pl = pose_loss(output.dense.rotation(), output.dense.translation, output.dense.confidence,
                       model_pts, target, torch.tensor([False, True]), 0.015)  # fmt: skip
        pl.loss.backward()
        grads = [p.grad for p in model.symnet.parameters() if p.grad is not None]
        if mode == "joint":
            assert grads and sum(float(g.abs().sum()) for g in grads) > 0
        else:
            assert not grads and not model.symnet.training


def test_forward_pose_is_the_most_confident_point(net_inputs):
    torch.manual_seed(7)
    model = _model("none", None).eval()
    img, points, choose = net_inputs(3, 25)
    with torch.no_grad():
        output = model(img, points, choose, torch.tensor([0, 1, 1]))
    best = output.dense.confidence.argmax(dim=1)
    assert torch.equal(output.best, best)
    torch.testing.assert_close(output.pose.t, output.dense.translation[torch.arange(3), best])
    torch.testing.assert_close(output.pose.R, output.dense.rotation()[torch.arange(3), best])
    assert output.symmetry is None and output.summary is None


def test_estimate_with_no_iterations_is_the_forward_pose(net_inputs, small_sym):
    torch.manual_seed(8)
    model = _model("joint", small_sym).eval()
    img, points, choose = net_inputs(2, 20)
    cls = torch.tensor([1, 0])
    output, pose = model.estimate(img, points, choose, cls, 0)
    torch.testing.assert_close(pose.R, output.pose.R)
    torch.testing.assert_close(pose.t, output.pose.t)
    _, twice = model.estimate(img, points, choose, cls, 2)
    once = model.refine_step(points, output, cls, output.pose)
    with torch.no_grad():
        want = model.refine_step(points, output, cls, once)
    torch.testing.assert_close(twice.R, want.R)
    torch.testing.assert_close(twice.t, want.t)


def test_estimator_parameters_per_mode(small_sym):
    counts = {}
    for mode in ("none", "frozen", "joint"):
        model = _model(mode, small_sym)
        counts[mode] = len(model.estimator_parameters())
        posenet = len(list(model.posenet.parameters()))
        symnet = len(list(model.symnet.parameters())) if model.symnet is not None else 0
        assert counts[mode] == posenet + (symnet if mode == "joint" else 0), mode
    assert counts["joint"] > counts["frozen"]


def test_frozen_symnet_stays_in_eval_mode_without_gradients(small_sym):
    model = _model("frozen", small_sym).train()
    assert model.training and model.posenet.training and not model.symnet.training
    assert not any(p.requires_grad for p in model.symnet.parameters())
    joint = _model("joint", small_sym).train()
    assert joint.symnet.training and all(p.requires_grad for p in joint.symnet.parameters())


@pytest.mark.parametrize(
    "mode, with_symnet, sym_input, match",
    [
        ("both", False, 0, "sym must be one of"),
        ("none", True, 0, "mode 'none' takes no SymmetryNet"),
        ("joint", False, SYM_INPUT, "mode 'joint' needs a SymmetryNet"),
        ("frozen", True, 0, "sym_point_input must be set"),
    ],
)
def test_inconsistent_modes_are_refused(mode, with_symnet, sym_input, match, small_sym):
    symnet = SymmetryNet(small_sym) if with_symnet else None
    with pytest.raises(ValueError, match=match):
        DenseFusionSym(PoseNetConfig(num_objects=2, sym_input=sym_input), mode, symnet)


def test_embedding_design_feeds_symmetrynet_hidden_features(net_inputs, small_sym):
    """The "embedding" control: PoseNet's per-point input is SymmetryNet's last hidden feature
    of each point (FEATURE_DIM wide), the same in the refiner's frame; the networks run."""
    from densefusion_sym.model import PointEmbedding
    from symmetrynet.model import FEATURE_DIM

    torch.manual_seed(2)
    cfg = PoseNetConfig(num_objects=2, sym_point_input=FEATURE_DIM)
    symnet = SymmetryNet(small_sym)
    model = DenseFusionSym(cfg, "frozen", symnet, embedding=True).eval()
    img, points, choose = net_inputs(2, 30)
    cls = torch.tensor([0, 1])
    with torch.no_grad():
        output = model(img, points, choose, cls)
        assert isinstance(output.point_features, PointEmbedding)
        feature = symnet(img, points, choose, matches=False).feature
        assert feature is not None and feature.shape == (2, 30, FEATURE_DIM)
        torch.testing.assert_close(output.point_features.vector(), feature)
        rotated = output.point_features.in_frame(output.pose.R).vector()
        torch.testing.assert_close(rotated, feature)
        _, pose = model.estimate(img, points, choose, cls, iterations=2)
    assert torch.isfinite(pose.R).all() and torch.isfinite(pose.t).all()
