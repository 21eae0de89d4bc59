"""DenseFusion-sym networks, losses and pose composition (no data files needed)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from pytorch_kinematics.transforms import Transform3d, random_rotations

from densefusion_sym.loss import point_distances, pose_distance, pose_loss
from densefusion_sym.model import DenseFusionSym
from densefusion_sym.pose import Pose
from densefusion_sym.posenet import PoseNet, PoseNetConfig, PoseRefineNet
from densefusion_sym.symfeatures import summarize, summary_size
from symmetrynet.model import ModelConfig, SymmetryNet

SMALL_SYM = ModelConfig(color_channels=16, global_dim=32, embed_dim=4)
SYM_INPUT = summary_size(3, 1, 10)


def _inputs(b: int, n: int, size: int = 32, seed: int = 0):
    g = torch.Generator().manual_seed(seed)
    img = torch.randn(b, 3, size, size, generator=g)
    points = torch.randn(b, n, 3, generator=g) * 0.05 + torch.tensor([0.0, 0.0, 0.8])
    choose = torch.randint(0, size * size, (b, n), generator=g)
    return img, points, choose


@pytest.mark.parametrize("b", [1, 4])
@pytest.mark.parametrize("sym_input", [0, SYM_INPUT])
def test_output_shapes(b: int, sym_input: int, device: str):
    cfg = PoseNetConfig(num_objects=5, sym_input=sym_input)
    net, ref = PoseNet(cfg).to(device), PoseRefineNet(cfg).to(device)
    img, points, choose = (x.to(device) for x in _inputs(b, 50))
    cls = torch.arange(b, device=device) % 5
    sym = torch.rand(b, sym_input, device=device) if sym_input else None
    out = net(img, points, choose, cls, sym)
    assert out.quaternion.shape == (b, 50, 4) and out.translation.shape == (b, 50, 3)
    assert out.confidence.shape == (b, 50) and out.embedding.shape == (b, 50, 32)
    torch.testing.assert_close(out.quaternion.norm(dim=-1), torch.ones(b, 50, device=device))
    assert ((out.confidence > 0) & (out.confidence < 1)).all()
    residual = ref(points, out.embedding, cls, sym)
    assert residual.R.shape == (b, 3, 3) and residual.t.shape == (b, 3)
    eye = torch.eye(3, device=device).expand(b, 3, 3)
    torch.testing.assert_close(residual.R @ residual.R.transpose(1, 2), eye, atol=1e-5, rtol=0)


def test_per_sample_head_selection_equals_single_samples():
    torch.manual_seed(0)
    cfg = PoseNetConfig(num_objects=4, sym_input=SYM_INPUT)
    net, ref = PoseNet(cfg).eval(), PoseRefineNet(cfg).eval()
    img, points, choose = _inputs(4, 40)
    cls = torch.tensor([3, 0, 2, 1])
    sym = torch.rand(4, SYM_INPUT)
    with torch.no_grad():
        batched = net(img, points, choose, cls, sym)
        batched_r = ref(points, batched.embedding, cls, sym)
        for i in range(4):
            sl = slice(i, i + 1)
            single = net(img[sl], points[sl], choose[sl], cls[sl], sym[sl])
            torch.testing.assert_close(batched.quaternion[sl], single.quaternion, atol=1e-5, rtol=0)
            torch.testing.assert_close(
                batched.translation[sl], single.translation, atol=1e-6, rtol=0
            )
            torch.testing.assert_close(batched.confidence[sl], single.confidence, atol=1e-6, rtol=0)
            single_r = ref(points[sl], single.embedding, cls[sl], sym[sl])
            torch.testing.assert_close(batched_r.R[sl], single_r.R, atol=1e-5, rtol=0)
        # another class gives another output group
        other = net(img[:1], points[:1], choose[:1], torch.tensor([1]), sym[:1])
        assert not torch.allclose(other.quaternion, batched.quaternion[:1])


def test_class_index_out_of_range_is_refused():
    net = PoseNet(PoseNetConfig(num_objects=3))
    img, points, choose = _inputs(2, 10)
    with pytest.raises(ValueError, match="class_index"):
        net(img, points, choose, torch.tensor([0, 3]))
    with pytest.raises(ValueError, match="symmetry"):
        PoseNet(PoseNetConfig(num_objects=3, sym_input=8))(
            img, points, choose, torch.tensor([0, 1])
        )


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


def test_point_distances_equal_brute_force():
    g = torch.Generator().manual_seed(1)
    b, p, m = 3, 4, 30
    R = random_rotations(b * p, dtype=torch.float64).reshape(b, p, 3, 3)
    t = torch.randn(b, p, 3, generator=g, dtype=torch.float64) * 0.02
    model = torch.randn(b, m, 3, generator=g, dtype=torch.float64) * 0.05
    Rg = random_rotations(b, dtype=torch.float64)
    target = model @ Rg.transpose(1, 2) + 0.01
    symmetric = torch.tensor([True, False, True])
    got = point_distances(R, t, model, target, symmetric)
    want = _brute_force(R.numpy(), t.numpy(), model.numpy(), target.numpy(), symmetric.numpy())
    np.testing.assert_allclose(got.numpy(), want, rtol=1e-10, atol=1e-12)
    assert (got[~symmetric] >= 0).all()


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


def test_refine_step_composes_the_refiner_output():
    torch.manual_seed(4)
    cfg = PoseNetConfig(num_objects=2, sym_input=SYM_INPUT)
    model = DenseFusionSym(cfg, "joint", SymmetryNet(SMALL_SYM)).eval()
    img, points, choose = _inputs(2, 30)
    cls = torch.tensor([0, 1])
    with torch.no_grad():
        output = model(img, points, choose, cls)
        new = model.refine_step(points, output, cls, output.pose)
        local = output.pose.inverse_apply(points)
        sym = output.summary.in_frame(output.pose.R).vector()
        residual = model.refiner(local, output.dense.embedding, cls, sym)
    torch.testing.assert_close(new.R, output.pose.compose(residual).R)
    torch.testing.assert_close(new.apply(points), output.pose.apply(residual.apply(points)))


def test_summary_in_frame_matches_rotating_the_inputs():
    """Summarising and then changing frame equals summarising the rotated predictions."""
    torch.manual_seed(5)
    net = SymmetryNet(SMALL_SYM).eval()
    img, points, choose = _inputs(2, 30)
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


def test_pose_loss_reaches_symmetrynet_in_joint_mode_only():
    torch.manual_seed(6)
    cfg = PoseNetConfig(num_objects=2, sym_input=SYM_INPUT)
    img, points, choose = _inputs(2, 30)
    cls = torch.tensor([0, 1])
    model_pts = torch.randn(2, 20, 3) * 0.05
    target = model_pts + torch.tensor([0.0, 0.0, 0.8])
    for mode in ("joint", "frozen"):
        model = DenseFusionSym(cfg, mode, SymmetryNet(SMALL_SYM)).train()
        output = model(img, points, choose, cls)
        pl = pose_loss(output.dense.rotation(), output.dense.translation, output.dense.confidence,
                       model_pts, target, torch.tensor([False, True]), 0.015)  # fmt: skip
        pl.loss.backward()
        grads = [p.grad for p in model.symnet.parameters() if p.grad is not None]
        if mode == "joint":
            assert grads and sum(float(g.abs().sum()) for g in grads) > 0
        else:
            assert not grads and not model.symnet.training
