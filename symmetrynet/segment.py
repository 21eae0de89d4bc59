"""Symmetry-induced segmentation (paper Sec. "Applications"): the object's points, and the
pixels of its mask, grouped by the predicted symmetries that their own point-wise predictions
support, so that an object made of differently symmetric parts splits into them (a mug: its
body supports the axis and the handle's plane, the handle only the plane).

A point supports an aggregated symmetry S (the point-wise predictions' vote, before any
refinement) when one of its slot candidates of S's type
(:class:`~symmetrynet.predictor.Candidates`) has at least ``min_confidence`` and lies within
``support`` of S: the RMS dense distance over the object's points between the candidate's
transformation and S's (:func:`~symmetrynet.aggregate.reflection_embedding`,
:func:`~symmetrynet.aggregate.rotation_embedding`; axes compared with their signs aligned and
their orders ignored), divided by the RMS distance of the points from their centroid. A
symmetry of the final list (refined, verified) takes the supports of the aggregated one of its
type nearest to it, if within ``follow`` of it; one that refinement moved farther, or that no
aggregated one proposed (the axes of planes), is supported by no point. A
segment is the points that support the same set of symmetries; segments of fewer than
``min_share`` of the points, and the points that support none, are outliers (label 0, grey in
the paper's figure). Pixels of the mask take the label of their nearest sampled pixel.

Conventions: camera frame, metres; symmetries numbered 1..K in the order given; segment labels
1..S, largest first, 0 = outliers, -1 = outside the mask.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from symmetrynet.aggregate import reflection_embedding, rotation_embedding
from symmetrynet.geometry import Reflection, Rotation, Symmetry

SUPPORT = 0.25
"""Default support distance (RMS dense distance / RMS radius of the points)."""
MIN_CONFIDENCE = 0.1
"""Default least confidence of a supporting candidate."""
MIN_SHARE = 0.05
"""Default least share of the points a segment needs."""
FOLLOW = 0.5
"""Default largest distance (as ``SUPPORT``) from an aggregated symmetry to the final one that
takes its supports."""


@dataclass
class Segmentation:
    """An object's symmetries and its segments.

    Attributes:
        symmetries: the object's symmetries (camera frame), numbered 1..K.
        segments: for segment label k >= 1, the (1-based, sorted) numbers of the symmetries
            its points support.
        point_labels: (N,) int of the sampled points.
        labels: (H, W) int16 of the image: -1 outside the mask, 0 = outliers, k >= 1.
    """

    symmetries: list[Symmetry]
    segments: list[tuple[int, ...]]
    point_labels: np.ndarray
    labels: np.ndarray

    def counts(self) -> list[int]:
        """Pixels of each segment (S,)."""
        return [int((self.labels == k).sum()) for k in range(1, len(self.segments) + 1)]


def point_distances(
    points: np.ndarray,
    cand_points: np.ndarray,
    cand_dirs: np.ndarray,
    symmetry: Symmetry,
) -> np.ndarray:
    """(N, M) RMS dense distances, divided by the RMS radius of ``points`` (N, 3), between each
    point's M slot candidates (``cand_points``, ``cand_dirs`` (N, M, 3); planes for a
    :class:`Reflection`, axes for a :class:`Rotation`) and ``symmetry``."""
    n, m = cand_dirs.shape[:2]
    radius = float(np.sqrt(((points - points.mean(axis=0)) ** 2).sum(axis=1).mean()))
    flat_p, flat_d = cand_points.reshape(-1, 3), cand_dirs.reshape(-1, 3)
    if isinstance(symmetry, Reflection):
        e = reflection_embedding(points, flat_p, flat_d)
        e_s = reflection_embedding(points, symmetry.point[None], symmetry.normal[None])
    else:
        aligned = np.where((flat_d @ symmetry.axis)[:, None] < 0, -flat_d, flat_d)
        e = rotation_embedding(points, flat_p, aligned)
        e_s = rotation_embedding(points, symmetry.point[None], symmetry.axis[None])
    return (np.linalg.norm(e - e_s, axis=1) / max(radius, 1e-9)).reshape(n, m)


def point_supports(
    points: np.ndarray,
    cand,
    symmetries: Sequence[Symmetry],
    support: float = SUPPORT,
    min_confidence: float = MIN_CONFIDENCE,
) -> np.ndarray:
    """(K, N) bool: which of the K ``symmetries`` each of ``points`` (N, 3) supports (module
    docstring), from its candidates ``cand`` (a :class:`~symmetrynet.predictor.Candidates`)."""
    if support <= 0:
        raise ValueError(f"support must be > 0, got {support}")
    out = np.zeros((len(symmetries), len(points)), bool)
    for k, sym in enumerate(symmetries):
        if isinstance(sym, Reflection):
            cp, cd, conf = cand.ref_points, cand.ref_normals, cand.ref_conf
        elif isinstance(sym, Rotation):
            cp, cd, conf = cand.rot_points, cand.rot_axes, cand.rot_conf
        else:
            raise TypeError(f"not a symmetry: {type(sym).__name__}")
        if cd.shape[1] == 0:
            continue
        d = point_distances(points, cp, cd, sym)
        out[k] = np.where(conf >= min_confidence, d, np.inf).min(axis=1) <= support
    return out


def symmetry_distance(points: np.ndarray, a: Symmetry, b: Symmetry) -> float:
    """RMS dense distance of two symmetries of one type over ``points`` (N, 3), divided by the
    points' RMS radius (inf for two types)."""
    if type(a) is not type(b):
        return float("inf")
    if isinstance(a, Reflection):
        return float(point_distances(points, a.point[None, None], a.normal[None, None], b)[0, 0])
    return float(point_distances(points, a.point[None, None], a.axis[None, None], b)[0, 0])


def follow_supports(
    points: np.ndarray,
    aggregated: Sequence[Symmetry],
    supports: np.ndarray,
    final: Sequence[Symmetry],
    follow: float = FOLLOW,
) -> np.ndarray:
    """(F, N) bool: the ``supports`` (A, N) of the ``aggregated`` symmetries carried to the
    ``final`` ones (module docstring)."""
    out = np.zeros((len(final), supports.shape[1]), bool)
    for f, sym in enumerate(final):
        d = [symmetry_distance(points, a, sym) for a in aggregated]
        if d and min(d) <= follow:
            out[f] = supports[int(np.argmin(d))]
    return out


def segments_of(
    supports: np.ndarray, min_share: float = MIN_SHARE
) -> tuple[np.ndarray, list[tuple[int, ...]]]:
    """(point labels (N,), segments): the points of ``supports`` (K, N) bool grouped by the set
    of symmetries they support, largest first; sets of no symmetry, and of fewer than
    ``min_share`` of the points, are outliers (0)."""
    k, n = supports.shape
    labels = np.zeros(n, np.int64)
    if n == 0 or k == 0:
        return labels, []
    keys, inverse, counts = np.unique(supports.T, axis=0, return_inverse=True, return_counts=True)
    inverse = inverse.reshape(-1)
    segments: list[tuple[int, ...]] = []
    for j in np.argsort(-counts, kind="stable"):
        if not keys[j].any() or counts[j] < min_share * n:
            continue
        segments.append(tuple(int(i) + 1 for i in np.flatnonzero(keys[j])))
        labels[inverse == j] = len(segments)
    return labels, segments


def label_pixels(
    mask: np.ndarray, rows: np.ndarray, cols: np.ndarray, point_labels: np.ndarray
) -> np.ndarray:
    """(H, W) int16: each pixel of ``mask`` (H, W) bool labelled as its nearest sampled pixel
    (``rows``, ``cols`` (N,) with ``point_labels`` (N,)), -1 outside the mask."""
    out = np.full(mask.shape, -1, np.int16)
    r, c = np.nonzero(mask)
    if len(r) == 0 or len(rows) == 0:
        return out
    tree = cKDTree(np.column_stack([rows, cols]).astype(np.float64))
    _, nearest = tree.query(np.column_stack([r, c]).astype(np.float64))
    out[r, c] = np.asarray(point_labels)[nearest]
    return out
