"""Pose from dense model-coordinate correspondences: every observed point's predicted position
on the object model, a confidence-weighted least-squares rigid fit (Kabsch / Umeyama without
scale) of those coordinates to the observed points, and the proper symmetry group of an object
under which its coordinates are ambiguous.

Conventions:
- Units: metres. Rotations are 3x3 matrices acting on column vectors; points are rows.
- Pose: object-to-camera, x_cam = R x_model + t, so ``points @ R.T + t``.
- A symmetry is a rigid motion of the model frame, a (4, 4) homogeneous matrix g with
  g x = A x + b, that maps the object onto itself; only proper ones (det A = +1) are kept,
  since a pose composed with a reflection is not a pose.

Pure math: no files; batched over leading dimensions, differentiable and device-agnostic.
"""

from __future__ import annotations

import numpy as np
import torch
from scipy.spatial.transform import Rotation

CONTINUOUS_STEPS = 36
"""A continuous rotation symmetry is sampled every 360 / 36 = 10 degrees."""
MAX_GROUP = 144
"""Most elements a symmetry group may have (the closure stops with an error beyond)."""


def weighted_kabsch(
    source: torch.Tensor, target: torch.Tensor, weights: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """The rigid motion (R, t) minimising sum_i w_i |R s_i + t - y_i|^2.

    Args:
        source: (..., N, 3) model coordinates; target: (..., N, 3) observed points (metres).
        weights: (..., N) non-negative, not all zero.

    Returns:
        R (..., 3, 3) proper rotations and t (..., 3) metres, in the inputs' dtype (computed in
        at least float32, also inside a mixed-precision region).
    """
    with torch.autocast(source.device.type, enabled=False):
        return _kabsch(source, target, weights)


def _kabsch(
    source: torch.Tensor, target: torch.Tensor, weights: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    dtype = source.dtype
    work = torch.promote_types(dtype, torch.float32)
    s, y, w = source.to(work), target.to(work), weights.to(work)
    w = w / w.sum(dim=-1, keepdim=True).clamp_min(1e-12)
    s_mean = (w[..., None] * s).sum(dim=-2)
    y_mean = (w[..., None] * y).sum(dim=-2)
    cov = ((y - y_mean[..., None, :]) * w[..., None]).transpose(-1, -2) @ (
        s - s_mean[..., None, :]
    )  # (..., 3, 3): sum_i w_i y_i s_i^T
    U, _, Vh = torch.linalg.svd(cov)
    d = torch.linalg.det(U @ Vh)
    fix = torch.ones_like(cov[..., 0])
    fix[..., 2] = torch.sign(d) + (d == 0).to(work)  # +1 or -1 (a reflection is undone)
    R = U @ torch.diag_embed(fix) @ Vh
    t = y_mean - (R @ s_mean[..., None])[..., 0]
    return R.to(dtype), t.to(dtype)


def _rotation(axis: np.ndarray, point: np.ndarray, angle: float) -> np.ndarray:
    """(4, 4) rotation by ``angle`` radians about the line through ``point`` along ``axis``."""
    A = Rotation.from_rotvec(angle * axis / np.linalg.norm(axis)).as_matrix()
    g = np.eye(4)
    g[:3, :3], g[:3, 3] = A, point - A @ point
    return g


def _reflection(normal: np.ndarray, point: np.ndarray) -> np.ndarray:
    """(4, 4) reflection across the plane through ``point`` with normal ``normal``."""
    n = normal / np.linalg.norm(normal)
    A = np.eye(3) - 2 * np.outer(n, n)
    g = np.eye(4)
    g[:3, :3], g[:3, 3] = A, point - A @ point
    return g


def symmetry_group(
    reflection_points: np.ndarray,
    reflection_normals: np.ndarray,
    rotation_points: np.ndarray,
    rotation_axes: np.ndarray,
    rotation_orders: np.ndarray,
    tolerance: float = 0.1,
) -> np.ndarray:
    """The proper symmetries of an object: the identity and the powers of each rotation it has.

    The rotations are each annotated axis's step (360 / k degrees for order k, 360 /
    :data:`CONTINUOUS_STEPS` for a continuous one) and the product of each pair of reflection
    planes (a turn about their intersection by twice their angle). Products of different
    rotations are left out: annotated planes are orthogonal only to a degree or two and need not
    meet in one point, so composing them drifts without end. For the YCB-Video objects, whose
    symmetries are one axis or mutually orthogonal planes, the powers are the whole group (three
    orthogonal planes: the three half turns).

    Args:
        reflection_points, reflection_normals: (R, 3) each plane's point and normal, metres.
        rotation_points, rotation_axes: (A, 3) each axis's point and direction, metres.
        rotation_orders: (A,) int, 0 = continuous.
        tolerance: elements whose rotation parts are closer than this (max abs entry, about
            6 degrees) are the same; the first one found is kept.

    Returns:
        (G, 4, 4) float64, the identity first; G = 1 for an object without proper symmetries.

    Raises:
        ValueError: if there are more than :data:`MAX_GROUP` elements.
    """
    generators = []
    for point, axis, order in zip(rotation_points, rotation_axes, rotation_orders, strict=True):
        steps = CONTINUOUS_STEPS if int(order) == 0 else int(order)
        generators.append(_rotation(np.asarray(axis), np.asarray(point), 2 * np.pi / steps))
    planes = [
        _reflection(np.asarray(n), np.asarray(p))
        for p, n in zip(reflection_points, reflection_normals, strict=True)
    ]
    generators += [a @ b for i, a in enumerate(planes) for b in planes[i + 1 :]]
    group = [np.eye(4)]
    for g in generators:
        power = g
        while not any(np.abs(power[:3, :3] - h[:3, :3]).max() < tolerance for h in group):
            group.append(power)
            if len(group) > MAX_GROUP:
                raise ValueError(f"symmetry group has more than {MAX_GROUP} elements")
            power = power @ g
    return np.stack(group)


def symmetric_coordinate_errors(
    coordinates: torch.Tensor, observed: torch.Tensor, group: torch.Tensor, valid: torch.Tensor
) -> torch.Tensor:
    """Every point's coordinate error under the symmetry that fits the sample best.

    Args:
        coordinates: (B, N, 3) predicted model coordinates, metres.
        observed: (B, N, 3) the observed points in the GT model frame, R_gt^T (p - t_gt).
        group: (B, G, 4, 4) each sample's symmetries (padded with copies of the identity).
        valid: (B, G) bool, the real elements (the identity always).

    Returns:
        (B, N) metres: |m_i - g* x_i| with g* the element of least mean error over the points.
    """
    A, b = group[..., :3, :3], group[..., :3, 3]  # (B, G, 3, 3), (B, G, 3)
    moved = observed[:, None] @ A.transpose(-1, -2) + b[:, :, None]  # (B, G, N, 3)
    err = torch.linalg.vector_norm(coordinates[:, None] - moved, dim=-1)  # (B, G, N)
    mean = err.detach().mean(dim=-1).masked_fill(~valid, torch.inf)
    best = mean.argmin(dim=1)
    return err[torch.arange(len(err), device=err.device), best]
