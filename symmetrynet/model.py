"""The SymmetryNet network: point-wise symmetry predictions from an RGB crop and a point cloud.

Conventions: camera frame, metres; every predicted coordinate is an offset in the local frame of
its point (same orientation as the camera frame, origin at the point), as in the paper;
``length_unit`` (default 0.1 m) scales inputs and outputs so that the network works with
numbers near 1. Shapes: B samples, N points, Mr reflection slots, Ma rotation slots, R order
classes (class 0 = continuous, class c >= 1 = order c + 1).

Differences from the released code (see REFERENCE.md): the global feature is a spatially
weighted pooling whose weights are computed from the point features (softmax over points), so
the network takes any N and any batch size and does not depend on the order of the points.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import cast

import torch
import torch.nn.functional as F
from torch import nn

TYPE_NONE, TYPE_REFLECTION, TYPE_ROTATION, TYPE_BOTH = range(4)
"""Symmetry-type classes per point: none, reflection only, rotation only, both."""


@dataclass
class ModelConfig:
    """Network sizes and switches (saved in every checkpoint).

    Attributes:
        num_reflections: reflection output slots (M_ref).
        num_rotations: rotation output slots (M_rot).
        max_order: R, order classes: continuous and discrete orders 2..R.
        use_rgb: colour branch on (ablation: off).
        counterparts: counterpart heat maps on (ablation: off; their losses are skipped too).
        color_channels: width of the colour features per point.
        global_dim: size of the pooled global feature (the paper: 512).
        embed_dim: size of the per-slot embeddings of the counterpart heat maps.
        length_unit: metres per network unit.
        match_sigma: metres; scale of the geometric term of the counterpart logits.
        explicit_normals: a unit plane normal per reflection slot from its own head. Off, the
            normal is the direction of the predicted counterpart offset Q_i - P_i (the paper's
            parametrisation), which is ill-defined for points near the plane (the offset is
            2 d n for a point at distance d) and gave candidate planes too scattered to cluster.
        match_points: J, the heat maps score each point against this many points of the cloud
            (a fixed stride); 0 = all N (the paper's N x N maps).
        detach_match: the geometric term of the heat-map logits uses detached predictions, so
            the heat-map loss trains the embeddings without pulling the regressed counterparts
            and axes off their targets.
    """

    num_reflections: int = 3
    num_rotations: int = 1
    max_order: int = 10
    use_rgb: bool = True
    counterparts: bool = True
    color_channels: int = 64
    global_dim: int = 512
    embed_dim: int = 16
    length_unit: float = 0.1
    match_sigma: float = 0.02
    explicit_normals: bool = True
    match_points: int = 64
    detach_match: bool = True

    def __post_init__(self) -> None:
        if self.num_reflections < 0 or self.num_rotations < 0:
            raise ValueError("slot counts must be >= 0")
        if self.num_reflections + self.num_rotations == 0:
            raise ValueError("at least one reflection or rotation slot is needed")
        if self.max_order < 2:
            raise ValueError(f"max_order must be >= 2, got {self.max_order}")
        if self.match_points < 0:
            raise ValueError(f"match_points must be >= 0, got {self.match_points}")


def match_columns(num_points: int, match_points: int) -> slice:
    """The points (a fixed stride of the N points) the heat maps score every point against."""
    if match_points <= 0 or match_points >= num_points:
        return slice(None)
    return slice(None, None, num_points // match_points)


@dataclass
class PointPredictions:
    """Raw point-wise outputs of :class:`SymmetryNet` (offsets in metres).

    Attributes:
        type_logits: (B, N, 4) over none / reflection / rotation / both.
        centre: (B, N, 3) C - P_i, the object's symmetry centre (the point every plane and
            axis passes through) seen from each point.
        ref_presence: (B, N, Mr) logits that slot m holds a symmetry.
        ref_foot: (B, N, Mr, 3) O_i - P_i, the foot of P_i on the predicted plane.
        ref_counterpart: (B, N, Mr, 3) Q_i - P_i, the reflection of P_i.
        ref_normal: (B, N, Mr, 3) unit plane normals (sign arbitrary).
        ref_match: (B, Mr, N, J) logits that P_j (of the J heat-map columns, see
            :func:`match_columns`) is the counterpart of P_i, or None.
        rot_presence: (B, N, Ma) logits.
        rot_foot: (B, N, Ma, 3) O_i - P_i, the foot of P_i on the predicted axis.
        rot_axis: (B, N, Ma, 3) unit axis directions.
        rot_order: (B, N, Ma, R) order logits.
        rot_match: (B, Ma, N, J) logits that P_j lies on the orbit of P_i, or None.
        feature: (B, N, :data:`FEATURE_DIM`) each point's last hidden feature, the input of
            the output layer (what a pose network can take instead of the symmetry outputs).
    """

    type_logits: torch.Tensor
    centre: torch.Tensor
    ref_presence: torch.Tensor
    ref_foot: torch.Tensor
    ref_counterpart: torch.Tensor
    ref_normal: torch.Tensor
    ref_match: torch.Tensor | None
    rot_presence: torch.Tensor
    rot_foot: torch.Tensor
    rot_axis: torch.Tensor
    rot_order: torch.Tensor
    rot_match: torch.Tensor | None
    feature: torch.Tensor | None = None


FEATURE_DIM = 128
"""Width of :attr:`PointPredictions.feature` (the last hidden layer of the point head)."""


def _conv_bn(cin: int, cout: int, stride: int = 1) -> nn.Sequential:
    return nn.Sequential(
        nn.Conv2d(cin, cout, 3, stride=stride, padding=1, bias=False),
        nn.BatchNorm2d(cout),
        nn.ReLU(inplace=True),
    )


def _mlp(dims: list[int]) -> nn.Sequential:
    """Per-point MLP (1x1 conv1d) with batch norm and ReLU after every layer; applied to
    channel-last features by :func:`_point_mlp`."""
    layers: list[nn.Module] = []
    for cin, cout in zip(dims[:-1], dims[1:], strict=True):
        layers += [nn.Conv1d(cin, cout, 1, bias=False), nn.BatchNorm1d(cout), nn.ReLU(True)]
    return nn.Sequential(*layers)


def _pointwise(conv: nn.Conv1d, x: torch.Tensor) -> torch.Tensor:
    """A 1x1 ``conv`` on channel-last features x (B, N, Cin) -> (B, N, Cout): the same
    function as on (B, Cin, N), as one matrix product (several times faster on CPU)."""
    return F.linear(x, conv.weight[..., 0], conv.bias)


def _batch_norm(bn: nn.BatchNorm1d, x: torch.Tensor) -> torch.Tensor:
    """``bn`` over channel-last x (B, N, C): statistics over every point of the batch, as
    over (B, C, N)."""
    b, n, c = x.shape
    return bn(x.reshape(b * n, c)).reshape(b, n, c)


def _folded(conv: nn.Conv1d, bn: nn.BatchNorm1d) -> tuple[torch.Tensor, torch.Tensor]:
    """The weight (Cout, Cin) and bias (Cout,) of the 1x1 ``conv`` followed by ``bn`` in
    eval mode (running statistics): one affine map, differentiable in both modules'
    parameters (torch's ``fuse_linear_bn_weights`` returns detached parameters)."""
    assert bn.running_mean is not None and bn.running_var is not None
    scale = bn.weight * torch.rsqrt(bn.running_var + bn.eps)
    bias = bn.bias - bn.running_mean * scale
    if conv.bias is not None:
        bias = bias + conv.bias * scale
    return conv.weight[..., 0] * scale[:, None], bias


def _point_mlp(
    mlp: nn.Sequential, x: torch.Tensor, shared: torch.Tensor | None = None
) -> torch.Tensor:
    """The layers of an :func:`_mlp` on channel-last x (B, N, C) -> (B, N, C_out): each 1x1
    convolution as one matrix product (several times faster on CPU than on (B, C, N)), in
    eval mode folded with its batch norm.

    ``shared`` (B, G): features of each sample appended to every point's input of the first
    layer, without repeating them over the points: W [x; s] = W_x x + W_s s, the second term
    once a sample (the same function)."""
    for i in range(0, len(mlp), 3):
        conv, bn = cast(nn.Conv1d, mlp[i]), cast(nn.BatchNorm1d, mlp[i + 1])
        fold = not bn.training and bn.track_running_stats
        w, b = _folded(conv, bn) if fold else (conv.weight[..., 0], conv.bias)
        if i == 0 and shared is not None:
            split = x.shape[-1]
            y = F.linear(x, w[:, :split]) + F.linear(shared, w[:, split:], b)[:, None]
        else:
            y = F.linear(x, w, b)
        x = F.relu(y if fold else _batch_norm(bn, y))
    return x


class ColorEncoder(nn.Module):
    """Five conv + batch-norm layers (the paper's colour branch) at 1/8 resolution, sampled
    bilinearly at each point's pixel of the crop."""

    def __init__(self, channels: int):
        super().__init__()
        self.net = nn.Sequential(
            _conv_bn(3, 32, 2), _conv_bn(32, 64, 2), _conv_bn(64, 64),
            _conv_bn(64, 128, 2), _conv_bn(128, channels),
        )  # fmt: skip

    def forward(self, img: torch.Tensor, choose: torch.Tensor) -> torch.Tensor:
        """img (B, 3, S, S), choose (B, N) flat pixel indices -> (B, C, N)."""
        size = img.shape[-1]
        rows = torch.div(choose, size, rounding_mode="floor")
        cols = choose - rows * size
        grid = torch.stack([cols, rows], dim=-1).to(img.dtype)
        grid = (grid + 0.5) / size * 2.0 - 1.0  # pixel centres in [-1, 1]
        feat = self.net(img)
        out = F.grid_sample(feat, grid[:, :, None, :], align_corners=False)
        return out[..., 0]


class SymmetryNet(nn.Module):
    """Colour CNN + PointNet, spatially weighted pooling, point-wise multi-slot heads."""

    def __init__(self, config: ModelConfig | None = None):
        super().__init__()
        self.config = cfg = config or ModelConfig()
        self.color = ColorEncoder(cfg.color_channels) if cfg.use_rgb else None
        self.geometry = _mlp([3, 64, 128, 256])
        fused_in = 256 + (cfg.color_channels if cfg.use_rgb else 0)
        self.fuse = _mlp([fused_in, 256])
        self.global_feat = nn.Conv1d(256, cfg.global_dim, 1)
        self.pool_score = nn.Conv1d(256, cfg.global_dim, 1)
        self.head = _mlp([256 + cfg.global_dim, 512, 256, FEATURE_DIM])
        mr, ma, r = cfg.num_reflections, cfg.num_rotations, cfg.max_order
        self.sizes = {
            "type": 4,
            "centre": 3,
            "ref_presence": mr,
            "ref_foot": 3 * mr,
            "ref_counterpart": 3 * mr,
            "ref_normal": 3 * mr if cfg.explicit_normals else 0,
            "rot_presence": ma,
            "rot_foot": 3 * ma,
            "rot_axis": 3 * ma,
            "rot_order": r * ma,
        }
        if cfg.counterparts:
            self.sizes.update({"ref_embed": 2 * cfg.embed_dim * mr})
            self.sizes.update({"rot_embed": 2 * cfg.embed_dim * ma})
        self.out = nn.Conv1d(FEATURE_DIM, sum(self.sizes.values()), 1)

    def forward(
        self, img: torch.Tensor, points: torch.Tensor, choose: torch.Tensor, matches: bool = True
    ) -> PointPredictions:
        """img (B, 3, S, S) normalised crop, points (B, N, 3) camera frame metres, choose (B, N).

        Returns the point-wise predictions (see :class:`PointPredictions`); the (N x N)
        counterpart heat maps only when ``matches`` (training needs them, inference does not).
        """
        if points.ndim != 3 or points.shape[-1] != 3:
            raise ValueError(f"points must be (B, N, 3), got {tuple(points.shape)}")
        if choose.shape != points.shape[:2]:
            raise ValueError(f"choose must be (B, N) = {tuple(points.shape[:2])}")
        cfg = self.config
        b, n, _ = points.shape
        unit = cfg.length_unit
        centred = (points - points.mean(dim=1, keepdim=True)) / unit
        # Channel-last (B, N, C) throughout: the 1x1 convolutions as matrix products.
        local = _point_mlp(self.geometry, centred)  # (B, N, 256)
        if self.color is not None:
            local = torch.cat([local, self.color(img, choose).transpose(1, 2)], dim=2)
        local = _point_mlp(self.fuse, local)
        weights = torch.softmax(_pointwise(self.pool_score, local), dim=1)  # over points
        pooled = (_pointwise(self.global_feat, local) * weights).sum(dim=1)  # (B, global)
        feat = _point_mlp(self.head, local, pooled)  # on [local, pooled]: (B, N, FEATURE_DIM)
        sizes = dict(self.sizes)
        if not matches:  # the heat-map embeddings (the last outputs) are not needed
            sizes.pop("ref_embed", None)
            sizes.pop("rot_embed", None)
        total = sum(sizes.values())
        bias = self.out.bias
        assert bias is not None
        raw = F.linear(feat, self.out.weight[:total, :, 0], bias[:total])
        parts = dict(zip(sizes, torch.split(raw, list(sizes.values()), dim=2), strict=True))
        mr, ma = cfg.num_reflections, cfg.num_rotations
        ref_foot = parts["ref_foot"].reshape(b, n, mr, 3) * unit
        ref_cp = parts["ref_counterpart"].reshape(b, n, mr, 3) * unit
        if cfg.explicit_normals:
            ref_normal = F.normalize(parts["ref_normal"].reshape(b, n, mr, 3), dim=-1, eps=1e-8)
        else:
            ref_normal = F.normalize(ref_cp, dim=-1, eps=1e-8)
        rot_foot = parts["rot_foot"].reshape(b, n, ma, 3) * unit
        rot_axis = F.normalize(parts["rot_axis"].reshape(b, n, ma, 3), dim=-1, eps=1e-8)
        ref_match = rot_match = None
        if cfg.counterparts and matches:
            geo: tuple[torch.Tensor, ...] = (ref_cp, rot_foot, rot_axis)
            if cfg.detach_match:
                geo = tuple(g.detach() for g in geo)
            ref_match = self._reflection_match(points, geo[0], parts["ref_embed"])
            rot_match = self._orbit_match(points, geo[1], geo[2], parts["rot_embed"])
        return PointPredictions(
            type_logits=parts["type"],
            centre=parts["centre"] * unit,
            ref_presence=parts["ref_presence"],
            ref_foot=ref_foot,
            ref_counterpart=ref_cp,
            ref_normal=ref_normal,
            ref_match=ref_match,
            rot_presence=parts["rot_presence"],
            rot_foot=rot_foot,
            rot_axis=rot_axis,
            rot_order=parts["rot_order"].reshape(b, n, ma, cfg.max_order),
            rot_match=rot_match,
            feature=feat,
        )

    def _embeddings(self, embed: torch.Tensor, slots: int) -> tuple[torch.Tensor, torch.Tensor]:
        b, n, _ = embed.shape
        e = embed.reshape(b, n, slots, 2, self.config.embed_dim).permute(0, 2, 3, 1, 4)
        return e[:, :, 0], e[:, :, 1]  # (B, M, N, E) each

    def _reflection_match(self, points, counterpart, embed) -> torch.Tensor:
        """Logits (B, Mr, N, J): learned similarity minus the squared distance of P_j to the
        predicted counterpart Q_i (in units of match_sigma)."""
        a, c = self._embeddings(embed, self.config.num_reflections)
        cols = match_columns(points.shape[1], self.config.match_points)
        q = (points[:, :, None, :] + counterpart).transpose(1, 2)  # (B, Mr, N, 3)
        pj = points[:, None, cols].expand(-1, q.shape[1], -1, -1)  # (B, Mr, J, 3)
        d2 = torch.cdist(q, pj) ** 2
        sim = a @ c[:, :, cols].transpose(-1, -2) / self.config.embed_dim**0.5
        return sim - d2 / self.config.match_sigma**2

    def _orbit_match(self, points, foot, axis, embed) -> torch.Tensor:
        """Logits (B, Ma, N, J): learned similarity minus the squared distance of P_j to the
        orbit circle of P_i about the predicted axis (through O_i, direction a_i)."""
        a, c = self._embeddings(embed, self.config.num_rotations)
        cols = match_columns(points.shape[1], self.config.match_points)
        c = c[:, :, cols]
        o = (points[:, :, None, :] + foot).transpose(1, 2)  # (B, Ma, N, 3)
        ax = axis.transpose(1, 2)  # (B, Ma, N, 3)
        rel = points[:, None, None, cols, :] - o[:, :, :, None, :]  # (B, Ma, Ni, J, 3)
        h_j = (rel * ax[:, :, :, None, :]).sum(-1)
        r_j = torch.linalg.vector_norm(rel - h_j[..., None] * ax[:, :, :, None, :], dim=-1)
        own = points[:, None] - o  # (B, Ma, N, 3): P_i - O_i
        h_i = (own * ax).sum(-1, keepdim=True)
        r_i = torch.linalg.vector_norm(own - h_i * ax, dim=-1)[..., None]
        d2 = (h_j - h_i) ** 2 + (r_j - r_i) ** 2
        sim = a @ c.transpose(-1, -2) / self.config.embed_dim**0.5
        return sim - d2 / self.config.match_sigma**2
