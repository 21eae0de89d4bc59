"""symmetrynet.model: output shapes, the normals' heads, order invariance, batching, heat maps."""

from __future__ import annotations

import pytest
import torch

from symmetrynet.model import ModelConfig, SymmetryNet, match_columns
from symmetrynet.targets import build_targets

SMALL = ModelConfig(color_channels=16, global_dim=64, embed_dim=8)


def _inputs(b: int, n: int, seed: int = 0, device: str = "cpu"):
    g = torch.Generator().manual_seed(seed)
    img = torch.randn(b, 3, 64, 64, generator=g)
    points = torch.randn(b, n, 3, generator=g) * 0.05 + torch.tensor([0.0, 0.0, 0.8])
    choose = torch.randint(0, 64 * 64, (b, n), generator=g)
    return img.to(device), points.to(device), choose.to(device)


@pytest.mark.parametrize(("b", "n"), [(1, 50), (4, 50), (1, 300), (4, 128)])
def test_output_shapes(b: int, n: int, device: str):
    model = SymmetryNet(SMALL).to(device).eval()
    pred = model(*_inputs(b, n, device=device))
    assert pred.type_logits.shape == (b, n, 4)
    assert pred.ref_foot.shape == (b, n, 3, 3) and pred.ref_counterpart.shape == (b, n, 3, 3)
    j = len(range(n)[match_columns(n, SMALL.match_points)])  # heat-map columns
    assert j == (n if n <= SMALL.match_points else -(-n // (n // SMALL.match_points)))
    assert pred.ref_match.shape == (b, 3, n, j) and pred.rot_match.shape == (b, 1, n, j)
    assert pred.centre.shape == (b, n, 3)
    assert pred.rot_order.shape == (b, n, 1, 10)
    torch.testing.assert_close(pred.rot_axis.norm(dim=-1), torch.ones(b, n, 1, device=device))
    torch.testing.assert_close(pred.ref_normal.norm(dim=-1), torch.ones(b, n, 3, device=device))


@pytest.mark.parametrize(
    ("n", "match_points", "expected"),
    [(100, 0, slice(None)), (100, 100, slice(None)), (100, 150, slice(None)),
     (100, 32, slice(None, None, 3)), (96, 32, slice(None, None, 3)),
     (300, 64, slice(None, None, 4))],
)  # fmt: skip
def test_match_columns_is_a_stride_of_the_points(n: int, match_points: int, expected: slice):
    assert match_columns(n, match_points) == expected


@pytest.mark.parametrize(
    ("fields", "message"),
    [({"num_reflections": -1}, "slot counts"), ({"num_reflections": 0, "num_rotations": 0},
     "at least one"), ({"max_order": 1}, "max_order"), ({"match_points": -1}, "match_points")],
)  # fmt: skip
def test_model_config_refuses_impossible_networks(fields: dict, message: str):
    with pytest.raises(ValueError, match=message):
        ModelConfig(**fields)


def test_paper_normals_follow_the_counterpart_offsets():
    """Without explicit normals the plane normal is the direction of Q_i - P_i (the paper)."""
    torch.manual_seed(0)
    paper = SymmetryNet(ModelConfig(**{**SMALL.__dict__, "explicit_normals": False})).eval()
    explicit = SymmetryNet(SMALL).eval()
    inputs = _inputs(2, 40)
    with torch.no_grad():
        pred = paper(*inputs, matches=False)
        own = explicit(*inputs, matches=False)
    direction = torch.nn.functional.normalize(pred.ref_counterpart, dim=-1)
    torch.testing.assert_close(pred.ref_normal, direction)
    assert explicit.out.out_channels == paper.out.out_channels + 9  # 3 slots x 3
    cos = (own.ref_normal * torch.nn.functional.normalize(own.ref_counterpart, dim=-1)).sum(-1)
    assert cos.abs().min() < 0.99  # an untrained explicit head is not tied to the offsets


def test_pooled_feature_ignores_point_order():
    model = SymmetryNet(SMALL).eval()
    img, points, choose = _inputs(2, 80)
    perm = torch.randperm(80)
    with torch.no_grad():
        a = model(img, points, choose)
        b = model(img, points[:, perm], choose[:, perm])
    torch.testing.assert_close(a.ref_foot[:, perm], b.ref_foot, atol=1e-5, rtol=1e-4)
    torch.testing.assert_close(a.type_logits[:, perm], b.type_logits, atol=1e-5, rtol=1e-4)


def test_batch_equals_single_samples():
    model = SymmetryNet(SMALL).eval()
    img, points, choose = _inputs(3, 60)
    with torch.no_grad():
        batched = model(img, points, choose)
        single = model(img[1:2], points[1:2], choose[1:2])
    torch.testing.assert_close(
        batched.ref_counterpart[1:2], single.ref_counterpart, atol=1e-5, rtol=1e-4
    )


def test_heat_maps_use_detached_geometry_and_fewer_columns(symnet_batch):
    batch = symnet_batch
    model = SymmetryNet(ModelConfig(**{**SMALL.__dict__, "match_points": 32}))
    pred = model(batch.img, batch.points, batch.choose)
    n = batch.points.shape[1]
    j = len(range(n)[match_columns(n, 32)])
    assert pred.ref_match.shape[-1] == j == 32 < n
    targets = build_targets(batch.points, batch, SMALL.max_order, match_points=32)
    assert targets.ref_match.shape[-1] == j and targets.rot_match.shape[-1] == j
    pred.ref_match.sum().backward(retain_graph=True)
    start = sum(list(model.sizes.values())[: list(model.sizes).index("ref_counterpart")])
    rows = slice(start, start + model.sizes["ref_counterpart"])
    assert model.out.weight.grad[rows].abs().max() == 0  # no pull on the counterparts
    embed = list(model.sizes).index("ref_embed")
    start = sum(list(model.sizes.values())[:embed])
    assert model.out.weight.grad[start : start + model.sizes["ref_embed"]].abs().max() > 0


def _channel_first(model: SymmetryNet, img, points, choose) -> torch.Tensor:
    """The network's raw outputs (B, N, total) with its modules applied as they are, on
    channel-first (B, C, N) features, and the pooled feature repeated over the points."""
    n = points.shape[1]
    centred = (points - points.mean(dim=1, keepdim=True)) / model.config.length_unit
    local = model.geometry(centred.transpose(1, 2))
    assert model.color is not None
    local = model.fuse(torch.cat([local, model.color(img, choose)], dim=1))
    weights = torch.softmax(model.pool_score(local), dim=2)
    pooled = (model.global_feat(local) * weights).sum(dim=2, keepdim=True)
    feat = model.head(torch.cat([local, pooled.expand(-1, -1, n)], dim=1))
    return model.out(feat).transpose(1, 2)


@pytest.mark.parametrize("mode", ["eval", "train"])
def test_forward_is_its_modules_applied_channel_first(mode: str):
    """The forward (channel-last matrix products, the pooled part of the head's first layer
    once a sample, no heat-map embeddings without ``matches``) computes the function of its
    1x1 convolutions and batch norms applied channel-first, batch statistics and running
    statistics included."""
    torch.manual_seed(0)
    model = SymmetryNet(SMALL)
    reference = SymmetryNet(SMALL)
    for bn in (m for m in model.modules() if isinstance(m, torch.nn.BatchNorm1d)):
        torch.nn.init.uniform_(bn.weight, 0.5, 1.5)
        torch.nn.init.uniform_(bn.bias, -0.5, 0.5)
        bn.running_mean.uniform_(-0.5, 0.5)
        bn.running_var.uniform_(0.5, 1.5)
    reference.load_state_dict(model.state_dict())
    model.train(mode == "train")
    reference.train(mode == "train")
    img, points, choose = _inputs(3, 70)
    with torch.no_grad():
        out = model(img, points, choose, matches=False)
        raw = _channel_first(reference, img, points, choose)
    sizes = model.sizes
    parts = dict(zip(sizes, torch.split(raw, list(sizes.values()), dim=2), strict=True))
    torch.testing.assert_close(out.type_logits, parts["type"], atol=1e-5, rtol=1e-4)
    torch.testing.assert_close(out.centre, parts["centre"] * 0.1, atol=1e-5, rtol=1e-4)
    torch.testing.assert_close(out.rot_order.flatten(2), parts["rot_order"], atol=1e-5, rtol=1e-4)
    torch.testing.assert_close(
        out.ref_foot.flatten(2), parts["ref_foot"] * 0.1, atol=1e-5, rtol=1e-4
    )
    reference_state = reference.state_dict()
    for name, a in model.state_dict().items():
        torch.testing.assert_close(a, reference_state[name], atol=1e-6, rtol=1e-5, msg=name)
