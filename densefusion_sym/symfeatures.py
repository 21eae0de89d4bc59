"""A fixed-size, differentiable summary of SymmetryNet's point-wise predictions, the input of
the pose network's symmetry-feature MLP (the paper's Applications section).

For each output slot (M_ref reflection slots, then M_rot rotation slots) the summary holds:
- ``confidence``: the mean over points of the point's slot confidence c_i = sigmoid(presence)
  x P(symmetry type includes the slot's type), the same confidence the predictor clusters;
- ``outer``: the confidence-weighted mean of n_i n_i^T of the points' plane normals (axis
  directions): sign-free (n and -n are the same plane) and smooth, its top eigenvector is the
  slot's direction and its spread says how much the points agree;
- ``point``: the confidence-weighted mean of the points' feet on the plane (axis), relative to
  the cloud's centroid;
- ``order``: the mean order probabilities (continuous, 2..R) for rotation slots, zero for
  reflection slots.

:class:`SymmetryPointFeatures` holds the same quantities for every point, before the
averaging (the per-point design): each point's slot confidences, n n^T of its normals (axes),
its foot on each plane (axis) relative to the point itself, and its order probabilities.

Conventions: camera frame, metres, column vectors. :meth:`SymmetrySummary.in_frame` carries
the summary into a frame whose axes are the columns of R (the current pose estimate's, for the
refiner): directions d -> R^T d, so outer -> R^T outer R and point -> R^T point.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from symmetrynet.model import TYPE_BOTH, TYPE_REFLECTION, TYPE_ROTATION, PointPredictions

LENGTH_UNIT = 0.1
"""Metres per unit of the summary's points in :meth:`SymmetrySummary.vector`."""
MAX_OFFSET = 0.3
"""Metres: a point's offset to its foot on a plane (axis) is shortened to this length at most,
the size of the largest YCB-Video object. Measured with the step-1 SymmetryNet (shipped until
the fine-tune) and the 0.1 m depth gate, the offsets stay under 0.11 m on the real development
frames and 0.14 m on realistic renders, so the bound only stops an offset predicted for a
stray point from growing without limit (without the gate: up to 0.25 m real, 0.39 m
rendered)."""


def _bounded(v: torch.Tensor, limit: float) -> torch.Tensor:
    """Vectors v (..., 3) shortened to at most ``limit`` long (direction kept)."""
    norm = torch.linalg.vector_norm(v, dim=-1, keepdim=True)
    return v * (limit / norm.clamp_min(limit))


@dataclass
class SymmetrySummary:
    """Per-slot summary of one batch (S = M_ref + M_rot slots, R order classes).

    Attributes:
        confidence: (B, S) in [0, 1].
        outer: (B, S, 3, 3) symmetric, trace <= 1.
        point: (B, S, 3) metres, relative to the cloud's centroid.
        order: (B, S, R) probabilities (zeros for reflection slots).
    """

    confidence: torch.Tensor
    outer: torch.Tensor
    point: torch.Tensor
    order: torch.Tensor

    def in_frame(self, R: torch.Tensor) -> SymmetrySummary:
        """The summary in the frame of the columns of R (B, 3, 3)."""
        Rt = R.transpose(-1, -2)[:, None]
        return SymmetrySummary(
            confidence=self.confidence,
            outer=Rt @ self.outer @ R[:, None],
            point=(Rt @ self.point[..., None])[..., 0],
            order=self.order,
        )

    def detach(self) -> SymmetrySummary:
        return SymmetrySummary(
            self.confidence.detach(), self.outer.detach(), self.point.detach(), self.order.detach()
        )

    def vector(self) -> torch.Tensor:
        """(B, F) flat features, F = S x (1 + 9 + 3 + R); points in units of ``LENGTH_UNIT``."""
        b, s = self.confidence.shape
        parts = [
            self.confidence[..., None],
            self.outer.reshape(b, s, 9),
            self.point / LENGTH_UNIT,
            self.order,
        ]
        return torch.cat(parts, dim=-1).reshape(b, -1)


@dataclass
class SymmetryPointFeatures:
    """Per-point, per-slot symmetry features of one batch (S slots, R order classes).

    Attributes:
        confidence: (B, N, S) in [0, 1], c_i of each point and slot.
        outer: (B, N, S, 3, 3) n n^T of the point's plane normal (axis direction).
        offset: (B, N, S, 3) metres, the point's foot on the plane (axis) minus the point, at
            most :data:`MAX_OFFSET` long.
        order: (B, N, S, R) probabilities (zeros for reflection slots).
    """

    confidence: torch.Tensor
    outer: torch.Tensor
    offset: torch.Tensor
    order: torch.Tensor

    def in_frame(self, R: torch.Tensor) -> SymmetryPointFeatures:
        """The features in the frame of the columns of R (B, 3, 3): directions d -> R^T d."""
        Rt = R.transpose(-1, -2)[:, None, None]
        return SymmetryPointFeatures(
            confidence=self.confidence,
            outer=Rt @ self.outer @ R[:, None, None],
            offset=(Rt @ self.offset[..., None])[..., 0],
            order=self.order,
        )

    def detach(self) -> SymmetryPointFeatures:
        return SymmetryPointFeatures(
            self.confidence.detach(), self.outer.detach(), self.offset.detach(), self.order.detach()
        )

    def vector(self) -> torch.Tensor:
        """(B, N, F) per-point features, F = :func:`summary_size` (the summary's layout per
        slot); offsets in units of ``LENGTH_UNIT``."""
        b, n, s = self.confidence.shape
        parts = [
            self.confidence[..., None],
            self.outer.reshape(b, n, s, 9),
            self.offset / LENGTH_UNIT,
            self.order,
        ]
        return torch.cat(parts, dim=-1).reshape(b, n, -1)


def summary_size(num_reflections: int, num_rotations: int, max_order: int) -> int:
    """Length of :meth:`SymmetrySummary.vector` for a SymmetryNet configuration."""
    return (num_reflections + num_rotations) * (1 + 9 + 3 + max_order)


def _weighted(x: torch.Tensor, w: torch.Tensor) -> torch.Tensor:
    """Mean over points (dim 1) of x (B, N, S, ...) with weights w (B, N, S)."""
    w = w / w.sum(dim=1, keepdim=True).clamp_min(1e-8)
    while w.ndim < x.ndim:
        w = w[..., None]
    return (x * w).sum(dim=1)


def point_features(pred: PointPredictions) -> SymmetryPointFeatures:
    """Every point's slot features from SymmetryNet's point-wise predictions; differentiable
    in every output it uses (presence, type, feet, normals, axes, orders)."""
    type_p = torch.softmax(pred.type_logits, dim=-1)
    p_ref = (type_p[..., TYPE_REFLECTION] + type_p[..., TYPE_BOTH])[..., None]
    p_rot = (type_p[..., TYPE_ROTATION] + type_p[..., TYPE_BOTH])[..., None]
    ref_c = torch.sigmoid(pred.ref_presence) * p_ref  # (B, N, Mr)
    rot_c = torch.sigmoid(pred.rot_presence) * p_rot  # (B, N, Ma)
    directions = torch.cat([pred.ref_normal, pred.rot_axis], dim=2)  # (B, N, S, 3)
    mr = ref_c.shape[2]
    order_p = torch.softmax(pred.rot_order, dim=-1)  # (B, N, Ma, R)
    order = torch.cat([order_p.new_zeros(*order_p.shape[:2], mr, order_p.shape[-1]), order_p], 2)
    return SymmetryPointFeatures(
        confidence=torch.cat([ref_c, rot_c], dim=2),
        outer=directions[..., :, None] * directions[..., None, :],
        offset=_bounded(torch.cat([pred.ref_foot, pred.rot_foot], dim=2), MAX_OFFSET),
        order=order,
    )


def summarize(
    points: torch.Tensor, pred: PointPredictions, features: SymmetryPointFeatures | None = None
) -> SymmetrySummary:
    """The summary of point-wise predictions for clouds ``points`` (B, N, 3), metres: the
    confidence-weighted means of :func:`point_features` (``features`` when already computed),
    the feet relative to the cloud's centroid.

    Differentiable in every output of the network that it uses (presence, type, feet, normals,
    axes, orders), so a pose loss on features built from it trains SymmetryNet too.
    """
    f = point_features(pred) if features is None else features
    centroid = points.mean(dim=1, keepdim=True)  # (B, 1, 3)
    feet = (points - centroid)[:, :, None] + f.offset  # (B, N, S, 3)
    return SymmetrySummary(
        confidence=f.confidence.mean(dim=1),
        outer=_weighted(f.outer, f.confidence),
        point=_weighted(feet, f.confidence),
        order=_weighted(f.order, f.confidence),
    )
