"""Pinhole camera math: projection and back-projection (pure functions, no file I/O).

Conventions: camera frame x right, y down, z forward (OpenCV); metres; pixel (u, v) =
(column, row) with the centre of the top-left pixel at (0, 0); K is the 3x3 intrinsic matrix
[[fx, 0, cx], [0, fy, cy], [0, 0, 1]].
"""

from __future__ import annotations

import numpy as np

PLAUSIBLE_DEPTH = (0.05, 20.0)
"""Metres; a median valid depth outside this range means wrong units (a depth scale off by
powers of ten), not a real scene."""


def implausible_depth(depth: np.ndarray, mask: np.ndarray | None = None) -> str | None:
    """Why a (H, W) depth image in metres (0 = missing) cannot be right, or None: no valid
    pixel, or a median valid depth outside :data:`PLAUSIBLE_DEPTH`. With ``mask`` ((H, W)
    bool), only the pixels inside it count."""
    where = "" if mask is None else " inside the mask"
    valid = depth[depth > 0] if mask is None else depth[mask & (depth > 0)]
    if valid.size == 0:
        return f"depth is 0 everywhere{where} (no valid pixel)"
    median = float(np.median(valid))
    lo, hi = PLAUSIBLE_DEPTH
    if not lo <= median <= hi:
        hint = "millimetres or raw sensor units?" if median > hi else "too small?"
        return (
            f"median valid depth{where} {median:.4g} m is implausible (expected {lo:g} to "
            f"{hi:g} m): {hint}"
        )
    return None


def check_intrinsics(K: np.ndarray, name: str = "K") -> np.ndarray:
    """Return K as (3, 3) float64, or raise ValueError naming ``name`` and the problem."""
    K = np.asarray(K, dtype=np.float64)
    if K.shape != (3, 3):
        raise ValueError(f"{name} must be a 3x3 intrinsic matrix, got shape {K.shape}")
    if not np.all(np.isfinite(K)):
        raise ValueError(f"{name} has non-finite entries")
    if K[0, 0] <= 0 or K[1, 1] <= 0:
        raise ValueError(f"{name} needs positive focal lengths, got fx={K[0, 0]}, fy={K[1, 1]}")
    if not np.allclose(K[2], [0.0, 0.0, 1.0]):
        raise ValueError(f"{name} needs the last row [0, 0, 1], got {K[2].tolist()}")
    if abs(np.linalg.det(K)) < 1e-9:
        raise ValueError(f"{name} is not invertible (det = {np.linalg.det(K):.3g})")
    return K


def project(points: np.ndarray, K: np.ndarray) -> np.ndarray:
    """Project camera-frame points (N, 3) to pixel coordinates (N, 2) as (u, v)."""
    points = np.asarray(points, dtype=np.float64)
    uvw = points @ np.asarray(K, dtype=np.float64).T
    return uvw[:, :2] / uvw[:, 2:3]


def pixel_rays(rows: np.ndarray, cols: np.ndarray, K: np.ndarray) -> np.ndarray:
    """Directions (N, 3) with z = 1 through pixels (rows, cols) (the inverse of
    :func:`project`, skew K[0, 1] included)."""
    K = np.asarray(K, dtype=np.float64)
    y = (np.asarray(rows, dtype=np.float64) - K[1, 2]) / K[1, 1]
    x = (np.asarray(cols, dtype=np.float64) - K[0, 2] - K[0, 1] * y) / K[0, 0]
    return np.stack([x, y, np.ones_like(x)], axis=1)


def backproject(depth: np.ndarray, K: np.ndarray, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
    """Camera-frame points (N, 3), metres, of pixels (rows, cols) of a depth image in metres."""
    z = np.asarray(depth)[rows, cols].astype(np.float64)
    return pixel_rays(rows, cols, K) * z[:, None]


def mask_box(mask: np.ndarray) -> tuple[int, int, int, int] | None:
    """Tight box (rmin, rmax, cmin, cmax) of a boolean mask, inclusive-exclusive; None if empty."""
    rows = np.flatnonzero(mask.any(axis=1))
    if rows.size == 0:
        return None
    cols = np.flatnonzero(mask.any(axis=0))
    return int(rows[0]), int(rows[-1]) + 1, int(cols[0]), int(cols[-1]) + 1
