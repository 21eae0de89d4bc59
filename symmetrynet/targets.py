"""Training targets of SymmetryNet from the GT symmetries of each sample (camera frame).

Conventions: metres, camera frame; GT symmetries arrive padded with validity masks, as
:class:`ycb_tools.dataset.PoseDataset` gives them: ``ref_point``/``ref_normal`` (B, K, 3),
``ref_valid`` (B, K); ``rot_point``/``rot_axis`` (B, A, 3), ``rot_order`` (B, A) (0 =
continuous), ``rot_valid`` (B, A). Order classes: 0 = continuous, c >= 1 = order c + 1.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch

from symmetrynet.geometry import reflect_points, rotate_points
from symmetrynet.model import (
    TYPE_BOTH,
    TYPE_NONE,
    TYPE_REFLECTION,
    TYPE_ROTATION,
    match_columns,
)
from ycb_tools.batch import Batch

CENTRE_PRIOR = 1e-4
"""Weight of the pull of the symmetry centre towards the model origin (see
:func:`symmetry_centre`): small, so the centre lies on every plane and axis where they meet in
a point and only the free directions take the origin."""


@dataclass
class Targets:
    """Per-GT-symmetry targets for every point (all detached).

    Attributes:
        type: (B,) symmetry-type class of each sample (none / reflection / rotation / both).
        centre: (B, 3) the symmetry centre (:func:`symmetry_centre`).
        centre_offset: (B, N, 3) the centre minus each point.
        ref_point, ref_normal: (B, K, 3) the GT planes (unit normals).
        rot_point: (B, A, 3) a point on each GT axis.
        ref_foot: (B, K, N, 3) foot of each point on GT plane k, minus the point.
        ref_counterpart: (B, K, N, 3) reflection of each point, minus the point.
        ref_match: (B, K, N, J) bool, P_j (the heat-map columns) is within ``tolerance`` of
            P_i's counterpart.
        ref_valid: (B, K).
        rot_foot: (B, A, N, 3) foot of each point on GT axis a, minus the point.
        rot_axis: (B, A, 3) unit axis.
        rot_order_class: (B, A) long.
        rot_match: (B, A, N, J) bool, P_j lies within ``tolerance`` of P_i's orbit.
        rot_valid: (B, A).
    """

    type: torch.Tensor
    centre: torch.Tensor
    centre_offset: torch.Tensor
    ref_point: torch.Tensor
    ref_normal: torch.Tensor
    rot_point: torch.Tensor
    ref_foot: torch.Tensor
    ref_counterpart: torch.Tensor
    ref_match: torch.Tensor | None
    ref_valid: torch.Tensor
    rot_foot: torch.Tensor
    rot_axis: torch.Tensor
    rot_order_class: torch.Tensor
    rot_match: torch.Tensor | None
    rot_valid: torch.Tensor


def order_class(order: torch.Tensor, max_order: int) -> torch.Tensor:
    """Orders (any shape, e.g. (B, Ka); 0 = continuous, k >= 2) -> classes of the same shape
    (0 = continuous, k - 1); orders above ``max_order`` are clamped to it."""
    return torch.where(order <= 0, 0, order.clamp(max=max_order) - 1)


def symmetry_centre(
    ref_point: torch.Tensor,
    ref_normal: torch.Tensor,
    ref_valid: torch.Tensor,
    rot_point: torch.Tensor,
    rot_axis: torch.Tensor,
    rot_valid: torch.Tensor,
    origin: torch.Tensor,
) -> torch.Tensor:
    """The point (B, 3) nearest to every valid plane (B, K, 3 point and unit normal) and axis
    (B, A, 3 point and unit direction) in the least-squares sense, pulled by
    ``CENTRE_PRIOR`` towards ``origin`` (B, 3), the model origin in the camera frame: where
    the symmetries meet in one point (every YCB object with two or more) that point; along the
    directions they leave free (one plane, one axis) the origin's; no symmetry: the origin."""
    eye = torch.eye(3, dtype=origin.dtype, device=origin.device)
    wr = ref_valid.to(origin.dtype)[..., None, None]
    wa = rot_valid.to(origin.dtype)[..., None, None]
    nn_t = ref_normal[..., :, None] * ref_normal[..., None, :] * wr  # (B, K, 3, 3)
    perp = (eye - rot_axis[..., :, None] * rot_axis[..., None, :]) * wa  # (B, A, 3, 3)
    lhs = nn_t.sum(1) + perp.sum(1) + CENTRE_PRIOR * eye
    rhs = (nn_t @ ref_point[..., None]).sum(1) + (perp @ rot_point[..., None]).sum(1)
    rhs = rhs + CENTRE_PRIOR * origin[..., None]
    return torch.linalg.solve(lhs, rhs)[..., 0]


def build_targets(
    points: torch.Tensor,
    batch: Batch,
    max_order: int,
    tolerance: float = 0.01,
    matches: bool = True,
    match_points: int = 0,
) -> Targets:
    """Targets for points (B, N, 3) from a batch's padded GT symmetries and GT translation
    ``batch.t`` (B, 3) (the model origin).

    Args:
        tolerance: metres; a point counts as a counterpart (or on the orbit) within it.
        matches: also build the (B, K, N, J) counterpart labels.
        match_points: J as in :func:`symmetrynet.model.match_columns` (0 = all N).
    """
    with torch.no_grad():
        pts = points[:, None]  # (B, 1, N, 3)
        ref_valid = batch.ref_valid.to(points.device)
        rot_valid = batch.rot_valid.to(points.device)
        # unused slots get a harmless unit direction so that every target stays finite
        n = _unit_or_z(batch.ref_normal.to(points), ref_valid)
        p = batch.ref_point.to(points)
        offset = ((pts - p[:, :, None]) * n[:, :, None]).sum(-1, keepdim=True)
        ref_foot = -offset * n[:, :, None]
        reflected = reflect_points(pts.expand(-1, n.shape[1], -1, -1), p, n)
        ref_cp = reflected - pts

        a = _unit_or_z(batch.rot_axis.to(points), rot_valid)
        q = batch.rot_point.to(points)
        rel = pts - q[:, :, None]
        along = (rel * a[:, :, None]).sum(-1, keepdim=True) * a[:, :, None]
        rot_foot = along - rel
        order = batch.rot_order.to(points.device)

        origin = batch.t.to(points)
        centre = symmetry_centre(p, n, ref_valid, q, a, rot_valid, origin)

        ref_match = rot_match = None
        if matches:
            cols = match_columns(points.shape[1], match_points)
            cand = pts[:, :, cols].expand(-1, reflected.shape[1], -1, -1)
            ref_match = torch.cdist(reflected, cand) < tolerance
            rot_match = _orbit_labels(points, q, a, order, tolerance, cols)

        has_ref, has_rot = ref_valid.any(1), rot_valid.any(1)
        kind = torch.full_like(has_ref, TYPE_NONE, dtype=torch.long)
        kind = torch.where(has_ref & ~has_rot, TYPE_REFLECTION, kind)
        kind = torch.where(~has_ref & has_rot, TYPE_ROTATION, kind)
        kind = torch.where(has_ref & has_rot, TYPE_BOTH, kind)
    return Targets(
        type=kind,
        centre=centre,
        centre_offset=centre[:, None] - points,
        ref_point=p,
        ref_normal=n,
        rot_point=q,
        ref_foot=ref_foot,
        ref_counterpart=ref_cp,
        ref_match=ref_match,
        ref_valid=ref_valid,
        rot_foot=rot_foot,
        rot_axis=a,
        rot_order_class=order_class(order, max_order),
        rot_match=rot_match,
        rot_valid=rot_valid,
    )


def _unit_or_z(v: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
    """Unit vectors (..., 3); entries that are not valid become (0, 0, 1)."""
    z = torch.zeros_like(v)
    z[..., 2] = 1.0
    v = torch.where(valid[..., None], v, z)
    return torch.nn.functional.normalize(v, dim=-1, eps=1e-12)


def _orbit_labels(points, axis_point, axis, order, tolerance, cols=slice(None)) -> torch.Tensor:
    """(B, A, N, J) bool: continuous axes: P_j (j in ``cols``) at the same height along the
    axis and the same radius as P_i (both within tolerance); discrete order k: P_j within
    tolerance of P_i rotated by 2 pi m / k, m = 1..k-1."""
    rel = points[:, None] - axis_point[:, :, None]  # (B, A, N, 3)
    h = (rel * axis[:, :, None]).sum(-1)  # (B, A, N)
    r = torch.linalg.vector_norm(rel - h[..., None] * axis[:, :, None], dim=-1)
    continuous = ((h[..., :, None] - h[..., None, cols]).abs() < tolerance) & (
        (r[..., :, None] - r[..., None, cols]).abs() < tolerance
    )
    labels = continuous & (order <= 0)[..., None, None]
    for k in torch.unique(order[order >= 2]).tolist():
        hit = torch.zeros_like(labels)
        pts = points[:, None].expand(-1, axis.shape[1], -1, -1)
        for m in range(1, k):
            turned = rotate_points(pts, axis_point, axis, 2 * math.pi * m / k)
            hit |= torch.cdist(turned, pts[:, :, cols]) < tolerance
        labels |= hit & (order == k)[..., None, None]
    return labels
