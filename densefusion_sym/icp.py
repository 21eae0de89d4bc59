"""Depth refinement of pose estimates: trimmed point-to-point ICP of an object's model points
to its observed depth points, batched over objects.

Each iteration carries the observed points into the current estimate's model frame, pairs each
with its nearest model point, keeps the pairs closer than the iteration's inlier distance (it
shrinks linearly from ``start_distance`` to ``end_distance``: far pairs are background pixels
of the mask, depth noise or the part of the object the estimate has not reached yet) and solves
the rigid motion of the model points onto their observed partners in closed form (weighted
Kabsch). The observed points are the visible surface only; pairing each of them with its
nearest model point, not the other way round, leaves the hidden side of the model out.

Nearest neighbours come from a distance matrix (any device, batched), or on the CPU from k-d
trees of the models built once (``scipy.spatial.cKDTree``, one object at a time in NumPy; 500
points against 1000 model points on one thread: 0.3 ms an object against 1 ms).

Conventions: camera frame, metres; pose x_cam = R x_model + t; a cloud is (..., N, 3) with one
point a row. Batched over objects, device-agnostic, float32 or wider.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch
from scipy.spatial import cKDTree

from densefusion_sym.correspondence import weighted_kabsch


@dataclass(frozen=True)
class ICPConfig:
    """Settings of :func:`icp_refine`.

    Attributes:
        iterations: ICP iterations (0 = none).
        start_distance, end_distance: metres, the inlier distance of the first and the last
            iteration (linear in between).
        min_inliers: an object with fewer inlier pairs in an iteration keeps its pose of that
            iteration's start.
        model_points: model surface points an object (the estimator samples them).
        fill_holes: the estimator's observed points for ICP include the mask's pixels
            without depth, at the depth of their nearest pixel with depth
            (:func:`ycb_tools.observation.fill_depth_holes`).
    """

    iterations: int = 40
    start_distance: float = 0.04
    end_distance: float = 0.01
    min_inliers: int = 20
    model_points: int = 1000
    fill_holes: bool = True

    def __post_init__(self):
        if self.iterations < 0:
            raise ValueError(f"ICP iterations must be >= 0, got {self.iterations}")
        for name in ("start_distance", "end_distance"):
            value = getattr(self, name)
            if not 0 < value < math.inf:
                raise ValueError(f"ICP {name} must be > 0 metres, got {value}")
        if self.min_inliers < 3:
            raise ValueError(f"ICP min_inliers must be >= 3, got {self.min_inliers}")
        if self.model_points < 3:
            raise ValueError(f"ICP model_points must be >= 3, got {self.model_points}")


def inlier_distance(config: ICPConfig, iteration: int) -> float:
    """Metres: the inlier distance of ``iteration`` (0-based)."""
    steps = max(config.iterations - 1, 1)
    return config.start_distance + (config.end_distance - config.start_distance) * (
        iteration / steps
    )


def nearest(points: torch.Tensor, model: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """For each of ``points`` (B, N, 3) its nearest of ``model`` (B, M, 3), by the distance
    matrix: distances (B, N) metres and the model points (B, N, 3)."""
    dist, index = torch.cdist(points, model).min(dim=2)
    matched = torch.gather(model, 1, index[..., None].expand(-1, -1, 3))
    return dist, matched


def icp_refine(
    R: torch.Tensor,
    t: torch.Tensor,
    observed: torch.Tensor,
    model: torch.Tensor,
    config: ICPConfig,
    trees: Sequence[cKDTree] | None = None,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Refine poses against observed depth points.

    Args:
        R: (B, 3, 3) rotations and t: (B, 3) metres, the estimates (object to camera).
        observed: (B, N, 3) the objects' depth points, camera frame, metres.
        model: (B, M, 3) their model's surface points, model frame, metres.
        config: iterations and inlier distances.
        trees: ``cKDTree(model[b])`` for each object, CPU tensors only: nearest neighbours
            from them instead of the distance matrix, one object at a time; the same poses
            up to pairs that float32 distances move across an inlier distance.

    Returns:
        The refined (R, t), the shapes of the inputs, in float32 or the inputs' wider dtype;
        no gradient flows through them.
    """
    dtype = torch.promote_types(R.dtype, torch.float32)
    if trees is not None:
        return _icp_with_trees(R, t, observed, model, config, trees, dtype)
    R, t = R.detach().to(dtype), t.detach().to(dtype)
    observed, model = observed.detach().to(dtype), model.detach().to(dtype)
    with torch.no_grad():
        for i in range(config.iterations):
            local = (observed - t[:, None, :]) @ R  # (B, N, 3): R^T (x - t), row vectors
            dist, matched = nearest(local, model)
            inliers = dist < inlier_distance(config, i)
            enough = inliers.sum(dim=1) >= config.min_inliers
            if not bool(enough.any()):
                break
            weights = torch.where(enough[:, None], inliers.to(dtype), torch.ones_like(dist))
            R_new, t_new = weighted_kabsch(matched, observed, weights)
            R = torch.where(enough[:, None, None], R_new, R)
            t = torch.where(enough[:, None], t_new, t)
    return R, t


def _kabsch(source: np.ndarray, target: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The rigid motion (R, t) minimising sum_i |R s_i + t - y_i|^2 of (N, 3) float64 arrays,
    a proper rotation: :func:`~densefusion_sym.correspondence.weighted_kabsch` in NumPy with
    unit weights (400 pairs: 120 us, against 306 us for scipy's ``Rotation.align_vectors``
    and about 300 us for the torch function on one object)."""
    s_mean, y_mean = source.mean(axis=0), target.mean(axis=0)
    U, _, Vt = np.linalg.svd((target - y_mean).T @ (source - s_mean))
    fix = np.diag([1.0, 1.0, 1.0 if np.linalg.det(U @ Vt) >= 0 else -1.0])
    R = U @ fix @ Vt
    return R, y_mean - R @ s_mean


def _icp_with_trees(
    R: torch.Tensor,
    t: torch.Tensor,
    observed: torch.Tensor,
    model: torch.Tensor,
    config: ICPConfig,
    trees: Sequence[cKDTree],
    dtype: torch.dtype,
) -> tuple[torch.Tensor, torch.Tensor]:
    """:func:`icp_refine` one object at a time in float64 NumPy with the k-d trees (on the CPU
    a torch step costs more than the tree query itself)."""
    R_out, t_out = R.detach().to(dtype).clone(), t.detach().to(dtype).clone()
    points = observed.detach().double().numpy()
    models = model.detach().double().numpy()
    for b, tree in enumerate(trees):
        Rb, tb = R_out[b].double().numpy(), t_out[b].double().numpy()
        for i in range(config.iterations):
            dist, index = tree.query((points[b] - tb) @ Rb)
            inliers = dist < inlier_distance(config, i)
            if inliers.sum() < config.min_inliers:
                break
            Rb, tb = _kabsch(models[b][index[inliers]], points[b][inliers])
        R_out[b], t_out[b] = torch.from_numpy(Rb), torch.from_numpy(tb)
    return R_out, t_out
