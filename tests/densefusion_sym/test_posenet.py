"""densefusion_sym.posenet: PoseNet and PoseRefineNet (shapes, per-sample heads, checks)."""

from __future__ import annotations

import pytest
import torch

from densefusion_sym.pose import quaternion_rotation
from densefusion_sym.posenet import PoseNet, PoseNetConfig, PoseRefineNet
from densefusion_sym.symfeatures import summary_size

SYM_INPUT = summary_size(3, 1, 10)


@pytest.mark.parametrize("output", ["coordinates", "pose"])
@pytest.mark.parametrize("b", [1, 4])
@pytest.mark.parametrize("sym_input", [0, SYM_INPUT])
def test_output_shapes(b: int, sym_input: int, output: str, device: str, net_inputs):
    cfg = PoseNetConfig(num_objects=5, sym_input=sym_input, output=output)
    net, ref = PoseNet(cfg).to(device), PoseRefineNet(cfg).to(device)
    img, points, choose = (x.to(device) for x in net_inputs(b, 50))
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


@pytest.mark.parametrize("output", ["coordinates", "pose"])
def test_per_sample_head_selection_equals_single_samples(output: str, net_inputs):
    torch.manual_seed(0)
    cfg = PoseNetConfig(num_objects=4, sym_input=SYM_INPUT, output=output)
    net, ref = PoseNet(cfg).eval(), PoseRefineNet(cfg).eval()
    img, points, choose = net_inputs(4, 40)
    cls = torch.tensor([3, 0, 2, 1])
    sym = torch.rand(4, SYM_INPUT)
    with torch.no_grad():
        batched = net(img, points, choose, cls, sym)
        batched_r = ref(points, batched.embedding, cls, sym)
        for i in range(4):
            sl = slice(i, i + 1)
            single = net(img[sl], points[sl], choose[sl], cls[sl], sym[sl])
            torch.testing.assert_close(batched.quaternion[sl], single.quaternion, atol=1e-5, rtol=0)
            # the fitted pose's float32 SVD differs by about 1 micrometre batched or alone
            atol = 1e-5 if output == "coordinates" else 1e-6
            torch.testing.assert_close(
                batched.translation[sl], single.translation, atol=atol, rtol=0
            )
            torch.testing.assert_close(batched.confidence[sl], single.confidence, atol=1e-6, rtol=0)
            single_r = ref(points[sl], single.embedding, cls[sl], sym[sl])
            torch.testing.assert_close(batched_r.R[sl], single_r.R, atol=1e-5, rtol=0)
        # another class gives another output group
        other = net(img[:1], points[:1], choose[:1], torch.tensor([1]), sym[:1])
        assert not torch.allclose(other.quaternion, batched.quaternion[:1])


def _released_layout_forward(net: PoseNet, img, points, choose, cls, sym):
    """PoseNet's heads on the full per-point feature [feat1, feat2, pooled, symmetry]
    repeated over the points, as released: the reference of the split first layer."""
    relu = net.relu
    emb = net.color(img, choose).transpose(1, 2)
    x, e = relu(net.conv1(points)), relu(net.e_conv1(emb))
    feat1 = torch.cat([x, e], dim=-1)
    x, e = relu(net.conv2(x)), relu(net.e_conv2(e))
    feat2 = torch.cat([x, e], dim=-1)
    x = relu(net.conv6(relu(net.conv5(feat2))))
    n = points.shape[1]
    feats = [feat1, feat2, x.mean(dim=1, keepdim=True).expand(-1, n, -1)]
    if sym is not None:
        feats.append(net.sym_mlp(sym)[:, None].expand(-1, n, -1))
    feat = torch.cat(feats, dim=-1)
    k = net.config.num_objects
    groups = [net.rot_head(feat), net.trans_head(feat), net.conf_head(feat)]
    picked = [g.reshape(*g.shape[:2], k, -1)[torch.arange(len(cls)), :, cls] for g in groups]
    return picked  # (B, N, 4), (B, N, 3), (B, N, 1) before normalising


@pytest.mark.parametrize("sym_input", [0, SYM_INPUT])
def test_split_first_head_layer_equals_the_released_layout(sym_input: int, net_inputs):
    """The heads' first layer applied to the per-sample part once: the same outputs and the
    same gradients as the layer over the repeated 1408 (+ symmetry) channels."""
    torch.manual_seed(1)
    cfg = PoseNetConfig(num_objects=3, sym_input=sym_input, output="pose", centre=False)
    net = PoseNet(cfg).double()
    img, points, choose = (t.double() if t.is_floating_point() else t for t in net_inputs(2, 30))
    cls = torch.tensor([2, 0])
    sym = torch.rand(2, sym_input, dtype=torch.float64) if sym_input else None
    out = net(img, points, choose, cls, sym)
    q, offset, conf = _released_layout_forward(net, img, points, choose, cls, sym)
    q = q / q.norm(dim=-1, keepdim=True)
    torch.testing.assert_close(out.quaternion, q, atol=1e-12, rtol=0)
    torch.testing.assert_close(out.translation, points + offset, atol=1e-12, rtol=0)
    torch.testing.assert_close(out.confidence, torch.sigmoid(conf[..., 0]), atol=1e-12, rtol=0)
    mine = torch.autograd.grad(
        out.quaternion.sum() + out.translation.square().sum() + out.confidence.sum(),
        net.parameters(),
    )
    ref = torch.autograd.grad(
        q.sum() + (points + offset).square().sum() + torch.sigmoid(conf).sum(), net.parameters()
    )
    for a, b in zip(mine, ref, strict=True):
        torch.testing.assert_close(a, b, atol=1e-10, rtol=1e-8)


def test_class_index_out_of_range_is_refused(net_inputs):
    net = PoseNet(PoseNetConfig(num_objects=3))
    img, points, choose = net_inputs(2, 10)
    with pytest.raises(ValueError, match="class_index"):
        net(img, points, choose, torch.tensor([0, 3]))


def test_a_missing_symmetry_vector_is_refused(net_inputs):
    img, points, choose = net_inputs(2, 10)
    with pytest.raises(ValueError, match=r"symmetry must be \(2, 8\), got None"):
        PoseNet(PoseNetConfig(num_objects=3, sym_input=8))(
            img, points, choose, torch.tensor([0, 1])
        )


def test_a_fresh_refiner_is_near_the_identity(net_inputs):
    """The refiner's last layers start at the identity residual (bias (1, 0, 0, 0), zero
    translation, weights of std 1e-3), so an untrained refiner barely moves an estimate."""
    torch.manual_seed(0)
    ref = PoseRefineNet(PoseNetConfig(num_objects=3)).eval()
    _, points, _ = net_inputs(2, 20)
    with torch.no_grad():
        residual = ref(points, torch.randn(2, 20, 32), torch.tensor([0, 2]))
    torch.testing.assert_close(residual.R, torch.eye(3).expand(2, 3, 3), atol=0.05, rtol=0)
    assert float(residual.t.abs().max()) < 0.05


def test_config_sym_dim_and_validation():
    assert PoseNetConfig(sym_input=0).sym_dim == 0
    assert PoseNetConfig(sym_input=SYM_INPUT, sym_feature=64).sym_dim == 64
    with pytest.raises(ValueError, match="num_objects must be >= 1, got 0"):
        PoseNetConfig(num_objects=0)
    with pytest.raises(ValueError, match="sym_input must be >= 0"):
        PoseNetConfig(sym_input=-1)


@pytest.mark.parametrize("summary", [False, True])
def test_per_point_symmetry_features(summary: bool, net_inputs):
    """With sym_point_input each point takes its own features (and the refiner too); they
    change the outputs, and a missing or misshapen array is refused by name."""
    torch.manual_seed(2)
    cfg = PoseNetConfig(num_objects=3, sym_input=SYM_INPUT if summary else 0, sym_point_input=7)
    net, ref = PoseNet(cfg).eval(), PoseRefineNet(cfg).eval()
    img, points, choose = net_inputs(2, 20)
    cls = torch.tensor([0, 2])
    sym = torch.rand(2, SYM_INPUT) if summary else None
    per_point = torch.rand(2, 20, 7)
    with torch.no_grad():
        out = net(img, points, choose, cls, sym, per_point)
        other = net(img, points, choose, cls, sym, per_point.flip(1))
        r = ref(points, out.embedding, cls, sym, per_point)
    assert out.quaternion.shape == (2, 20, 4) and r.t.shape == (2, 3)
    assert not torch.allclose(out.translation, other.translation)
    assert net.rot_head[0].in_features == 1408 + cfg.sym_dim + 64
    with pytest.raises(ValueError, match=r"symmetry_points must be \(2, 20, 7\), got None"):
        net(img, points, choose, cls, sym)
    with pytest.raises(ValueError, match=r"symmetry_points must be \(2, 20, 7\)"):
        ref(points, out.embedding, cls, sym, per_point[:, :10])


# --------------------------------------------------------------------------------------------
# The estimator's options: 6D rotations, a centred cloud, model coordinates


def test_6d_head_gives_rotations_and_their_quaternions(net_inputs):
    torch.manual_seed(0)
    net = PoseNet(PoseNetConfig(num_objects=3, output="pose", rotation="6d")).double()
    img, points, choose = (t.double() if t.is_floating_point() else t for t in net_inputs(2, 20))
    out = net(img, points, choose, torch.tensor([0, 2]))
    eye = torch.eye(3, dtype=torch.float64).expand(2, 20, 3, 3)
    torch.testing.assert_close(out.R @ out.R.transpose(-1, -2), eye, atol=1e-10, rtol=0)
    torch.testing.assert_close(torch.linalg.det(out.R), torch.ones(2, 20, dtype=torch.float64))
    torch.testing.assert_close(quaternion_rotation(out.quaternion), out.R, atol=1e-10, rtol=0)


@pytest.mark.parametrize("output", ["pose", "coordinates"])
def test_centred_cloud_makes_the_pose_follow_a_shifted_cloud(output: str, net_inputs):
    """With ``centre``, moving the cloud moves the translation by the same amount and leaves
    the rotation and confidences as they were; without it, the outputs change."""
    img, points, choose = (t.double() if t.is_floating_point() else t for t in net_inputs(2, 30))
    cls = torch.tensor([1, 0])
    shift = torch.tensor([0.1, -0.05, 0.3], dtype=torch.float64)
    for centre in (True, False):
        torch.manual_seed(0)
        net = PoseNet(PoseNetConfig(num_objects=2, centre=centre, output=output)).double()
        a, b = net(img, points, choose, cls), net(img, points + shift, choose, cls)
        same = torch.allclose(b.R, a.R, atol=1e-9) and torch.allclose(
            b.translation, a.translation + shift, atol=1e-9
        )
        assert same == centre, centre
        if centre:
            torch.testing.assert_close(b.confidence, a.confidence, atol=1e-12, rtol=0)


def test_coordinates_head_gives_the_weighted_fit_of_its_coordinates(net_inputs):
    """``output="coordinates"``: every point carries the confidence-weighted least-squares pose
    of its predicted model coordinates onto the points, and no translation head exists."""
    from densefusion_sym.correspondence import weighted_kabsch

    torch.manual_seed(0)
    net = PoseNet(PoseNetConfig(num_objects=3, output="coordinates")).double()
    assert net.trans_head is None
    img, points, choose = (t.double() if t.is_floating_point() else t for t in net_inputs(2, 25))
    out = net(img, points, choose, torch.tensor([2, 1]))
    assert out.coordinates is not None and out.coordinates.shape == (2, 25, 3)
    R, t = weighted_kabsch(out.coordinates, points, out.confidence)
    torch.testing.assert_close(out.R, R[:, None].expand(2, 25, 3, 3))
    torch.testing.assert_close(out.translation, t[:, None].expand(2, 25, 3))
    torch.testing.assert_close(quaternion_rotation(out.quaternion), out.R, atol=1e-10, rtol=0)


def test_unknown_rotation_or_output_is_refused():
    with pytest.raises(ValueError, match="rotation must be one of"):
        PoseNetConfig(rotation="euler")
    with pytest.raises(ValueError, match="output must be one of"):
        PoseNetConfig(output="keypoints")
