"""SymmetryNet losses (the paper's Eqs. point_loss, symmetry_loss, ref_reg, ref_cp, rot_reg,
rot_cp) with the optimal assignment of output slots to GT symmetries (Eq. assignment).

Conventions: camera frame, metres; every loss is a mean over points and samples.

Two shapes of the regression terms (``LossConfig.shape``):
- ``"robust"`` (default): distances through a smooth L1 (quadratic below ``huber_delta``,
  linear above), in units of ``huber_delta``; directions by their sign-free angle in units of
  ``angle_unit`` radians. Both keep their gradient at the errors of a few millimetres and
  degrees that decide whether a symmetry is found.
- ``"squared"``: the paper's squared distances in ``distance_unit`` and ``|1 - |cos||`` (whose
  gradients vanish as the errors shrink).
Both add the per-point symmetry-centre regression, weighted by ``w_centre``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import cast

import numpy as np
import torch
import torch.nn.functional as F
from scipy.optimize import linear_sum_assignment

from symmetrynet.geometry import reflection_benefit, rotation_benefit
from symmetrynet.model import PointPredictions
from symmetrynet.targets import Targets

BENEFIT_POINTS = 128
"""Points (a fixed stride of the cloud) used for the assignment benefit."""


@dataclass
class LossConfig:
    """Loss weights (saved in every checkpoint).

    Attributes:
        w_ref: weight of the reflection counterpart loss (paper 0.5).
        w_rot: weight of the rotation counterpart loss (paper 0.5).
        match_tolerance: metres; a point is a counterpart within it.
        distance_unit: metres; the squared distances of the regression terms are measured in
            it (the paper does not say). Smaller values weigh the regression terms up against
            the type and presence cross-entropies.
    """

    w_ref: float = 0.5
    w_rot: float = 0.5
    match_tolerance: float = 0.01
    distance_unit: float = 0.1
    shape: str = "robust"
    """"robust" (smooth L1 distances, angles) or "squared" (the paper's)."""
    huber_delta: float = 0.01
    """Metres; the robust distances are quadratic below it and measured in it."""
    angle_unit: float = 0.1
    """Radians; the robust direction term is the angle in this unit."""
    w_centre: float = 1.0
    """Weight of the symmetry-centre regression (0 = off)."""

    def __post_init__(self) -> None:
        if not self.distance_unit > 0:
            raise ValueError(f"distance_unit must be > 0 metres, got {self.distance_unit}")
        if self.shape not in LOSS_SHAPES:
            raise ValueError(f"shape must be one of {LOSS_SHAPES}, got {self.shape!r}")
        if not (self.huber_delta > 0 and self.angle_unit > 0):
            raise ValueError("huber_delta and angle_unit must be > 0")
        if not self.w_centre >= 0:
            raise ValueError(f"w_centre must be >= 0, got {self.w_centre}")


LOSS_SHAPES = ("robust", "squared")


def _safe_norm(v: torch.Tensor, eps: float = 1e-9) -> torch.Tensor:
    """||v|| over the last dim with a finite gradient at 0."""
    return torch.sqrt((v * v).sum(-1) + eps * eps) - eps


def distance_loss(error: torch.Tensor, config: LossConfig) -> torch.Tensor:
    """Loss (...) of error vectors (..., 3) in metres, of the configured shape."""
    if config.shape == "squared":
        return (error**2).sum(-1) / config.distance_unit**2
    d = _safe_norm(error) / config.huber_delta
    return torch.where(d < 1.0, 0.5 * d * d, d - 0.5)


def direction_loss(pred: torch.Tensor, target: torch.Tensor, config: LossConfig) -> torch.Tensor:
    """Sign-free loss (...) between unit directions (..., 3): n and -n are the same."""
    cos = (pred * target).sum(-1).abs()
    if config.shape == "squared":
        return (1 - cos).abs()
    sin = _safe_norm(torch.linalg.cross(pred, target.expand_as(pred)))
    return torch.atan2(sin, cos) / config.angle_unit


def _principal(directions: torch.Tensor) -> torch.Tensor:
    """Sign-free mean direction (..., 3) of unit vectors (..., N, 3): the top eigenvector of
    sum v v^T."""
    scatter = directions.transpose(-1, -2) @ directions
    return torch.linalg.eigh(scatter).eigenvectors[..., -1]


def predicted_centre(points: torch.Tensor, pred: PointPredictions) -> torch.Tensor:
    """The object's symmetry centre (B, 3): the mean over points of P_i + (C - P_i)^."""
    return (points + pred.centre).mean(dim=1)


def slot_reflections(points: torch.Tensor, pred: PointPredictions):
    """One plane per reflection slot (detached): (B, Mr, 3) points (the predicted centre)
    and normals."""
    with torch.no_grad():
        normals = _principal(pred.ref_normal.transpose(1, 2))
        return predicted_centre(points, pred)[:, None].expand_as(normals), normals


def slot_rotations(points: torch.Tensor, pred: PointPredictions):
    """One axis per rotation slot (detached): (B, Ma, 3) points (the predicted centre) and
    directions."""
    with torch.no_grad():
        axes = _principal(pred.rot_axis.transpose(1, 2))
        return predicted_centre(points, pred)[:, None].expand_as(axes), axes


def assign(benefit: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
    """Optimal assignment per sample (Hungarian, maximising the total benefit).

    Args:
        benefit: (B, M, K) benefit of matching output slot m to GT symmetry k.
        valid: (B, K) which GT symmetries exist.

    Returns:
        (B, M) long: the GT index assigned to each slot, -1 for none.
    """
    out = torch.full(benefit.shape[:2], -1, dtype=torch.long)
    b_np = benefit.detach().cpu().double().numpy()
    v_np = valid.detach().cpu().numpy().astype(bool)
    for b in range(b_np.shape[0]):
        cols = np.flatnonzero(v_np[b])
        if cols.size == 0 or b_np.shape[1] == 0:
            continue
        rows, picked = linear_sum_assignment(b_np[b][:, cols], maximize=True)
        out[b, torch.from_numpy(rows)] = torch.from_numpy(cols[picked])
    return out.to(benefit.device)


_NO_MATCH_TARGETS = (
    "the model predicts counterpart heat maps but the targets have no labels for them "
    "(build_targets with matches=False)"
)


def _gather(x: torch.Tensor, index: torch.Tensor) -> torch.Tensor:
    """x (B, K, ...) gathered at index (B, M) (clamped at 0) -> (B, M, ...)."""
    idx = index.clamp(min=0)
    return x[torch.arange(x.shape[0], device=x.device)[:, None], idx]


def symmetry_loss(
    points: torch.Tensor,
    pred: PointPredictions,
    targets: Targets,
    config: LossConfig,
    normal_term: bool = True,
) -> dict[str, torch.Tensor]:
    """The total loss and its parts (each a scalar tensor, shape ()) of points (B, N, 3) and
    the predictions and targets of those points. ``"total"`` is differentiable.

    L_i = L_type + L_presence + sum over assigned reflection slots of
    (d^2(O_i, O^_i) + w_ref [mean_j BCE(p_ij, p^_ij) + d^2(Q_i, Q^_i)]) + sum over assigned
    rotation slots of (d^2(O_i, O^_i) + |1 - |n_i . n^_i|| + w_rot [mean_j BCE + CE(order)]).
    Without counterpart heat maps (ablation) the BCE terms are left out; the counterpart
    regression and the order term stay. Distances and angles take ``config.shape`` (see the
    module docstring); ``"centre"`` is the symmetry-centre regression. With ``normal_term``
    (the model's explicit normals) each assigned reflection slot also gets the direction term
    that the paper uses for axes.
    """
    b, n, _ = points.shape
    sub = points[:, :: max(1, n // BENEFIT_POINTS)]
    parts: dict[str, torch.Tensor] = {}
    parts["type"] = F.cross_entropy(
        pred.type_logits.reshape(b * n, -1), targets.type.repeat_interleave(n)
    )

    mr = pred.ref_presence.shape[-1]
    ref_assigned = torch.full((b, mr), -1, dtype=torch.long, device=points.device)
    if mr and targets.ref_valid.shape[1]:
        p_m, n_m = slot_reflections(points, pred)
        benefit = reflection_benefit(sub, p_m, n_m, targets.ref_point, targets.ref_normal)
        ref_assigned = assign(torch.nan_to_num(benefit), targets.ref_valid)
    ma = pred.rot_presence.shape[-1]
    rot_assigned = torch.full((b, ma), -1, dtype=torch.long, device=points.device)
    if ma and targets.rot_valid.shape[1]:
        p_m, a_m = slot_rotations(points, pred)
        benefit = rotation_benefit(sub, p_m, a_m, targets.rot_point, targets.rot_axis)
        rot_assigned = assign(torch.nan_to_num(benefit), targets.rot_valid)

    present = torch.cat([ref_assigned >= 0, rot_assigned >= 0], dim=1).to(points.dtype)
    logits = torch.cat([pred.ref_presence, pred.rot_presence], dim=2)
    parts["presence"] = F.binary_cross_entropy_with_logits(
        logits, present[:, None].expand_as(logits)
    )

    if config.w_centre > 0:
        parts["centre"] = (
            config.w_centre * distance_loss(pred.centre - targets.centre_offset, config).mean()
        )
    ref_w = (ref_assigned >= 0).to(points.dtype)  # (B, Mr)
    if mr:
        foot = _gather(targets.ref_foot, ref_assigned).transpose(1, 2)  # (B, N, Mr, 3)
        cp = _gather(targets.ref_counterpart, ref_assigned).transpose(1, 2)
        reg = distance_loss(pred.ref_foot - foot, config)  # (B, N, Mr)
        if normal_term:
            normal = _gather(targets.ref_normal, ref_assigned)[:, None]  # (B, 1, Mr, 3)
            reg = reg + direction_loss(pred.ref_normal, normal, config)
        parts["ref_reg"] = (reg.mean(1) * ref_w).sum(1).mean()
        ref_cp = distance_loss(pred.ref_counterpart - cp, config).mean(1)  # (B, Mr)
        if pred.ref_match is not None:
            if targets.ref_match is None:
                raise ValueError(_NO_MATCH_TARGETS)
            labels = _gather(targets.ref_match, ref_assigned).to(points.dtype)
            bce = F.binary_cross_entropy_with_logits(pred.ref_match, labels, reduction="none")
            ref_cp = ref_cp + bce.mean(dim=(2, 3))
        parts["ref_cp"] = config.w_ref * (ref_cp * ref_w).sum(1).mean()
    rot_w = (rot_assigned >= 0).to(points.dtype)
    if ma:
        foot = _gather(targets.rot_foot, rot_assigned).transpose(1, 2)  # (B, N, Ma, 3)
        axis = _gather(targets.rot_axis, rot_assigned)[:, None]  # (B, 1, Ma, 3)
        reg = distance_loss(pred.rot_foot - foot, config)
        reg = reg + direction_loss(pred.rot_axis, axis, config)
        parts["rot_reg"] = (reg.mean(1) * rot_w).sum(1).mean()
        order = _gather(targets.rot_order_class, rot_assigned)  # (B, Ma)
        order_ce = F.cross_entropy(
            pred.rot_order.permute(0, 3, 1, 2),
            order[:, None].expand(-1, n, -1),
            reduction="none",
        ).mean(1)  # (B, Ma)
        if pred.rot_match is not None:
            if targets.rot_match is None:
                raise ValueError(_NO_MATCH_TARGETS)
            labels = _gather(targets.rot_match, rot_assigned).to(points.dtype)
            bce = F.binary_cross_entropy_with_logits(pred.rot_match, labels, reduction="none")
            rot_cp = config.w_rot * (bce.mean(dim=(2, 3)) + order_ce)
        else:
            rot_cp = order_ce
        parts["rot_cp"] = (rot_cp * rot_w).sum(1).mean()
    # parts holds "type" and "presence" at least, so the sum is a tensor, never the 0 start
    parts["total"] = cast(torch.Tensor, sum(parts.values()))
    parts["ref_assigned"] = ref_assigned
    parts["rot_assigned"] = rot_assigned
    return parts
