"""Aggregation of SymmetryNet's point-wise symmetry predictions into one list per object
(paper Sec. "Symmetry inference", "Prediction aggregation").

Two methods (``AggregationConfig.method``):

- ``"slot"`` (default): each output slot gives one candidate, its direction the principal
  direction of the confidence-weighted n_i n_i^T of the points' predictions, through the
  object's predicted symmetry centre; its confidence is the mean point confidence of the slot
  times the share of points whose direction lies within ``inlier_deg`` of it (the released
  code's "mean presence x inlier fraction"). Slot candidates closer than ``eps`` in dense
  error to a more confident one are merged into it. With Hungarian slot assignment in training
  each slot learns one symmetry, so averaging per slot keeps every good point-wise prediction.
- ``"dbscan"`` (the paper's): candidates with confidence under ``min_confidence`` are dropped;
  the rest are clustered with DBSCAN (scikit-learn); a core sample needs
  ``ceil(min_fraction x N)`` candidates within ``eps`` (a count, not a confidence sum); each
  cluster gives one symmetry whose confidence is the cluster's total weight over the number
  of points.

Either way the candidate planes and axes pass through one anchor per point: the predicted
symmetry centre (``anchor="centre"``, default: every YCB symmetry passes through the object's
centre, so a tilt of the predicted direction does not become an offset) or the point's own
predicted foot (``anchor="foot"``, the paper's parametrisation).

Conventions:
- Inputs are numpy arrays (torch tensors are accepted and copied) in the camera frame, metres;
  directions need not be unit and their sign is arbitrary (n and -n are the same plane; an
  axis a and -a are the same axis).
- Output: :class:`~symmetrynet.geometry.Reflection` / :class:`~symmetrynet.geometry.Rotation`
  in the same frame, sorted by confidence (highest first). A returned symmetry's point is the
  foot of the points' centroid on the plane / axis.
- Rotation orders from ``order_probs`` (P, R): class 0 = continuous (order 0), class c >= 1 =
  order c + 1.

Dissimilarity. The paper clusters with its dense measure between two symmetries (the distance
between the object's points transformed by either). Here each candidate is mapped to a short
vector whose Euclidean distance is exactly that measure in RMS form, over all N object points x_i
(centred on their centroid, covariance S = L L^T):

- reflection (n unit, d = n . (p - c)): e = 2 [vec(n n^T L), d n] (12 numbers, sign-free), and
  ||e_a - e_b||^2 = mean_i ||T_a(x_i) - T_b(x_i)||^2;
- rotation (a unit, q = the foot of the centroid on the axis, relative to the centroid):
  e = [sqrt(3/2) vec(a a^T L), sqrt(3/2) q, sqrt(1/2) vec([a]_x L), -sqrt(1/2) a x q]
  (24 numbers), and ||e_a - e_b||^2 = mean over i and over the angles Gamma = {k pi / 8,
  k = 1..16} of ||T_a^gamma(x_i) - T_b^gamma(x_i)||^2 (exact: the rotated points are a
  first-degree trigonometric polynomial of gamma, which 16 equally spaced angles average
  exactly). The axes are first sign-aligned to the principal direction of sum_j w_j a_j a_j^T,
  since rotating about -a is rotating the other way about a (so a second axis at about 90
  degrees to the dominant one may get mixed signs and split; SymmetryNet predicts one axis).

Scale. The vectors are divided by ``scale``, the confidence-weighted median over the candidates
of rho, the largest distance of the points to the candidate's plane (axis): the normaliser of
the paper's dense symmetry error (Eq. metric_ref / metric_rot, ``geometry.reflection_error``).
So the distance between two candidates is an RMS dense error: it is at least the paper's
mean-based error (RMS >= mean; for a tilted or shifted plane 1 to ~1.3 times it) and the two
agree where rho of the plane compared is near the median rho. ``eps = 0.2`` therefore means
"dense error about 0.2", the paper's eps.

Speed. scikit-learn's DBSCAN costs ~15 us per sample (a Python loop over neighbourhoods) and
grows with the neighbourhood size, so it runs on a seeded uniform subsample of at most
``max_candidates`` candidates, their weights scaled by P / m (an unbiased estimate of each
neighbourhood's weight). Every kept candidate then joins the cluster of its nearest core sample
within eps (none: noise), and the cluster's weight, representative and order use all of them.
At these sizes one thread is faster than several (and much faster on a busy machine), so by
default the work runs with BLAS / OpenMP limited to one thread (threadpoolctl, scoped to the
call).
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.spatial import cKDTree

from symmetrynet._threads import single_threaded
from symmetrynet.geometry import Reflection, Rotation

logger = logging.getLogger(__name__)

_SCALE_CANDIDATES = 64
"""At most this many candidates (a seeded subsample) give the median rho of ``scale``."""


METHODS = ("slot", "dbscan")
ANCHORS = ("centre", "foot")


@dataclass
class AggregationConfig:
    """Aggregation settings (paper Sec. "Implementation details" for DBSCAN: eps 0.2, 500 of
    1000 points, confidence filter 0.2)."""

    method: str = "slot"
    """"slot" (one candidate per output slot) or "dbscan" (the paper's clustering)."""
    anchor: str = "centre"
    """"centre" (through the predicted symmetry centre) or "foot" (each point's foot)."""
    eps: float = 0.2
    """DBSCAN eps, and the merge distance of slot candidates, in (RMS) dense-symmetry-error
    units (see the module docstring)."""
    min_fraction: float = 0.25
    """DBSCAN: min_samples = ceil(min_fraction * num_points) candidates."""
    min_confidence: float = 0.1
    """DBSCAN: candidates with a smaller confidence are dropped before clustering; slot:
    slot candidates with a smaller confidence are dropped."""
    inlier_deg: float = 20.0
    """Slot: points whose direction is within this angle of the slot's are its inliers."""
    drop_implied: bool = True
    """Drop the planes that a more confident continuous rotation implies
    (:func:`drop_implied_planes`)."""
    max_candidates: int = 250
    """DBSCAN runs on at most this many candidates (seeded uniform subsample, weights scaled)."""
    seed: int = 0
    """Seed of the candidate subsample (the result is deterministic for given inputs)."""
    single_thread: bool = True
    """Limit BLAS / OpenMP to one thread during the call (faster at these sizes)."""

    def __post_init__(self) -> None:
        if self.method not in METHODS:
            raise ValueError(f"method must be one of {METHODS}, got {self.method!r}")
        if self.anchor not in ANCHORS:
            raise ValueError(f"anchor must be one of {ANCHORS}, got {self.anchor!r}")
        if not 0 < self.inlier_deg <= 90:
            raise ValueError(f"inlier_deg must be in (0, 90], got {self.inlier_deg}")
        if not (self.eps > 0 and math.isfinite(self.eps)):
            raise ValueError(f"eps must be a positive finite number, got {self.eps}")
        if not 0 < self.min_fraction <= 1:
            raise ValueError(f"min_fraction must be in (0, 1], got {self.min_fraction}")
        if not 0 <= self.min_confidence <= 1:
            raise ValueError(f"min_confidence must be in [0, 1], got {self.min_confidence}")
        if self.max_candidates < 1:
            raise ValueError(f"max_candidates must be >= 1, got {self.max_candidates}")


# ---------------------------------------------------------------------------- threads


# ---------------------------------------------------------------------------- inputs


def _array(name: str, value: Any, shape: tuple) -> np.ndarray:
    """float64 copy of value, checked against shape (None = any size)."""
    if hasattr(value, "detach"):  # torch.Tensor
        value = value.detach().cpu().numpy()
    a = np.array(value, dtype=np.float64)
    wrong = a.ndim != len(shape) or any(
        s is not None and s != d for s, d in zip(shape, a.shape, strict=True)
    )
    if wrong:
        want = "(" + ", ".join("N" if s is None else str(s) for s in shape) + ")"
        raise ValueError(f"{name} must have shape {want}, got {a.shape}")
    return a


def _object_points(points: Any) -> np.ndarray:
    pts = _array("points", points, (None, 3))
    if len(pts) == 0 or not np.all(np.isfinite(pts)):
        raise ValueError(f"points must be a non-empty finite (N, 3) array, got shape {pts.shape}")
    return pts


def _candidates(points: Any, directions: Any, confidence: Any, names: tuple[str, str]):
    """Checked (P, 3), (P, 3), (P,) arrays; directions unit; also the finite, non-zero mask."""
    p = _array(names[0], points, (None, 3))
    v = _array(names[1], directions, (len(p), 3))
    w = _array("confidence", confidence, (len(p),))
    norm = np.linalg.norm(v, axis=1)
    ok = np.isfinite(p).all(1) & np.isfinite(v).all(1) & np.isfinite(w) & (norm > 1e-12)
    v = v / np.where(ok, norm, 1.0)[:, None]
    if not ok.all():
        logger.debug("dropping %d non-finite or zero-direction candidates", int((~ok).sum()))
    return p, v, w, ok


def _num_points(num_points: int | None, pts: np.ndarray) -> int:
    n = len(pts) if num_points is None else int(num_points)
    if n < 1:
        raise ValueError(f"num_points must be >= 1, got {num_points}")
    return n


# ---------------------------------------------------------------------------- embeddings


def _centred(points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Centroid c (3,), centred points Y (N, 3) and L (3, 3) with L L^T = Y^T Y / N."""
    c = points.mean(0)
    y = points - c
    evals, evecs = np.linalg.eigh(y.T @ y / len(y))
    return c, y, evecs * np.sqrt(np.clip(evals, 0.0, None))


def reflection_embedding(points: Any, plane_points: Any, normals: Any) -> np.ndarray:
    """Vectors e (P, 12), metres, of P planes (plane_points, normals (P, 3), any sign/length)
    such that ||e_a - e_b|| = sqrt(mean_i ||T_a(x_i) - T_b(x_i)||^2) over points x_i (N, 3).
    """
    pts = _object_points(points)
    p = _array("plane_points", plane_points, (None, 3))
    n = _array("normals", normals, (len(p), 3))
    n = n / np.linalg.norm(n, axis=1, keepdims=True)
    c, _, L = _centred(pts)
    return _reflection_embedding(c, L, p, n)


def _reflection_embedding(c: np.ndarray, L: np.ndarray, p: np.ndarray, n: np.ndarray):
    d = ((p - c) * n).sum(1)
    outer = n[:, :, None] * (n @ L)[:, None, :]  # n n^T L, (P, 3, 3)
    return 2.0 * np.concatenate([outer.reshape(len(n), 9), d[:, None] * n], axis=1)


def _axis_feet(c: np.ndarray, p: np.ndarray, a: np.ndarray) -> np.ndarray:
    """Feet (P, 3) of the centroid c on the axes (p, a), relative to c."""
    q = p - c
    return q - (q * a).sum(1, keepdims=True) * a


def rotation_embedding(points: Any, axis_points: Any, axes: Any) -> np.ndarray:
    """Vectors e (P, 24), metres, of P axes (axis_points, axes (P, 3), any length; the sign is
    used as given) such that ||e_a - e_b||^2 = mean over points x_i (N, 3) and over the angles
    Gamma of ||T_a^gamma(x_i) - T_b^gamma(x_i)||^2.
    """
    pts = _object_points(points)
    p = _array("axis_points", axis_points, (None, 3))
    a = _array("axes", axes, (len(p), 3))
    a = a / np.linalg.norm(a, axis=1, keepdims=True)
    c, _, L = _centred(pts)
    return _rotation_embedding(L, _axis_feet(c, p, a), a)


def _rotation_embedding(L: np.ndarray, q: np.ndarray, a: np.ndarray) -> np.ndarray:
    count = len(a)
    outer = (a[:, :, None] * (a @ L)[:, None, :]).reshape(count, 9)  # a a^T L
    cross = np.cross(a[:, None, :], L.T[None, :, :]).reshape(count, 9)  # ([a]_x L)^T
    c15, c05 = math.sqrt(1.5), math.sqrt(0.5)
    return np.concatenate([c15 * outer, c15 * q, c05 * cross, -c05 * np.cross(a, q)], axis=1)


def _principal(v: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Unit principal direction (3,) of sum_j w_j v_j v_j^T."""
    return np.linalg.eigh((v * w[:, None]).T @ v)[1][:, -1]


def _aligned(v: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Directions v (P, 3) flipped to point along their weighted principal direction."""
    sign = np.where(v @ _principal(v, w) < 0, -1.0, 1.0)
    return v * sign[:, None]


def _weighted_median(x: np.ndarray, w: np.ndarray) -> float:
    order = np.argsort(x)
    cum = np.cumsum(w[order])
    return float(x[order][np.searchsorted(cum, 0.5 * cum[-1])])


# ---------------------------------------------------------------------------- clustering


def _cluster(x: np.ndarray, w: np.ndarray, num_points: int, config: AggregationConfig):
    """Cluster labels (P,) (-1 = noise) of the embedded candidates x (P, D) with weights w."""
    count = len(x)
    rng = np.random.default_rng(config.seed)
    if count > config.max_candidates:
        sub = np.sort(rng.choice(count, config.max_candidates, replace=False))
    else:
        sub = np.arange(count)
    min_samples = max(1, math.ceil(config.min_fraction * num_points - 1e-9))
    import sklearn  # here: scikit-learn takes 0.4 s to import, and only "dbscan" needs it
    from sklearn.cluster import DBSCAN

    db = DBSCAN(eps=config.eps, min_samples=min_samples, metric="euclidean", algorithm="brute")
    # inputs are checked here already; scikit-learn's own checks cost ~0.5 ms a call
    with sklearn.config_context(assume_finite=True, skip_parameter_validation=True):
        db.fit(x[sub], sample_weight=np.full(len(sub), count / len(sub)))
    core = db.core_sample_indices_
    labels = np.full(count, -1, dtype=np.intp)
    if len(core):
        tree = cKDTree(x[sub][core], leafsize=64, balanced_tree=False, compact_nodes=False)
        dist, nearest = tree.query(x, distance_upper_bound=config.eps)
        hit = np.isfinite(dist)
        labels[hit] = db.labels_[core[nearest[hit]]]
    logger.debug(
        "DBSCAN on %d of %d candidates (min_samples %d): %d core, %d clusters, %d noise",
        len(sub),
        count,
        min_samples,
        len(core),
        labels.max() + 1,
        int((labels < 0).sum()),
    )
    return labels


def _scale(rho_fn, count: int, w: np.ndarray, seed: int) -> float:
    """Confidence-weighted median of rho over (a seeded subsample of) the candidates."""
    rng = np.random.default_rng(seed + 1)
    idx = np.arange(count)
    if count > _SCALE_CANDIDATES:
        idx = rng.choice(count, _SCALE_CANDIDATES, replace=False)
    return max(_weighted_median(rho_fn(idx), w[idx]), 1e-9)


# ---------------------------------------------------------------------------- public


def aggregate_reflections(
    points: Any,
    plane_points: Any,
    normals: Any,
    confidence: Any,
    num_points: int | None = None,
    config: AggregationConfig | None = None,
) -> list[Reflection]:
    """Cluster P candidate planes into reflections.

    points: (N, 3) the object's observed points (camera frame, metres), which define the
    dissimilarity; plane_points, normals: (P, 3) candidate planes (normals of any length and
    sign), e.g. N points x M slots flattened; confidence: (P,) in [0, 1]; num_points: N for
    min_samples and the confidences (default len(points)).

    Returns one Reflection per cluster, its confidence = cluster weight / num_points (clipped to
    1), sorted by confidence (highest first); [] when nothing clusters.
    """
    config = config or AggregationConfig()
    with single_threaded(config.single_thread):
        return _aggregate_reflections(points, plane_points, normals, confidence, num_points, config)


def _aggregate_reflections(points, plane_points, normals, confidence, num_points, config):
    pts = _object_points(points)
    num = _num_points(num_points, pts)
    p, n, w, ok = _candidates(plane_points, normals, confidence, ("plane_points", "normals"))
    keep = ok & (w >= config.min_confidence)
    p, n, w = p[keep], n[keep], w[keep]
    if len(p) == 0:
        return []
    c, y, L = _centred(pts)

    def rho(idx: np.ndarray) -> np.ndarray:
        return np.abs(y @ n[idx].T - ((p[idx] - c) * n[idx]).sum(1)).max(0)

    scale = _scale(rho, len(p), w, config.seed)
    labels = _cluster(_reflection_embedding(c, L, p, n) / scale, w, num, config)

    out = []
    for label in np.unique(labels[labels >= 0]):
        m = labels == label
        wm, nm = w[m], _aligned(n[m], w[m])
        normal = (nm * wm[:, None]).sum(0)
        normal /= np.linalg.norm(normal)
        offset = np.average(((p[m] - c) * nm).sum(1), weights=wm)
        conf = min(1.0, float(wm.sum()) / num)
        out.append(Reflection(c + offset * normal, normal, conf))
    out.sort(key=lambda s: -s.confidence)
    logger.debug("aggregated %d reflection candidates into %d planes", len(p), len(out))
    return out


def aggregate_rotations(
    points: Any,
    axis_points: Any,
    axes: Any,
    confidence: Any,
    order_probs: Any | None = None,
    num_points: int | None = None,
    config: AggregationConfig | None = None,
) -> list[Rotation]:
    """Cluster P candidate axes into rotation symmetries.

    points: (N, 3) object points (camera frame, metres); axis_points, axes: (P, 3) candidate
    axes (any length and sign); confidence: (P,); order_probs: (P, R) probabilities over the
    classes [continuous, 2, 3, ..., R] (class 0 = order 0, class c >= 1 = order c + 1), None ->
    every cluster is continuous; num_points as in :func:`aggregate_reflections`.

    Returns one Rotation per cluster (order = argmax of the cluster's confidence-weighted sum of
    order_probs; confidence = cluster weight / num_points, clipped to 1), highest first.
    """
    config = config or AggregationConfig()
    with single_threaded(config.single_thread):
        args = (points, axis_points, axes, confidence, order_probs, num_points, config)
        return _aggregate_rotations(*args)


def _aggregate_rotations(points, axis_points, axes, confidence, order_probs, num_points, config):
    pts = _object_points(points)
    num = _num_points(num_points, pts)
    p, a, w, ok = _candidates(axis_points, axes, confidence, ("axis_points", "axes"))
    probs = None
    if order_probs is not None:
        probs = _array("order_probs", order_probs, (len(p), None))
        if probs.shape[1] < 1:
            raise ValueError(f"order_probs must have shape (P, R) with R >= 1, got {probs.shape}")
        ok &= np.isfinite(probs).all(1)
    keep = ok & (w >= config.min_confidence)
    p, a, w = p[keep], a[keep], w[keep]
    probs = None if probs is None else probs[keep]
    if len(p) == 0:
        return []
    c, y, L = _centred(pts)
    a = _aligned(a, w)
    q = _axis_feet(c, p, a)

    def rho(idx: np.ndarray) -> np.ndarray:
        # ||y - q||^2 - ((y - q) . a)^2 with q . a = 0
        qi = q[idx]
        sq = (y * y).sum(1)[:, None] - 2.0 * y @ qi.T + (qi * qi).sum(1) - (y @ a[idx].T) ** 2
        return np.sqrt(np.clip(sq, 0.0, None).max(0))

    scale = _scale(rho, len(p), w, config.seed)
    labels = _cluster(_rotation_embedding(L, q, a) / scale, w, num, config)

    out = []
    for label in np.unique(labels[labels >= 0]):
        m = labels == label
        wm, am = w[m], _aligned(a[m], w[m])
        axis = (am * wm[:, None]).sum(0)
        axis /= np.linalg.norm(axis)
        foot = q[m] - (q[m] @ axis)[:, None] * axis
        order = 0
        if probs is not None:
            cls = int(np.argmax(wm @ probs[m]))
            order = 0 if cls == 0 else cls + 1
        conf = min(1.0, float(wm.sum()) / num)
        out.append(Rotation(c + np.average(foot, axis=0, weights=wm), axis, order, conf))
    out.sort(key=lambda s: -s.confidence)
    logger.debug("aggregated %d rotation candidates into %d axes", len(p), len(out))
    return out


# ---------------------------------------------------------------------------- per slot


def _slot_inputs(points, centre, directions, confidence, name: str):
    """Checked object points (N, 3), anchors (M, 3) (from one centre (3,) or one per slot),
    unit directions (N, M, 3), weights (N, M) and the finite mask (N, M)."""
    pts = _object_points(points)
    v = _array(name, directions, (None, None, 3))
    c = _array("centre", centre, (3,) if np.ndim(centre) == 1 else (v.shape[1], 3))
    if not np.all(np.isfinite(c)):
        raise ValueError(f"centre must be finite, got {c}")
    c = np.broadcast_to(c, (v.shape[1], 3))
    w = _array("confidence", confidence, v.shape[:2])
    norm = np.linalg.norm(v, axis=-1)
    ok = np.isfinite(v).all(-1) & np.isfinite(w) & (norm > 1e-12)
    v = np.where(ok[..., None], v / np.where(ok, norm, 1.0)[..., None], 0.0)
    return pts, c, v, np.where(ok, np.clip(w, 0.0, 1.0), 0.0), ok


def _slot_weights(w: np.ndarray, ok: np.ndarray) -> np.ndarray:
    """One slot's point weights (N,): its confidences, or its valid points alike when every
    confidence is 0."""
    return w if w.sum() > 1e-12 else ok.astype(np.float64)


def _slot_direction(v: np.ndarray, w: np.ndarray, ok: np.ndarray, inlier_deg: float):
    """Unit direction (3,) of one slot's points' directions v (N, 3) with weights w (N,), and
    the confidence: mean weight x weighted share of points within ``inlier_deg`` of it."""
    weights = _slot_weights(w, ok)
    direction = _principal(v, weights)
    inlier = np.abs(v @ direction) >= math.cos(math.radians(inlier_deg))
    share = float((weights * inlier).sum() / max(weights.sum(), 1e-12))
    return direction, float(w.mean()) * share


def _merge(found: list, embed, rho, eps: float) -> list:
    """Candidates sorted by confidence, each dropped when it is within ``eps`` (RMS dense error,
    normalised by the larger rho) of a kept, more confident one."""
    found = sorted(found, key=lambda s: -s.confidence)
    kept: list = []
    kept_e: list[np.ndarray] = []
    kept_rho: list[float] = []
    for s in found:
        e, r = embed(s), rho(s)
        pairs = zip(kept_e, kept_rho, strict=True)
        if all(np.linalg.norm(e - f) / max(r, q, 1e-9) >= eps for f, q in pairs):
            kept.append(s)
            kept_e.append(e)
            kept_rho.append(r)
    return kept


def aggregate_slot_reflections(
    points: Any,
    centre: Any,
    normals: Any,
    confidence: Any,
    config: AggregationConfig | None = None,
) -> list[Reflection]:
    """One reflection per output slot through the predicted symmetry centre.

    points: (N, 3) the object's observed points (camera frame, metres); centre: (3,) the
    predicted symmetry centre, or (M, 3) a point per slot; normals: (N, M, 3) each point's
    normal per slot (any length and sign); confidence: (N, M) in [0, 1]. Returns the slots'
    planes with confidence at least ``min_confidence``, duplicates merged, highest confidence first.
    """
    config = config or AggregationConfig()
    pts, c, n, w, ok = _slot_inputs(points, centre, normals, confidence, "normals")
    mean, y, L = _centred(pts)
    found = []
    for m in range(n.shape[1]):
        if not ok[:, m].any():
            continue
        normal, conf = _slot_direction(n[:, m], w[:, m], ok[:, m], config.inlier_deg)
        if conf >= config.min_confidence:
            found.append(Reflection(c[m], normal, conf))

    def embed(s: Reflection) -> np.ndarray:
        return _reflection_embedding(mean, L, s.point[None], s.normal[None])[0]

    def rho(s: Reflection) -> float:
        return float(np.abs(y @ s.normal - (s.point - mean) @ s.normal).max())

    return _merge(found, embed, rho, config.eps)


def aggregate_slot_rotations(
    points: Any,
    centre: Any,
    axes: Any,
    confidence: Any,
    order_probs: Any | None = None,
    config: AggregationConfig | None = None,
) -> list[Rotation]:
    """One rotation per output slot through the predicted symmetry centre.

    points: (N, 3); centre: (3,) or (M, 3) as in :func:`aggregate_slot_reflections`; axes:
    (N, M, 3) each point's axis per slot (any length and sign); confidence: (N, M);
    order_probs: (N, M, R) over [continuous, 2, ..., R] (None: every axis continuous). The
    order is the argmax of the slot's confidence-weighted mean order probabilities. Returns as
    :func:`aggregate_slot_reflections`.
    """
    config = config or AggregationConfig()
    pts, c, a, w, ok = _slot_inputs(points, centre, axes, confidence, "axes")
    probs = None
    if order_probs is not None:
        probs = _array("order_probs", order_probs, (*a.shape[:2], None))
    mean, y, L = _centred(pts)
    found = []
    for m in range(a.shape[1]):
        if not ok[:, m].any():
            continue
        axis, conf = _slot_direction(a[:, m], w[:, m], ok[:, m], config.inlier_deg)
        order = 0
        if probs is not None:
            weights = _slot_weights(w[:, m], ok[:, m])
            cls = int(np.argmax(weights @ np.nan_to_num(probs[:, m])))
            order = 0 if cls == 0 else cls + 1
        if conf >= config.min_confidence:
            found.append(Rotation(c[m], axis, order, conf))

    def embed(s: Rotation) -> np.ndarray:
        q = _axis_feet(mean, s.point[None], s.axis[None])
        return _rotation_embedding(L, q, s.axis[None])[0]

    def rho(s: Rotation) -> float:
        rel = y - (s.point - mean)
        return float(np.linalg.norm(rel - (rel @ s.axis)[:, None] * s.axis, axis=1).max())

    return _merge(found, embed, rho, config.eps)


# ---------------------------------------------------------------------------- implied


DROP_RATIO = 3.0
"""A plane containing a continuous axis is dropped unless it is more than this many times as
confident as the axis (measured on 200 held-out rendered objects: reflection best F1 0.594
with 1, 0.604 with 3 or more; rotations unchanged)."""


def drop_implied_planes(symmetries: list, max_deg: float = 10.0, max_offset: float = 0.01) -> list:
    """The symmetries without the reflections that a continuous rotation implies: planes that
    contain its axis (normal within ``max_deg`` degrees of perpendicular to the axis, the axis
    point within ``max_offset`` metres of the plane) and at most ``DROP_RATIO`` times as
    confident as it. An object
    with a continuous rotation has every such plane; YCB-Video's annotations, like the paper's,
    list the axis alone. Order is kept."""
    axes = [s for s in symmetries if isinstance(s, Rotation) and s.order == 0]
    sin_max = math.sin(math.radians(max_deg))

    def implied(s) -> bool:
        return isinstance(s, Reflection) and any(
            abs(float(s.normal @ r.axis)) <= sin_max
            and abs(float((r.point - s.point) @ s.normal)) <= max_offset
            and (s.confidence or 0.0) <= DROP_RATIO * (r.confidence or 0.0)
            for r in axes
        )

    return [s for s in symmetries if not implied(s)]
