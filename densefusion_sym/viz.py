"""Draw pose estimates over the image: the projected model points of each object (or, without
a model, its axes: x red, y green, z blue, 5 cm). Conventions: camera frame, metres; RGB."""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import cv2
import numpy as np

from densefusion_sym.estimator import ObjectPose
from ycb_tools.camera import project

AXIS_COLORS = ((230, 40, 40), (40, 220, 60), (40, 90, 230))


def _color(class_id: int) -> tuple[int, int, int]:
    hue = (class_id * 37) % 180
    hsv = np.array([[[hue, 200, 255]]], dtype=np.uint8)
    r, g, b = cv2.cvtColor(hsv, cv2.COLOR_HSV2RGB)[0, 0]
    return int(r), int(g), int(b)


def draw_poses(
    rgb: np.ndarray,
    K: np.ndarray,
    estimates: Sequence[ObjectPose],
    model_points: Mapping[int, np.ndarray] | None = None,
) -> np.ndarray:
    """(H, W, 3) uint8 copy of ``rgb`` with every estimated object drawn.

    Args:
        model_points: class id -> (M, 3) model points (metres); objects without get axes.
    """
    out = rgb.copy()
    h, w = out.shape[:2]
    for est in estimates:
        if not est.estimated:
            continue
        R, t = est.R, est.t
        assert R is not None and t is not None  # an estimated object has both
        pts = None if model_points is None else model_points.get(est.class_id)
        if pts is not None:
            cam = pts @ R.T + t
            cam = cam[cam[:, 2] > 1e-3]
            uv = np.round(project(cam, K)).astype(int)
            keep = (uv[:, 0] >= 0) & (uv[:, 0] < w) & (uv[:, 1] >= 0) & (uv[:, 1] < h)
            out[uv[keep, 1], uv[keep, 0]] = _color(est.class_id)
            continue
        ends = np.vstack([t, t + 0.05 * R.T]) if t[2] > 1e-3 else None
        if ends is None or np.any(ends[:, 2] <= 1e-3):
            continue
        uv = np.round(project(ends, K)).astype(int)
        for k in range(3):
            p0, p1 = tuple(int(x) for x in uv[0]), tuple(int(x) for x in uv[k + 1])
            cv2.line(out, p0, p1, AXIS_COLORS[k], 2, cv2.LINE_AA)
    return out
