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
- :class:`FreeSpace` holds one image's seen-empty space; :func:`verify` and the refinement of
  :func:`symmetrynet.detect.refine_symmetries` query it.
- By default :func:`verify` runs with BLAS / OpenMP (torch included) limited to one thread
  (threadpoolctl, scoped to the call): faster at these sizes, above all on a busy machine.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import Any

import cv2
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
    """The angles (radians) a rotation is checked at, (k - 1,): 2 pi j / k, j = 1..k-1 for
    order k; (15,): k pi / 8, k = 1..15 when continuous."""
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


class FreeSpace:
    """The seen-empty space of one depth image: which camera-frame points lie more than
    ``margin`` metres in front of the observed surface (module docstring).

    The surface under a point is the smallest valid depth of the (2w + 1)^2 pixels around its
    nearest pixel (clipped to the image; w = ``window``), so a point within w pixels of a depth
    edge is judged against the nearer side; the nearest pixel itself must still be valid. That
    smallest depth is computed once for the whole image (a minimum filter: OpenCV's erosion,
    about 1-2 ms at 640 x 480 against 6-9 ms for scipy's), so each query costs O(N) whatever
    the window.

    Args:
        depth: (H, W) metres, 0 or non-finite = missing.
        K: (3, 3) intrinsics.
        margin: metres.
        window: pixels (>= 0).
    """

    def __init__(self, depth: Any, K: Any, margin: float = 0.01, window: int = 1):
        if window < 0:
            raise ValueError(f"window must be >= 0 pixels, got {window}")
        d = _depth(depth)
        d = d.astype(np.float32 if d.dtype == np.float32 else np.float64)  # min is exact
        self.K = check_intrinsics(K)
        self.margin = float(margin)
        with np.errstate(invalid="ignore"):
            valid = d > 0  # False for NaN
        self.depth = np.where(valid, d, 0.0).astype(np.float64)
        surface = np.where(valid, d, np.inf)
        if window:
            # Erosion by a (2w + 1)^2 square is the minimum filter; replicated borders equal
            # scipy's mode "nearest" (the edge pixel is always inside its own window).
            square = np.ones((2 * window + 1, 2 * window + 1), np.uint8)
            surface = cv2.erode(surface, square, borderType=cv2.BORDER_REPLICATE)
        self.surface = surface.astype(np.float64)

    def __call__(self, points: Any) -> np.ndarray:
        """Boolean (N,): which points (N, 3), metres, lie in seen-empty space."""
        pts = _points(points)
        z = pts[:, 2]
        K = self.K
        front = z > 0
        zs = np.where(front, z, 1.0)
        u = np.rint((K[0, 0] * pts[:, 0] + K[0, 1] * pts[:, 1]) / zs + K[0, 2])
        v = np.rint(K[1, 1] * pts[:, 1] / zs + K[1, 2])
        height, width = self.depth.shape
        inside = front & (u >= 0) & (u < width) & (v >= 0) & (v < height)
        col = np.where(inside, u, 0).astype(np.intp)
        row = np.where(inside, v, 0).astype(np.intp)
        return inside & (self.depth[row, col] > 0) & (z < self.surface[row, col] - self.margin)


def free_mask(points: Any, depth: Any, K: Any, margin: float = 0.01, window: int = 1) -> np.ndarray:
    """Boolean (N,): which camera-frame points (N, 3) lie in seen-empty space, more than
    ``margin`` metres in front of the surface of the depth image (H, W) at their nearest pixel
    (:class:`FreeSpace`; build one to query the same image many times)."""
    return FreeSpace(depth, K, margin, window)(points)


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
    free_space: FreeSpace | None = None,
) -> list[Symmetry]:
    """The symmetries (Reflections / Rotations, kept in their order) whose free-space fraction
    (:func:`free_space_fraction`) for the observed points (N, 3), the depth image (H, W) in
    metres and the intrinsics K (3, 3) is at most ``max_fraction``. ``free_space``: the
    image's :class:`FreeSpace` when the caller has built it (with the config's margin and
    window), else it is built here."""
    config = config or VerificationConfig()
    pts = _points(points)
    if free_space is None:  # also checks depth and K
        free_space = FreeSpace(depth, K, config.margin, config.window)
    if not symmetries or len(pts) == 0:
        return list(symmetries)
    with single_threaded(config.single_thread):
        moved = [transformed_points(s, pts) for s in symmetries]
        free = free_space(np.concatenate(moved))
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
