"""Draw predicted symmetries over the image, as the paper's figures do: reflection planes as
red patches, rotation axes as green lines. Conventions: camera frame, metres; RGB images."""

from __future__ import annotations

from collections.abc import Sequence

import cv2
import numpy as np

from symmetrynet.geometry import Reflection, Rotation, Symmetry
from ycb_tools.camera import backproject, project

RED = (230, 40, 40)
GREEN = (40, 220, 60)


def _basis(v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    helper = np.array([1.0, 0, 0]) if abs(v[0]) < 0.9 else np.array([0, 1.0, 0])
    u = np.cross(v, helper)
    u /= np.linalg.norm(u)
    return u, np.cross(v, u)


def draw_symmetries(
    rgb: np.ndarray,
    depth: np.ndarray,
    mask: np.ndarray,
    K: np.ndarray,
    symmetries: Sequence[Symmetry],
    alpha: float = 0.35,
) -> np.ndarray:
    """(H, W, 3) uint8 copy of ``rgb`` with each plane drawn as a translucent red square
    (sized to the object's points, centred on their projection onto the plane) and each axis
    as a green segment through the object."""
    out = rgb.copy()
    rows, cols = np.nonzero(mask & (depth > 0))
    if len(rows) == 0:
        return out
    points = backproject(depth, K, rows, cols)
    centre = points.mean(axis=0)
    extent = float(np.linalg.norm(points - centre, axis=1).max())
    overlay = out.copy()
    for sym in symmetries:
        if isinstance(sym, Reflection):
            n = sym.normal
            foot = centre - ((centre - sym.point) @ n) * n
            u, v = _basis(n)
            corners = np.array([foot + extent * (su * u + sv * v) for su, sv in
                                ((-1, -1), (1, -1), (1, 1), (-1, 1))])  # fmt: skip
            if np.all(corners[:, 2] > 1e-3):
                poly = np.round(project(corners, K)).astype(np.int32)
                cv2.fillConvexPoly(overlay, poly, RED)
                cv2.polylines(out, [poly], True, RED, 2, cv2.LINE_AA)
        elif isinstance(sym, Rotation):
            a = sym.axis
            foot = sym.point + ((centre - sym.point) @ a) * a
            ends = np.array([foot - 1.2 * extent * a, foot + 1.2 * extent * a])
            if np.all(ends[:, 2] > 1e-3):
                (x0, y0), (x1, y1) = np.round(project(ends, K)).astype(int)
                cv2.line(out, (int(x0), int(y0)), (int(x1), int(y1)), GREEN, 3, cv2.LINE_AA)
    return cv2.addWeighted(overlay, alpha, out, 1 - alpha, 0)


SEGMENT_COLOURS = np.array(
    [(230, 40, 40), (40, 220, 60), (50, 110, 240), (240, 200, 30), (200, 60, 220), (30, 210, 210),
     (250, 130, 30), (140, 90, 40)], np.uint8
)  # fmt: skip
"""Colours of segments 1, 2, ... (cycled); outliers are grey."""
GREY = np.array((128, 128, 128), np.uint8)


def draw_segmentation(rgb: np.ndarray, labels: np.ndarray, alpha: float = 0.55) -> np.ndarray:
    """(H, W, 3) uint8 copy of ``rgb`` with each segment of ``labels`` (H, W) int (-1 outside
    the mask, 0 outliers, k >= 1 segments) blended in its colour, outliers in grey, and the
    segments' outlines drawn."""
    labels = np.asarray(labels)
    out = rgb.copy()
    inside = labels >= 0
    colour = np.zeros_like(rgb)
    colour[labels == 0] = GREY
    for k in range(1, int(labels.max(initial=0)) + 1):
        colour[labels == k] = SEGMENT_COLOURS[(k - 1) % len(SEGMENT_COLOURS)]
    blend = (1 - alpha) * rgb[inside].astype(np.float32) + alpha * colour[inside]
    out[inside] = np.clip(blend + 0.5, 0, 255).astype(np.uint8)
    edges = cv2.morphologyEx(labels.astype(np.int16), cv2.MORPH_GRADIENT, np.ones((3, 3), np.uint8))
    out[(edges != 0) & inside] = (255, 255, 255)
    return out
