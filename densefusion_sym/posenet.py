"""DenseFusion-style networks with symmetry features: PoseNet (dense per-point pose) and
PoseRefineNet (iterative refinement).

Layout as released (REFERENCE.md): a per-pixel colour embedding (here the small
fully-convolutional encoder of :mod:`symmetrynet.model`, sampled at each point's pixel),
PointNet geometry fused with it per point at two depths (128 + 256 channels), a 1024 global
feature averaged over the points and repeated, so 1408 channels a point; heads 640-256-128 to a
quaternion (w, x, y, z), a translation offset from the point and a confidence, one output group
per class, chosen per sample (any batch size). With symmetry features on (see
:mod:`densefusion_sym.symfeatures`), each point's own symmetry features go through a per-point
MLP into that point's feature (``sym_point_input``; in the refiner, expressed in the current
estimate's frame, before its global feature), and/or the summary of SymmetryNet's predictions
goes through an MLP and is concatenated to every point's feature before the heads and to the
refiner's global feature (``sym_input``, the paper's design).

Conventions: camera frame, metres; points (B, N, 3); class indices 0-based internally
(``class_id - 1``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import cast

import torch
from pytorch_kinematics.transforms import matrix_to_quaternion, rotation_6d_to_matrix
from torch import nn

from densefusion_sym.correspondence import weighted_kabsch
from densefusion_sym.pose import Pose, quaternion_rotation
from symmetrynet.model import ColorEncoder

ROTATIONS = ("quaternion", "6d")
"""Rotation parametrisations of the estimator's head, with their widths in :data:`WIDTH`."""
WIDTH = {"quaternion": 4, "6d": 6}
OUTPUTS = ("pose", "coordinates")
"""What the estimator's points predict: their own poses, or their model coordinates."""


@dataclass
class PoseNetConfig:
    """Sizes of the pose networks (saved in every checkpoint).

    Attributes:
        num_objects: classes; one head output group each.
        color_channels: colour embedding per point (DenseFusion: 32).
        sym_input: length of the symmetry summary vector; 0 = no summary features.
        sym_feature: width of the symmetry-feature MLP's output.
        sym_point_input: length of each point's symmetry features; 0 = none per point.
        sym_point_feature: width of the per-point symmetry MLP's output.
        rotation: with ``output="pose"``, what the rotation head gives per point:
            "quaternion" (4 numbers, DenseFusion) or "6d" (two columns of the matrix,
            Gram-Schmidt orthonormalised: the continuous representation of Zhou et al. 2019).
        output: "coordinates" (every point regresses its position on the model, metres, and
            the pose is the confidence-weighted least-squares fit of those coordinates to the
            points; the rotation head gives the coordinates, there is no translation head; see
            :mod:`densefusion_sym.correspondence`) or "pose" (every point regresses a rotation
            and a translation offset and the most confident point's pose is the estimate:
            DenseFusion's design). Measured on the can-it-learn frames
            (``scripts/can_it_learn.py``, 40 epochs): median rotation error 19 degrees against
            45-74 for "pose". Checkpoints saved before the option are "pose".
        centre: the geometry branch sees the cloud minus its mean (as the refiner sees it in
            the estimate's frame) instead of absolute camera coordinates; the translation
            stays in the camera frame. In a bfloat16 forward an absolute coordinate of 0.5-1 m
            is rounded to 4 mm (8 mm beyond), a centred one (within 0.15 m) to 1 mm.
            Checkpoints saved before the option are not centred.
    """

    num_objects: int = 21
    color_channels: int = 32
    sym_input: int = 0
    sym_feature: int = 128
    sym_point_input: int = 0
    sym_point_feature: int = 64
    rotation: str = "quaternion"
    output: str = "coordinates"
    centre: bool = True

    def __post_init__(self) -> None:
        if self.rotation not in ROTATIONS:
            raise ValueError(f"rotation must be one of {ROTATIONS}, got {self.rotation!r}")
        if self.output not in OUTPUTS:
            raise ValueError(f"output must be one of {OUTPUTS}, got {self.output!r}")
        if self.num_objects < 1:
            raise ValueError(f"num_objects must be >= 1, got {self.num_objects}")
        if self.sym_input < 0 or self.sym_feature < 1:
            raise ValueError("sym_input must be >= 0 and sym_feature >= 1")
        if self.sym_point_input < 0 or self.sym_point_feature < 1:
            raise ValueError("sym_point_input must be >= 0 and sym_point_feature >= 1")

    @property
    def sym_dim(self) -> int:
        """Channels the symmetry summary adds (0 without it)."""
        return self.sym_feature if self.sym_input else 0

    @property
    def sym_point_dim(self) -> int:
        """Channels the per-point symmetry features add to each point (0 without them)."""
        return self.sym_point_feature if self.sym_point_input else 0


@dataclass
class PoseOutput:
    """Dense predictions of :class:`PoseNet` for the selected class of each sample.

    Attributes:
        R: (B, N, 3, 3) rotations.
        quaternion: (B, N, 4) unit wxyz rotations (sign not standardised); with the 6D head,
            those of ``R``.
        translation: (B, N, 3) metres: each point plus its predicted offset.
        confidence: (B, N) in (0, 1).
        embedding: (B, N, C) per-point colour embedding (the refiner reuses it).
        coordinates: (B, N, 3) each point's predicted model coordinates, metres, with
            ``output="coordinates"`` (then every point carries the one fitted pose), else None.
    """

    R: torch.Tensor
    quaternion: torch.Tensor
    translation: torch.Tensor
    confidence: torch.Tensor
    embedding: torch.Tensor
    coordinates: torch.Tensor | None = None

    def rotation(self) -> torch.Tensor:
        """(B, N, 3, 3)."""
        return self.R


def _conv(cin: int, cout: int) -> nn.Linear:
    """A per-point layer on channel-last (B, N, C) features: the released 1x1 Conv1d as a
    Linear (the same function; several times faster on CPU, forward and backward)."""
    return nn.Linear(cin, cout)


def _head(cin: int, cout: int) -> nn.Sequential:
    return nn.Sequential(
        _conv(cin, 640), nn.ReLU(True), _conv(640, 256), nn.ReLU(True),
        _conv(256, 128), nn.ReLU(True), _conv(128, cout),
    )  # fmt: skip


def _split_head(head: nn.Sequential, local: torch.Tensor, shared: torch.Tensor) -> torch.Tensor:
    """``head`` applied to every point's [local, shared] features without repeating ``shared``
    over the points: the first layer W [local; shared] + b = W_l local + (W_s shared + b), its
    shared part computed once a sample (the same function; the repeated 1024 pooled + symmetry
    channels were three quarters of the per-point work).

    local (B, N, L), shared (B, G) with L + G the head's input width -> (B, N, out)."""
    first = cast(nn.Linear, head[0])
    split = local.shape[-1]
    per_sample = nn.functional.linear(shared, first.weight[:, split:], first.bias)  # (B, 640)
    x = nn.functional.linear(local, first.weight[:, :split]) + per_sample[:, None]
    return head[1:](x)


def symmetry_mlp(cin: int, cout: int) -> nn.Sequential:
    """The MLP from the symmetry summary to the symmetry features."""
    return nn.Sequential(nn.Linear(cin, 256), nn.ReLU(True), nn.Linear(256, cout), nn.ReLU(True))


def _widen(x: torch.Tensor) -> torch.Tensor:
    """A head output in at least float32 (a mixed-precision forward gives bfloat16 or
    float16): the poses built from it are composed and compared in full precision."""
    return x.float() if x.dtype in (torch.float16, torch.bfloat16) else x


def _checked(x: torch.Tensor | None, shape: tuple[int, ...], name: str) -> torch.Tensor:
    if x is None or tuple(x.shape) != shape:
        got = None if x is None else tuple(x.shape)
        raise ValueError(f"{name} must be {shape}, got {got}")
    return x


def _pick(x: torch.Tensor, class_index: torch.Tensor, size: int) -> torch.Tensor:
    """x (B, ..., K * size) -> the group of each sample's class, (B, ..., size)."""
    b = x.shape[0]
    groups = x.reshape(*x.shape[:-1], -1, size)  # (B, ..., K, size)
    index = class_index.reshape(b, *([1] * (x.ndim - 1)), 1).expand(*x.shape[:-1], 1, size)
    return groups.gather(-2, index).squeeze(-2)


def _check_class(class_index: torch.Tensor, num_objects: int, batch: int) -> None:
    if class_index.shape != (batch,):
        raise ValueError(f"class_index must be ({batch},), got {tuple(class_index.shape)}")
    if len(class_index) and (int(class_index.min()) < 0 or int(class_index.max()) >= num_objects):
        raise ValueError(
            f"class_index must be in [0, {num_objects}) (class id - 1), got {class_index.tolist()}"
        )


class PoseNet(nn.Module):
    """Dense per-point 6D pose with confidences (DenseFusion's estimator)."""

    def __init__(self, config: PoseNetConfig | None = None):
        super().__init__()
        self.config = cfg = config or PoseNetConfig()
        c, k = cfg.color_channels, cfg.num_objects
        self.color = ColorEncoder(c)
        self.conv1, self.e_conv1 = _conv(3, 64), _conv(c, 64)
        self.conv2, self.e_conv2 = _conv(64, 128), _conv(64, 128)
        self.conv5, self.conv6 = _conv(256, 512), _conv(512, 1024)
        self.sym_mlp = symmetry_mlp(cfg.sym_input, cfg.sym_feature) if cfg.sym_input else None
        self.sym_point_mlp = (
            symmetry_mlp(cfg.sym_point_input, cfg.sym_point_feature)
            if cfg.sym_point_input
            else None
        )
        width = 1408 + cfg.sym_dim + cfg.sym_point_dim
        coordinates = cfg.output == "coordinates"
        self.rot_head = _head(width, (3 if coordinates else WIDTH[cfg.rotation]) * k)
        self.trans_head = None if coordinates else _head(width, 3 * k)
        self.conf_head = _head(width, k)
        self.relu = nn.ReLU(True)

    def forward(
        self,
        img: torch.Tensor,
        points: torch.Tensor,
        choose: torch.Tensor,
        class_index: torch.Tensor,
        symmetry: torch.Tensor | None = None,
        symmetry_points: torch.Tensor | None = None,
    ) -> PoseOutput:
        """img (B, 3, S, S), points (B, N, 3) metres, choose (B, N) crop pixel indices,
        class_index (B,) 0-based, symmetry (B, sym_input) summary vector or None,
        symmetry_points (B, N, sym_point_input) per-point symmetry features or None."""
        if points.ndim != 3 or points.shape[-1] != 3:
            raise ValueError(f"points must be (B, N, 3), got {tuple(points.shape)}")
        b, n = points.shape[:2]
        _check_class(class_index, self.config.num_objects, b)
        emb = self.color(img, choose).transpose(1, 2)  # (B, N, C)
        geometry = points - points.mean(dim=1, keepdim=True) if self.config.centre else points
        x = self.relu(self.conv1(geometry))
        e = self.relu(self.e_conv1(emb))
        feat1 = torch.cat([x, e], dim=-1)  # 128
        x = self.relu(self.conv2(x))
        e = self.relu(self.e_conv2(e))
        feat2 = torch.cat([x, e], dim=-1)  # 256
        x = self.relu(self.conv6(self.relu(self.conv5(feat2))))
        shared = [x.mean(dim=1)]  # (B, 1024), the same for every point
        per_point = [feat1, feat2]
        if self.sym_mlp is not None:
            summary = _checked(symmetry, (b, self.config.sym_input), "symmetry")
            shared.append(self.sym_mlp(summary))
        if self.sym_point_mlp is not None:
            shape = (b, n, self.config.sym_point_input)
            features = _checked(symmetry_points, shape, "symmetry_points")
            per_point.append(self.sym_point_mlp(features))
        # Each point's feature is [feat1, feat2, (point symmetry), pooled, (symmetry)]: 1408 +
        # sym_point_dim + sym_dim channels, fed to the heads without repeating the shared part.
        local, glob = torch.cat(per_point, dim=-1), torch.cat(shared, dim=-1)
        conf = _widen(_pick(_split_head(self.conf_head, local, glob), class_index, 1)[..., 0])
        confidence = torch.sigmoid(conf)
        if self.trans_head is None:
            coords = _widen(_pick(_split_head(self.rot_head, local, glob), class_index, 3))
            R, t = weighted_kabsch(coords, points.to(coords.dtype), confidence.detach())
            dense_R, dense_t = R[:, None].expand(b, n, 3, 3), t[:, None].expand(b, n, 3)
            q = matrix_to_quaternion(R)[:, None].expand(b, n, 4)
            return PoseOutput(dense_R, q, dense_t, confidence, emb, coords)
        width = WIDTH[self.config.rotation]
        r = _widen(_pick(_split_head(self.rot_head, local, glob), class_index, width))
        if self.config.rotation == "6d":
            R = rotation_6d_to_matrix(r)
            q = matrix_to_quaternion(R)
        else:
            q = r / torch.linalg.vector_norm(r, dim=-1, keepdim=True).clamp_min(1e-8)
            R = quaternion_rotation(q)
        offset = _widen(_pick(_split_head(self.trans_head, local, glob), class_index, 3))
        return PoseOutput(R, q, points + offset, confidence, emb)


class PoseRefineNet(nn.Module):
    """One refinement step: the residual pose of the cloud seen in the current estimate's
    frame (DenseFusion's PoseRefineNet)."""

    def __init__(self, config: PoseNetConfig | None = None):
        super().__init__()
        self.config = cfg = config or PoseNetConfig()
        c, k = cfg.color_channels, cfg.num_objects
        self.conv1, self.e_conv1 = _conv(3, 64), _conv(c, 64)
        self.conv2, self.e_conv2 = _conv(64, 128), _conv(64, 128)
        self.conv5, self.conv6 = _conv(384 + cfg.sym_point_dim, 512), _conv(512, 1024)
        self.sym_mlp = symmetry_mlp(cfg.sym_input, cfg.sym_feature) if cfg.sym_input else None
        self.sym_point_mlp = (
            symmetry_mlp(cfg.sym_point_input, cfg.sym_point_feature)
            if cfg.sym_point_input
            else None
        )
        width = 1024 + cfg.sym_dim
        self.rot_head = nn.Sequential(
            nn.Linear(width, 512), nn.ReLU(True), nn.Linear(512, 128), nn.ReLU(True),
            nn.Linear(128, 4 * k),
        )  # fmt: skip
        self.trans_head = nn.Sequential(
            nn.Linear(width, 512), nn.ReLU(True), nn.Linear(512, 128), nn.ReLU(True),
            nn.Linear(128, 3 * k),
        )  # fmt: skip
        self.relu = nn.ReLU(True)
        # Start near the identity refinement so that early refiner steps do not undo the
        # estimate (the released code starts from random residual rotations).
        starts = ((self.rot_head, (1.0, 0.0, 0.0, 0.0)), (self.trans_head, (0.0, 0.0, 0.0)))
        for head, identity in starts:
            last = cast(nn.Linear, head[-1])  # both heads end in the nn.Linear above
            nn.init.normal_(last.weight, std=1e-3)
            with torch.no_grad():
                last.bias.copy_(torch.tensor(identity).repeat(k))

    def forward(
        self,
        points: torch.Tensor,
        embedding: torch.Tensor,
        class_index: torch.Tensor,
        symmetry: torch.Tensor | None = None,
        symmetry_points: torch.Tensor | None = None,
    ) -> Pose:
        """points (B, N, 3) in the current estimate's frame, embedding (B, N, C) from PoseNet,
        class_index (B,), symmetry (B, sym_input) summary and symmetry_points
        (B, N, sym_point_input) per-point features in the estimate's frame, or None.
        Returns the refinement (R_r, t_r) to compose as T_est @ T_r."""
        b, n = points.shape[:2]
        _check_class(class_index, self.config.num_objects, b)
        x = self.relu(self.conv1(points))
        e = self.relu(self.e_conv1(embedding))
        feat1 = torch.cat([x, e], dim=-1)
        x = self.relu(self.conv2(x))
        e = self.relu(self.e_conv2(e))
        feat2 = torch.cat([x, e], dim=-1)
        parts = [feat1, feat2]  # 384
        if self.sym_point_mlp is not None:
            shape = (b, n, self.config.sym_point_input)
            features = _checked(symmetry_points, shape, "symmetry_points")
            parts.append(self.sym_point_mlp(features))
        x = self.relu(self.conv6(self.relu(self.conv5(torch.cat(parts, dim=-1)))))
        feat = x.mean(dim=1)  # (B, 1024)
        if self.sym_mlp is not None:
            summary = _checked(symmetry, (b, self.config.sym_input), "symmetry")
            feat = torch.cat([feat, self.sym_mlp(summary)], dim=1)
        q = _pick(self.rot_head(feat), class_index, 4)
        t = _widen(_pick(self.trans_head(feat), class_index, 3))
        return Pose(quaternion_rotation(q), t)
