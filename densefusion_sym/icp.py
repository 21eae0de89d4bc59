"""Depth refinement of pose estimates: trimmed point-to-point ICP of an object's model points
to its observed depth points, batched over objects.

Each iteration carries the observed points into the current estimate's model frame, pairs each
with its nearest model point, keeps the pairs closer than the iteration's inlier distance (it
shrinks linearly from ``start_distance`` to ``end_distance``: far pairs are background pixels
of the mask, depth noise or the part of the object the estimate has not reached yet) and solves
the rigid motion of the model points onto their observed partners in closed form (weighted
Kabsch). The observed points are the visible surface only; pairing each of them with its
nearest model point, not the other way round, leaves the hidden side of the model out.

An object whose aligned model still leaves too many observed points unexplained (fewer than
``restart_fit`` of them within ``end_distance``) starts again from six turns of the networks'
pose (``restart_angle`` about each camera axis, either way, through the model's centre): each
runs the schedule's first ``restart_screen`` iterations, the best explained goes on to the
end, and it replaces the first alignment if it explains more of the points. A wrong
rotation tens of degrees off converges to a wrong fit of a box's faces; a turned start
reaches the right one (the joint model's real gelatin box: 4 of 11 aligned 34 degrees off).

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
from pytorch_kinematics.transforms import axis_angle_to_quaternion, quaternion_to_matrix
from scipy.spatial import cKDTree

from densefusion_sym.correspondence import weighted_kabsch

RESTARTS = 6
"""Restarts of an object: a turn either way about each camera axis."""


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
        restart_fit: an object with fewer of its observed points than this within
            ``end_distance`` of the aligned model restarts (0 = never, 1 = always).
        restart_angle: degrees, the turn of each restart.
        restart_screen: iterations every restart runs before the best goes on.
    """

    iterations: int = 40
    start_distance: float = 0.04
    end_distance: float = 0.01
    min_inliers: int = 20
    model_points: int = 1000
    fill_holes: bool = True
    restart_fit: float = 0.9
    restart_angle: float = 30.0
    restart_screen: int = 4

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
        if not 0 <= self.restart_fit <= 1:
            raise ValueError(f"ICP restart_fit must be in [0, 1], got {self.restart_fit}")
        if not 0 < self.restart_angle <= 180:
            raise ValueError(
                f"ICP restart_angle must be in (0, 180] degrees, got {self.restart_angle}"
            )
        if self.restart_screen < 1:
            raise ValueError(f"ICP restart_screen must be >= 1, got {self.restart_screen}")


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
    """Refine poses against observed depth points, with restarts for the poorly explained.

    Args:
        R: (B, 3, 3) rotations and t: (B, 3) metres, the estimates (object to camera).
        observed: (B, N, 3) the objects' depth points, camera frame, metres.
        model: (B, M, 3) their model's surface points, model frame, metres.
        config: iterations, inlier distances and restarts.
        trees: ``cKDTree(model[b])`` for each object, CPU tensors only: nearest neighbours
            from them instead of the distance matrix, one object at a time; the same poses
            up to pairs that float32 distances move across an inlier distance.

    Returns:
        The refined (R, t), the shapes of the inputs, in float32 or the inputs' wider dtype;
        no gradient flows through them.
    """
    dtype = torch.promote_types(R.dtype, torch.float32)
    R, t = R.detach().to(dtype), t.detach().to(dtype)
    observed, model = observed.detach().to(dtype), model.detach().to(dtype)
    n = config.iterations
    R_out, t_out = _align(R, t, observed, model, config, trees, 0, n)
    if n == 0 or config.restart_fit <= 0:
        return R_out, t_out
    fit = inlier_fraction(R_out, t_out, observed, model, config.end_distance, trees)
    retry = torch.nonzero(fit < config.restart_fit).flatten()
    if len(retry) == 0:
        return R_out, t_out
    R_s, t_s = restart_poses(R[retry], t[retry], model[retry], config.restart_angle)
    obs_s = observed[retry].repeat_interleave(RESTARTS, 0)
    model_s = model[retry].repeat_interleave(RESTARTS, 0)
    trees_s = None if trees is None else [trees[b] for b in retry.tolist() for _ in range(RESTARTS)]
    screen = min(config.restart_screen, n)
    R_s, t_s = _align(
        R_s.flatten(0, 1), t_s.flatten(0, 1), obs_s, model_s, config, trees_s, 0, screen
    )
    fit_s = inlier_fraction(R_s, t_s, obs_s, model_s, config.end_distance, trees_s)
    best = fit_s.view(-1, RESTARTS).argmax(dim=1) + RESTARTS * torch.arange(
        len(retry), device=R.device
    )
    trees_b = None if trees_s is None else [trees_s[i] for i in best.tolist()]
    R_b, t_b = _align(R_s[best], t_s[best], obs_s[best], model_s[best], config, trees_b, screen, n)
    fit_b = inlier_fraction(R_b, t_b, obs_s[best], model_s[best], config.end_distance, trees_b)
    better = fit_b > fit[retry]
    R_out[retry] = torch.where(better[:, None, None], R_b, R_out[retry])
    t_out[retry] = torch.where(better[:, None], t_b, t_out[retry])
    return R_out, t_out


def restart_poses(
    R: torch.Tensor, t: torch.Tensor, model: torch.Tensor, angle: float
) -> tuple[torch.Tensor, torch.Tensor]:
    """The restarts of poses R (B, 3, 3), t (B, 3): each turned by ``angle`` degrees either
    way about the camera's x, y and z axes through its model's centre (the mean of ``model``
    (B, M, 3)): R (B, 6, 3, 3), t (B, 6, 3)."""
    axes = torch.eye(3, dtype=R.dtype, device=R.device)
    rotvecs = math.radians(angle) * torch.cat([axes, -axes]).view(2, 3, 3).transpose(0, 1)
    turns = quaternion_to_matrix(axis_angle_to_quaternion(rotvecs.reshape(RESTARTS, 3)))
    centre = (model.mean(dim=1)[:, None, :] @ R.transpose(1, 2))[:, 0] + t  # (B, 3) camera
    R_s = turns[None] @ R[:, None]  # (B, 6, 3, 3)
    t_s = centre[:, None] - (R_s @ model.mean(dim=1)[:, None, :, None])[..., 0]
    return R_s, t_s


def inlier_fraction(
    R: torch.Tensor,
    t: torch.Tensor,
    observed: torch.Tensor,
    model: torch.Tensor,
    distance: float,
    trees: Sequence[cKDTree] | None = None,
) -> torch.Tensor:
    """(B,): the fraction of each object's observed points (B, N, 3) within ``distance``
    metres of its model points (B, M, 3) posed by R (B, 3, 3), t (B, 3)."""
    local = (observed - t[:, None, :]) @ R
    if trees is None:
        dist, _ = nearest(local, model)
    else:
        query = local.detach().double().cpu().numpy()
        found = [tree.query(q)[0] for tree, q in zip(trees, query, strict=True)]
        dist = torch.from_numpy(np.stack(found))
    return (dist < distance).to(R.dtype).mean(dim=1).to(R.device)


def _align(
    R: torch.Tensor,
    t: torch.Tensor,
    observed: torch.Tensor,
    model: torch.Tensor,
    config: ICPConfig,
    trees: Sequence[cKDTree] | None,
    first: int,
    stop: int,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Iterations ``first`` to ``stop - 1`` of the schedule, from (R, t)."""
    if trees is not None:
        return _icp_with_trees(R, t, observed, model, config, trees, first, stop)
    with torch.no_grad():
        for i in range(first, stop):
            local = (observed - t[:, None, :]) @ R  # (B, N, 3): R^T (x - t), row vectors
            dist, matched = nearest(local, model)
            inliers = dist < inlier_distance(config, i)
            enough = inliers.sum(dim=1) >= config.min_inliers
            if not bool(enough.any()):
                break
            weights = torch.where(enough[:, None], inliers.to(R.dtype), torch.ones_like(dist))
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
    first: int,
    stop: int,
) -> tuple[torch.Tensor, torch.Tensor]:
    """:func:`_align` one object at a time in float64 NumPy with the k-d trees (on the CPU
    a torch step costs more than the tree query itself)."""
    R_out, t_out = R.clone(), t.clone()
    points = observed.detach().double().numpy()
    models = model.detach().double().numpy()
    for b, tree in enumerate(trees):
        Rb, tb = R_out[b].double().numpy(), t_out[b].double().numpy()
        for i in range(first, stop):
            dist, index = tree.query((points[b] - tb) @ Rb)
            inliers = dist < inlier_distance(config, i)
            if inliers.sum() < config.min_inliers:
                break
            Rb, tb = _kabsch(models[b][index[inliers]], points[b][inliers])
        R_out[b], t_out[b] = torch.from_numpy(Rb), torch.from_numpy(tb)
    return R_out, t_out
