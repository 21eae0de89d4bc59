"""DenseFusion's pose losses: per-point ADD (asymmetric classes) or ADD-S (symmetric classes),
confidence-weighted, and the refiner's distance of the composed pose.

Per point i with predicted pose (R_i, t_i): d_i = mean_j |R_i x_j + t_i - y_j| (ADD) or
mean_j min_k |R_i x_j + t_i - y_k| (ADD-S: each predicted point's nearest GT-posed point, as the
released loss), x the model points, y = R_gt x + t_gt. The estimator's loss is
mean_i (d_i c_i - w log c_i) averaged over the batch, w = 0.015.

The nearest neighbours are found under ``no_grad``: on the CPU with a k-d tree of the M target
points (scipy's ``cKDTree``, about 4x faster than the brute force at N = 1000, M = 500, and the
same neighbours), on other devices with ``torch.cdist`` in chunks so that memory stays at
O(N M) per sample. The distances to them are then recomputed with gradients. Conventions:
metres; model points and targets (B, M, 3).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from scipy.spatial import cKDTree

from densefusion_sym.pose import Pose, select

CDIST_BLOCK = 2**24
"""Largest number of pairwise distances held at once while finding nearest neighbours."""


def _nearest(pred: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """For pred (P, M, 3) and target (M, 3): index (P, M) of each pred point's nearest target."""
    if pred.device.type == "cpu":
        return nearest_by_tree(pred, target)
    return nearest_by_cdist(pred, target)


def nearest_by_tree(pred: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """:func:`_nearest` with a k-d tree of the targets (CPU tensors): index (P, M), int64."""
    tree = cKDTree(target.detach().double().numpy())
    query = pred.detach().reshape(-1, 3).numpy()
    _, idx = tree.query(query, k=1, workers=torch.get_num_threads())
    return torch.from_numpy(idx.astype(np.int64)).reshape(pred.shape[:2])


def nearest_by_cdist(pred: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """:func:`_nearest` by brute force, chunks of :data:`CDIST_BLOCK` distances: index (P, M)."""
    m = target.shape[0]
    rows = max(1, CDIST_BLOCK // max(1, m * m))
    out = []
    with torch.no_grad():
        for start in range(0, pred.shape[0], rows):
            d = torch.cdist(pred[start : start + rows], target[None])
            out.append(d.argmin(dim=-1))
    return torch.cat(out) if out else pred.new_zeros((0, m), dtype=torch.long)


def point_distances(
    R: torch.Tensor,
    t: torch.Tensor,
    model_points: torch.Tensor,
    target: torch.Tensor,
    symmetric: torch.Tensor,
) -> torch.Tensor:
    """Mean model-point distance of each candidate pose: ADD, or ADD-S where ``symmetric``.

    Args:
        R: (B, P, 3, 3), t: (B, P, 3) candidate poses (P per sample).
        model_points: (B, M, 3); target: (B, M, 3) model points under the GT pose.
        symmetric: (B,) bool.

    Returns:
        (B, P) metres, differentiable in R and t.
    """
    posed = model_points[:, None] @ R.transpose(-1, -2) + t[:, :, None]  # (B, P, M, 3)
    matched = target[:, None].expand_as(posed)
    sym = torch.nonzero(symmetric).flatten().tolist()
    if sym:
        matched = matched.clone()
        for b in sym:
            idx = _nearest(posed[b].detach(), target[b])  # (P, M)
            matched[b] = target[b][idx]
    return torch.linalg.vector_norm(posed - matched, dim=-1).mean(dim=-1)


@dataclass
class PoseLoss:
    """Estimator loss of a batch.

    Attributes:
        loss: scalar, differentiable.
        distance: (B,) distance of the most confident point's pose, metres (detached).
        best: (B,) index of that point.
    """

    loss: torch.Tensor
    distance: torch.Tensor
    best: torch.Tensor


def pose_loss(
    R: torch.Tensor,
    t: torch.Tensor,
    confidence: torch.Tensor,
    model_points: torch.Tensor,
    target: torch.Tensor,
    symmetric: torch.Tensor,
    w: float,
) -> PoseLoss:
    """DenseFusion's confidence-weighted loss. R (B, N, 3, 3), t (B, N, 3), confidence (B, N)."""
    d = point_distances(R, t, model_points, target, symmetric)  # (B, N)
    c = confidence.clamp_min(1e-8)
    loss = (d * c - w * torch.log(c)).mean()
    best = confidence.argmax(dim=1)
    return PoseLoss(loss, select(d, best).detach(), best)


def pose_distance(
    pose: Pose, model_points: torch.Tensor, target: torch.Tensor, symmetric: torch.Tensor
) -> torch.Tensor:
    """(B,) ADD / ADD-S of one pose per sample (R (B, 3, 3), t (B, 3)); the refiner's loss."""
    return point_distances(pose.R[:, None], pose.t[:, None], model_points, target, symmetric)[:, 0]


def rotation_distances(
    R: torch.Tensor,
    R_gt: torch.Tensor,
    model_points: torch.Tensor,
    symmetric: torch.Tensor,
) -> torch.Tensor:
    """(B, N) rotation-only distance of every point's rotation, metres: mean_j |R_i x_j -
    R_gt x_j| (ADD in the model frame, translations left out), the nearest rotated GT point
    where ``symmetric``. R (B, N, 3, 3), R_gt (B, 3, 3), model_points (B, M, 3)."""
    rotated = model_points @ R_gt.transpose(-1, -2)
    return point_distances(R, torch.zeros_like(R[..., 0]), model_points, rotated, symmetric)
