"""Visibility-based verification of predicted symmetries (paper Sec. "Symmetry inference",
"Visibility-based verification").

The observed points are transformed by a predicted symmetry and projected into the depth image.
A transformed point that lands where the camera sees through, i.e. in front of the observed
surface by more than ``margin``, contradicts the observation (the paper's "known free space");
a prediction with more than ``max_fraction`` of such points is dropped (paper: 50 of 1000).

Conventions:
- Camera frame x right, y down, z forward (OpenCV); metres; K = [[fx, 0, cx], [0, fy, cy],
  [0, 0, 1]]; pixel (u, v) = (column, row), the centre of the top-left pixel at (0, 0); the
  depth image (H, W) holds z in metres, 0 (or non-finite) = missing. As ``ycb_tools.camera``.
- A point counts as free when z > 0, its nearest pixel (rounded u, v) lies inside the image,
  that pixel has depth > 0 and z < D - margin, D the smallest valid depth within ``window``
  pixels of it (default 5: 11 x 11; 0: D is the nearest pixel's depth). Points behind the camera,
  off the image, on missing depth, or at / behind the surface (occluded) are unknown and not
  counted; the fraction is over all transformed points.
- Transforms: a Reflection once; a discrete Rotation of order k by 2 pi j / k, j = 1..k-1; a
  continuous Rotation by Gamma without the identity, k pi / 8, k = 1..15.
- By default :func:`verify` runs with BLAS / OpenMP (torch included) limited to one thread
  (threadpoolctl, scoped to the call): faster at these sizes, above all on a busy machine.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from symmetrynet._threads import single_threaded
from symmetrynet.geometry import (
    COMPARISON_ANGLES,
    Reflection,
    Rotation,
    Symmetry,
    reflect_points,
    rotate_points,
)
from ycb_tools.camera import check_intrinsics

logger = logging.getLogger(__name__)


@dataclass
class VerificationConfig:
    """Verification settings."""

    margin: float = 0.01
    """Metres in front of the observed surface that count as seen-empty."""
    max_fraction: float = 0.05
    """Largest accepted fraction of transformed points in free space (paper: 50 of 1000)."""
    window: int = 5
    """Pixels around the nearest one whose smallest valid depth is the surface (see
    :func:`free_mask`); 0 = the nearest pixel alone. It stops transformed points that land
    across a silhouette onto the background from counting as free (on a sphere, 0 rejects
    true symmetries: ~6% of points of a plane tilted 30 degrees from the view direction; a
    few millimetres of error in a predicted plane move points several pixels). Measured on
    464 GT symmetries of 60 rendered frames (margin 0.01 m): window 1 keeps 97.4% of them,
    52% of those tilted 5 degrees and 66% of those shifted 3 mm; window 5 keeps 100%, 87.5%
    and 95%, and still rejects 87% of 30-degree tilts and 75% of 20 mm shifts."""
    single_thread: bool = True
    """Limit BLAS / OpenMP to one thread during :func:`verify`."""

    def __post_init__(self) -> None:
        if not self.margin >= 0:
            raise ValueError(f"margin must be >= 0 metres, got {self.margin}")
        if not 0 <= self.max_fraction <= 1:
            raise ValueError(f"max_fraction must be in [0, 1], got {self.max_fraction}")
        if self.window < 0:
            raise ValueError(f"window must be >= 0 pixels, got {self.window}")


def symmetry_angles(rotation: Rotation) -> np.ndarray:
    """The angles (radians) a rotation is checked at: 2 pi j / k, j = 1..k-1 for order k;
    k pi / 8, k = 1..15 when continuous."""
    if rotation.order:
        return 2.0 * np.pi * np.arange(1, rotation.order) / rotation.order
    return np.asarray(COMPARISON_ANGLES[:-1])


def transformed_points(symmetry: Symmetry, points: Any) -> np.ndarray:
    """The points (N, 3) carried by the symmetry: (N, 3) for a Reflection, (G * N, 3) for a
    Rotation (G angles of :func:`symmetry_angles`, angle-major)."""
    pts = torch.as_tensor(_points(points))
    if isinstance(symmetry, Reflection):
        out = reflect_points(pts, _t(symmetry.point), _t(symmetry.normal))
    elif isinstance(symmetry, Rotation):
        angles = torch.from_numpy(symmetry_angles(symmetry))
        out = rotate_points(pts[None], _t(symmetry.point), _t(symmetry.axis), angles)
    else:
        raise TypeError(f"symmetry must be a Reflection or a Rotation, got {type(symmetry)}")
    return out.reshape(-1, 3).numpy()


def _t(a: np.ndarray) -> torch.Tensor:
    return torch.from_numpy(np.array(a, dtype=np.float64))


def _points(points: Any) -> np.ndarray:
    if hasattr(points, "detach"):  # torch.Tensor
        points = points.detach().cpu().numpy()
    pts = np.array(points, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise ValueError(f"points must have shape (N, 3), got {pts.shape}")
    return pts


def _depth(depth: Any) -> np.ndarray:
    d = np.asarray(depth)
    if d.ndim != 2:
        raise ValueError(f"depth must be an (H, W) image in metres, got shape {d.shape}")
    return d


def free_mask(points: Any, depth: Any, K: Any, margin: float = 0.01, window: int = 1) -> np.ndarray:
    """Boolean (N,): which camera-frame points (N, 3) lie in seen-empty space, more than
    ``margin`` metres in front of the surface of the depth image (H, W) at their nearest pixel.

    With ``window`` w > 0 the surface is the smallest valid depth of the (2w + 1)^2 pixels
    around the nearest one (clipped to the image), so a point within w pixels of a depth edge
    is judged against the nearer side; the nearest pixel itself must still be valid.
    """
    pts, d, K = _points(points), _depth(depth), check_intrinsics(K)
    free = np.zeros(len(pts), dtype=bool)
    z = pts[:, 2]
    front = np.flatnonzero(z > 0)
    if len(front) == 0:
        return free
    zf = z[front]
    u = np.rint((K[0, 0] * pts[front, 0] + K[0, 1] * pts[front, 1]) / zf + K[0, 2])
    v = np.rint(K[1, 1] * pts[front, 1] / zf + K[1, 2])
    height, width = d.shape
    inside = (u >= 0) & (u < width) & (v >= 0) & (v < height)
    idx, col, row = front[inside], u[inside].astype(np.intp), v[inside].astype(np.intp)
    with np.errstate(invalid="ignore"):
        surface = d[row, col].astype(np.float64)
        hit = (surface > 0) & (zf[inside] < surface - margin)  # free at the nearest pixel
    idx, row, col = idx[hit], row[hit], col[hit]  # only these can be free within the window
    for dv in range(-window, window + 1):
        for du in range(-window, window + 1):
            if (du or dv) and len(idx):
                near = d[np.clip(row + dv, 0, height - 1), np.clip(col + du, 0, width - 1)]
                with np.errstate(invalid="ignore"):
                    keep = ~((near > 0) & (z[idx] >= near - margin))
                idx, row, col = idx[keep], row[keep], col[keep]
    free[idx] = True
    return free


def free_space_fraction(
    symmetry: Symmetry,
    points: Any,
    depth: Any,
    K: Any,
    config: VerificationConfig | None = None,
) -> float:
    """Fraction in [0, 1] of the points (N, 3) transformed by ``symmetry`` that land in
    seen-empty space of the depth image (H, W) with intrinsics K (3, 3); 0.0 for no points."""
    config = config or VerificationConfig()
    moved = transformed_points(symmetry, points)
    if len(moved) == 0:
        return 0.0
    return float(free_mask(moved, depth, K, config.margin, config.window).mean())


def verify(
    symmetries: list[Symmetry],
    points: Any,
    depth: Any,
    K: Any,
    config: VerificationConfig | None = None,
) -> list[Symmetry]:
    """The symmetries (Reflections / Rotations, kept in their order) whose free-space fraction
    (:func:`free_space_fraction`) for the observed points (N, 3), the depth image (H, W) in
    metres and the intrinsics K (3, 3) is at most ``max_fraction``."""
    config = config or VerificationConfig()
    pts, d, K = _points(points), _depth(depth), check_intrinsics(K)
    if not symmetries or len(pts) == 0:
        return list(symmetries)
    with single_threaded(config.single_thread):
        moved = [transformed_points(s, pts) for s in symmetries]
        free = free_mask(np.concatenate(moved), d, K, config.margin, config.window)
    kept = []
    for s, part in zip(
        symmetries, np.split(free, np.cumsum([len(m) for m in moved])[:-1]), strict=True
    ):
        fraction = float(part.mean())
        logger.debug("%s: %.3f of points in free space", type(s).__name__, fraction)
        if fraction <= config.max_fraction:
            kept.append(s)
    logger.debug("verification kept %d of %d symmetries", len(kept), len(symmetries))
    return kept
