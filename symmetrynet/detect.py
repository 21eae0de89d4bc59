"""Geometric symmetry detection on point clouds: reflection planes and rotation axes with a
residual each (``symnet annotate`` writes them in the registry's format; run on one view's
partial cloud, it is the "geometric fitting" baseline the paper compares against).

Conventions (as :mod:`symmetrynet.geometry`):
- Units: metres, in the frame of the input points (model frame for complete models, camera
  frame for an observed cloud).
- Reflection: the plane through ``point`` p with unit ``normal`` n, T(x) = x - 2 ((x - p) . n) n.
- Rotation symmetry: the axis through ``point`` p with unit ``axis`` a (right-hand rule) and an
  ``order``: 0 = continuous, k >= 2 = discrete (smallest angle 2 pi / k).
- Rotation matrices act on column vectors (applied here to rows as x @ R.T).
- Results are in canonical form (``Reflection.canonical()`` / ``Rotation.canonical()``).
- Residual of a symmetry T on points P: the mean over x in P of the distance from T(x) to its
  nearest neighbour in P, metres. A continuous rotation is scored at
  :attr:`DetectorConfig.continuous_angles_deg` (30, 60, ..., 180 degrees), a discrete one of
  order k at 2 pi j / k, j = 1..k // 2, about the canonical axis, and the residual is the mean
  over those angles: the registry's ``residual_mm`` (``ycb_tools/tables/ycbv_symmetries.json``)
  in metres. ``relative_residual`` divides it by the diameter (largest distance of two points).

Method. An exact symmetry of a point set fixes its centroid, and the middle of its extent along
a symmetry plane's normal (or across an axis) lies on the plane (axis) whatever the sampling
density; candidates start at either point, whichever scores better. This holds on a partial
cloud too, for what stays symmetric there. Candidate directions are the three PCA axes and a
Fibonacci sampling of the hemisphere. Each is scored on a small subsample against a k-d tree of
all points (distances truncated): as a plane normal, and as an axis at the angles 2 pi / p for
the primes p dividing some order (an axis of order k fits 2 pi / p for each prime p | k, a
continuous one fits all). Local minima over the direction graph are refined by Nelder-Mead over
direction and position on the subsample, again on a larger one, scored on all points, and the
accepted ones polished on up to 1500 points. The order of an axis: 0 if every tested angle fits,
else the largest k whose angles 2 pi j / k all fit, where an angle fits if its residual is
within ``fit_ratio`` of the best angle's on that axis (a continuous axis fits every order, so
it is reported as 0, never as 10).

Acceptance. A perfect symmetry of N samples of a surface still leaves a residual of about one
sampling spacing s (mean distance from a point to its nearest other point): T(P) and P are two
different samplings of the surface. The thresholds are therefore in spacings. A symmetry is kept
when, over the nearest-neighbour distances d of the transformed points (scored angles pooled):
- mean(d) <= ``max_spacing_ratio`` x s, and <= ``max_relative_residual`` x diameter (this one
  only binds on clouds too sparse to judge: spacing above ~3% of the diameter);
- quantile(d, 0.99) <= ``max_tail_spacing_ratio`` x s: a localised mismatch, such as the mug's
  handle under rotation about the mug's axis (12.7 s), barely moves the mean but fills the tail;
- mean(d) <= ``max_displacement_ratio`` x mean |T(x) - x|: a transformation that hardly moves
  the points fits any cloud. This is how a flat object's mid-plane is treated: the scissors'
  blade plane (a 4 mm thin cloud: residual 19% of the displacement) is rejected; the clamps'
  mid-planes (12% at most), which the registry annotates, are kept.
On the 21 YCB-Video ``points.xyz`` the registry's symmetries have mean <= 1.63 s (<= 1.9% of the
diameter), tail <= 6.2 s, displacement ratio <= 0.12, and the defaults recover all of them. The
scissors give nothing (their left-right plane: 1.82 s). The banana and the power drill, which the
registry leaves without symmetry as SymmetryNet does, each give one mirror plane: the drill's
two body shells about its mid-plane (0.99 s) and the banana about the plane it curves in (1.2 s)
are geometric symmetries as good as the registry's, and no threshold that keeps those drops them.
Clouds of more than ``max_points`` points are randomly subsampled first, so that the spacing,
and with it the tolerance, is that of the models (2621 points).

Implied symmetries (``report_implied``):
- A continuous axis makes every plane containing it a reflection plane (a surface of revolution
  is mirror symmetric about each plane through its axis). Such planes are implied; a plane
  perpendicular to the axis is not (a can has one, a bowl does not), as in the registry.
- Two perpendicular reflection planes compose to the rotation by pi about their common line: a
  box's three order-2 axes, the mustard bottle's axis, and the order-2 axes of a can
  perpendicular to its axis (its perpendicular plane with a plane through the axis). Such
  order-2 rotations are implied. Rotations of order >= 3 and continuous ones are never implied:
  their order is information the planes do not state (a square block's order-4 axis, a
  hexagonal prism's order-6 axis are reported beside their planes).
With ``report_implied=False`` (default: the registry's convention) implied symmetries are
dropped (the search skips most of them); with ``True`` those it finds are returned with
``implied=True``.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, cast

import numpy as np
from scipy.optimize import minimize
from scipy.spatial import ConvexHull, QhullError, cKDTree
from scipy.spatial.distance import pdist

from symmetrynet.geometry import Reflection, Rotation, reflect_points_np

logger = logging.getLogger(__name__)

__all__ = ["DetectedSymmetry", "DetectorConfig", "detect_symmetries", "to_registry_entry"]

_PRIMES = (2, 3, 5, 7, 11, 13, 17, 19, 23, 29, 31)
_GRID_MARGIN = 2.0
"""Direction-grid minima are refined if their score is within this factor of the threshold (a
grid direction is up to about 5 degrees off; the registry's symmetries score <= 1.1 there)."""
_SCREEN_MARGIN = 1.3
"""A candidate refined on the subsample goes on if its residual there is within this factor of
the threshold (a mean of ``sample_size`` = 100 distances is good to about 6%)."""
_POLISH_DEG, _POLISH_FEV, _POLISH_POINTS = 0.5, 40, 1500
"""Initial step (degrees), evaluations and points (a subsample when there are more) of the
last Nelder-Mead, which polishes an accepted symmetry."""
_NORMAL_NEIGHBOURS = 10
"""Points whose spread gives a cloud point's surface normal (point-to-plane refinement)."""
_DAMPING = 1e-3
"""Relative damping of the point-to-plane Gauss-Newton steps."""


@dataclass(frozen=True)
class DetectorConfig:
    """Thresholds and search sizes of :func:`detect_symmetries` (module docstring: method).

    Attributes:
        max_relative_residual: largest accepted residual, fraction of the diameter.
        max_spacing_ratio: largest accepted residual, in sampling spacings.
        max_tail_spacing_ratio: largest accepted 99th percentile of the nearest-neighbour
            distances, in sampling spacings.
        max_displacement_ratio: largest accepted residual over the mean distance the
            transformation moves the points.
        num_directions: candidate directions on the hemisphere (Fibonacci), besides PCA axes.
        orders: discrete rotation orders tried (each >= 2).
        continuous_angles_deg: angles a continuous axis is scored at (as the registry).
        fit_ratio: an angle fits an axis when its residual is at most this times the best
            angle's on that axis.
        dedup_angle_deg: two planes (axes) closer than this in direction, sign-agnostic, and
            than ``dedup_offset`` in position are one; the same tolerances decide "contains"
            and "perpendicular" for implied symmetries.
        dedup_offset: position tolerance, fraction of the diameter.
        max_points: larger clouds are subsampled to this many points first.
        sample_size: points of the subsample that scores the directions and starts refinement.
        refine_sample_size: points of the subsample of the second refinement.
        max_candidates: most direction-grid minima refined per kind (reflection, rotation).
        report_implied: return implied symmetries flagged ``implied=True`` instead of dropping
            them (module docstring).
        seed: subsampling seed; the result is deterministic for a given seed.
        workers: threads for the large k-d tree queries (-1: all cores).
    """

    max_relative_residual: float = 0.05
    max_spacing_ratio: float = 1.75
    max_tail_spacing_ratio: float = 9.0
    max_displacement_ratio: float = 0.15
    num_directions: int = 300
    orders: tuple[int, ...] = tuple(range(2, 11))
    continuous_angles_deg: tuple[float, ...] = (30.0, 60.0, 90.0, 120.0, 150.0, 180.0)
    fit_ratio: float = 1.3
    dedup_angle_deg: float = 5.0
    dedup_offset: float = 0.02
    max_points: int = 3000
    sample_size: int = 100
    refine_sample_size: int = 600
    max_candidates: int = 10
    report_implied: bool = False
    seed: int = 0
    workers: int = -1

    def __post_init__(self) -> None:
        for name in (
            "max_relative_residual",
            "max_spacing_ratio",
            "max_tail_spacing_ratio",
            "max_displacement_ratio",
            "dedup_angle_deg",
            "dedup_offset",
        ):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be positive, got {getattr(self, name)}")
        for name in (
            "num_directions",
            "max_points",
            "sample_size",
            "refine_sample_size",
            "max_candidates",
        ):
            if int(getattr(self, name)) < 1:
                raise ValueError(f"{name} must be at least 1, got {getattr(self, name)}")
        if not self.orders or any(int(k) < 2 or int(k) > 30 for k in self.orders):
            raise ValueError(f"orders must be in 2..30, got {self.orders}")
        if not self.continuous_angles_deg or any(
            not 0 < a <= 180 for a in self.continuous_angles_deg
        ):
            raise ValueError(
                f"continuous_angles_deg must be in (0, 180], got {self.continuous_angles_deg}"
            )
        if not self.fit_ratio >= 1:
            raise ValueError(f"fit_ratio must be >= 1, got {self.fit_ratio}")


@dataclass(frozen=True)
class DetectedSymmetry:
    """One detected symmetry.

    Attributes:
        symmetry: a :class:`~symmetrynet.geometry.Reflection` or
            :class:`~symmetrynet.geometry.Rotation`, in canonical form (``canonical()``).
        residual: metres, mean nearest-neighbour distance of the transformed points to the
            points (rotations: mean over the scored angles, module docstring); over the
            working cloud, i.e. at most ``max_points`` of the points.
        relative_residual: residual / diameter of the (working) points.
        implied: the symmetry follows from others (module docstring); only returned with
            ``DetectorConfig.report_implied``.
        details: diagnostics: ``spacing_ratio`` (residual / spacing), ``tail_spacing_ratio``,
            ``displacement_ratio`` and, for rotations, ``angle_residuals`` (degrees -> metres).
    """

    symmetry: Reflection | Rotation
    residual: float
    relative_residual: float
    implied: bool = False
    details: dict[str, Any] = field(default_factory=dict, compare=False, repr=False)

    @property
    def kind(self) -> str:
        """``"reflection"`` or ``"rotation"``."""
        return "reflection" if isinstance(self.symmetry, Reflection) else "rotation"

    def to_dict(self) -> dict:
        """The symmetry's ``to_dict()`` JSON form plus ``residual`` (m), ``relative_residual``
        and ``implied``."""
        return {
            **self.symmetry.to_dict(),
            "residual": self.residual,
            "relative_residual": self.relative_residual,
            "implied": self.implied,
        }


# ---------------------------------------------------------------------------- small geometry


def _fibonacci_hemisphere(n: int) -> np.ndarray:
    """(n, 3) unit directions spread evenly over the hemisphere z > 0."""
    i = np.arange(n) + 0.5
    z = 1.0 - i / n
    phi = i * math.pi * (3.0 - math.sqrt(5.0))
    r = np.sqrt(np.clip(1.0 - z * z, 0.0, None))
    return np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=1)


def _basis(d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two unit vectors completing the unit vector d (3,) to an orthonormal basis."""
    e1 = np.cross(d, np.eye(3)[int(np.argmin(np.abs(d)))])
    e1 /= np.linalg.norm(e1)
    return e1, np.cross(d, e1)


def _rotation_matrices(axes: np.ndarray, angles: np.ndarray) -> np.ndarray:
    """Rodrigues' formula: (D, K, 3, 3) rotations by angles (K,) radians about unit axes (D, 3)."""
    x, y, z = axes[:, 0], axes[:, 1], axes[:, 2]
    zero = np.zeros_like(x)
    skew = np.stack(
        [np.stack([zero, -z, y], -1), np.stack([z, zero, -x], -1), np.stack([-y, x, zero], -1)],
        axis=-2,
    )  # (D, 3, 3)
    outer = axes[:, :, None] * axes[:, None, :]
    s, c = np.sin(angles)[None, :, None, None], np.cos(angles)[None, :, None, None]
    return c * np.eye(3) + s * skew[:, None] + (1.0 - c) * outer[:, None]


def _line_angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    """Angle (degrees) between two unit directions, sign-agnostic."""
    return math.degrees(math.acos(min(1.0, abs(float(a @ b)))))


def _line_distance(p: np.ndarray, a: np.ndarray, q: np.ndarray) -> float:
    """Distance of the point q to the line through p with unit direction a."""
    v = q - p
    return float(np.linalg.norm(v - (v @ a) * a))


def _diameter(points: np.ndarray) -> float:
    """Largest distance between two points (over the convex hull's vertices)."""
    try:
        hull = points[ConvexHull(points).vertices]
    except (QhullError, ValueError):  # flat or degenerate clouds
        hull = points
    return float(pdist(hull).max())


def _local_minima(directions: np.ndarray, scores: np.ndarray, k: int = 8) -> np.ndarray:
    """Indices of directions scoring <= their k nearest (sign-agnostic), best first."""
    k = min(k, len(directions) - 1)
    cos = np.abs(directions @ directions.T)
    np.fill_diagonal(cos, -1.0)
    nbrs = np.argpartition(-cos, k - 1, axis=1)[:, :k]
    idx = np.flatnonzero(scores <= scores[nbrs].min(axis=1))
    return idx[np.argsort(scores[idx], kind="stable")]


# ---------------------------------------------------------------------------- scoring


@dataclass
class _Surface:
    """A cloud's k-d tree, scale and normals: what refining several symmetries of the same
    points (a predictor's planes, then its axes from planes) shares."""

    tree: cKDTree
    points: np.ndarray
    diameter: float
    _spacing: float | None = None
    _normals: np.ndarray | None = None

    @property
    def spacing(self) -> float:
        """Metres: the mean distance from a point to its nearest other point (computed once,
        when first asked: the refinement does not use it)."""
        if self._spacing is None:
            d, _ = self.tree.query(self.points, k=2)
            spacing = float(d[:, 1].mean())
            if not spacing > 0:  # duplicated points: fall back to the first distinct neighbour
                k = min(len(self.points), 8)
                spacing = float(np.median(self.tree.query(self.points, k=k)[0][:, 1:]))
            self._spacing = max(spacing, 1e-9 * self.diameter)
        return self._spacing

    def normals(self) -> np.ndarray:
        """(N, 3) unit surface normals of the points: the least-variance direction of each
        point's ``_NORMAL_NEIGHBOURS`` nearest points (sign arbitrary), computed once."""
        if self._normals is None:
            k = min(_NORMAL_NEIGHBOURS, len(self.points))
            _, idx = self.tree.query(self.points, k=k)
            nb = self.points[idx]
            nb -= nb.mean(axis=1, keepdims=True)
            self._normals = _least_variance_directions(nb)
        return self._normals


def _least_variance_directions(nb: np.ndarray) -> np.ndarray:
    """(M, 3) unit directions of least variance of M neighbourhoods nb (M, k, 3), centred: the
    eigenvectors of the smallest eigenvalue of their scatter matrices, in closed form (the
    trigonometric solution of the characteristic cubic, then the largest cross product of two
    rows of S - lambda I). Equal to ``np.linalg.eigh``'s to about 1e-5 degrees where the two
    smallest eigenvalues differ, four to five times faster on 1000 neighbourhoods (its
    batched LAPACK calls cost per matrix); sign arbitrary; an isotropic neighbourhood gets
    some unit vector."""
    x, y, z = nb[..., 0], nb[..., 1], nb[..., 2]
    a, b, c = (x * x).sum(1), (y * y).sum(1), (z * z).sum(1)
    d, e, f = (x * y).sum(1), (x * z).sum(1), (y * z).sum(1)
    q = (a + b + c) / 3
    p = np.sqrt(((a - q) ** 2 + (b - q) ** 2 + (c - q) ** 2 + 2 * (d * d + e * e + f * f)) / 6)
    s = np.where(p > 0, p, 1.0)
    A, B, C, D, E, F = (a - q) / s, (b - q) / s, (c - q) / s, d / s, e / s, f / s
    half_det = (A * (B * C - F * F) - D * (D * C - F * E) + E * (D * F - B * E)) / 2
    lam = q + 2 * p * np.cos(np.arccos(np.clip(half_det, -1.0, 1.0)) / 3 + 2 * math.pi / 3)
    rows = (np.stack([a - lam, d, e], -1), np.stack([d, b - lam, f], -1),
            np.stack([e, f, c - lam], -1))  # fmt: skip
    cand = np.stack([np.cross(rows[0], rows[1]), np.cross(rows[0], rows[2]),
                     np.cross(rows[1], rows[2])], axis=1)  # fmt: skip
    norms = np.linalg.norm(cand, axis=-1)
    pick = np.arange(len(nb))
    best = norms.argmax(axis=1)
    top = norms[pick, best]
    out = cand[pick, best] / np.where(top > 0, top, 1.0)[:, None]
    out[top == 0] = (0.0, 0.0, 1.0)
    return out


_SURFACES: dict[bytes, _Surface] = {}
"""The surfaces of the last few clouds, by their points' bytes (a pure function of them)."""
_SURFACES_KEPT = 4


def _surface(pts: np.ndarray) -> _Surface:
    key = pts.tobytes()
    found = _SURFACES.get(key)
    if found is not None:
        return found
    diameter = _diameter(pts)
    if not diameter > 0:
        raise ValueError("points must not all coincide")
    found = _Surface(cKDTree(pts), pts, diameter)
    while len(_SURFACES) >= _SURFACES_KEPT:
        _SURFACES.pop(next(iter(_SURFACES)))
    _SURFACES[key] = found
    return found


@dataclass
class _Cloud:
    """The working cloud, its k-d tree, scale and subsamples."""

    points: np.ndarray
    tree: cKDTree
    centroid: np.ndarray
    diameter: float
    screen: np.ndarray
    refine: np.ndarray
    polish: np.ndarray
    workers: int
    threshold: float = math.inf  # largest accepted mean residual, metres
    cap: float = math.inf  # truncation of the distances while searching, metres
    surface: _Surface | None = None

    @property
    def spacing(self) -> float:
        """Metres: the points' sampling spacing (:attr:`_Surface.spacing`)."""
        assert self.surface is not None
        return self.surface.spacing

    @property
    def normals(self) -> np.ndarray:
        """(N, 3) unit surface normals of the points (:meth:`_Surface.normals`)."""
        assert self.surface is not None
        return self.surface.normals()

    def nn(self, moved: np.ndarray, cap: float | None = None) -> np.ndarray:
        """Nearest-neighbour distances (...,) of the points moved (..., 3)."""
        flat = moved.reshape(-1, 3)
        workers = self.workers if len(flat) > 50_000 else 1  # threads cost ~1 ms per query
        bound = np.inf if cap is None else cap
        d, _ = self.tree.query(flat, workers=workers, distance_upper_bound=bound)
        if cap is not None:
            d = np.minimum(d, cap)
        return d.reshape(moved.shape[:-1])


def _rotate(pts: np.ndarray, p: np.ndarray, a: np.ndarray, angles: np.ndarray) -> np.ndarray:
    """(K, M, 3): pts (M, 3) rotated by each of angles (K,) about the axis (p, a)."""
    R = _rotation_matrices(a[None], np.asarray(angles, dtype=np.float64))[0]
    return (pts - p)[None] @ R.transpose(0, 2, 1) + p


@dataclass
class _Score:
    """Statistics of a candidate on all points (module docstring: acceptance)."""

    residual: float
    tail: float
    displacement: float
    angle_residuals: dict[float, float] = field(default_factory=dict)

    def accepted(self, cloud: _Cloud, cfg: DetectorConfig) -> bool:
        return (
            self.residual <= cfg.max_relative_residual * cloud.diameter
            and self.residual <= cfg.max_spacing_ratio * cloud.spacing
            and self.tail <= cfg.max_tail_spacing_ratio * cloud.spacing
            and self.residual <= cfg.max_displacement_ratio * self.displacement
        )

    def details(self, cloud: _Cloud) -> dict[str, Any]:
        out: dict[str, Any] = {
            "spacing_ratio": self.residual / cloud.spacing,
            "tail_spacing_ratio": self.tail / cloud.spacing,
            "displacement_ratio": self.residual / max(self.displacement, 1e-12),
        }
        if self.angle_residuals:
            out["angle_residuals"] = dict(self.angle_residuals)
        return out


def _score(cloud: _Cloud, moved: np.ndarray) -> _Score:
    """moved: (K, N, 3) images of all points under K transformations."""
    d = cloud.nn(moved)
    disp = float(np.linalg.norm(moved - cloud.points, axis=-1).mean())
    return _Score(float(d.mean()), float(np.quantile(d, 0.99)), disp)


# ---------------------------------------------------------------------------- refinement


def _nelder_mead(f, dim: int, steps: list[float], maxfev: int) -> np.ndarray:
    simplex = np.zeros((dim + 1, dim))
    simplex[1:] = np.diag(steps)
    res = minimize(
        f,
        np.zeros(dim),
        method="Nelder-Mead",
        options={"initial_simplex": simplex, "xatol": 1e-5, "fatol": 1e-7, "maxfev": maxfev},
    )
    return res.x


def _truncated_cost(cloud: _Cloud) -> Callable[[np.ndarray], float]:
    """The mean nearest-neighbour distance of moved points, truncated at ``cloud.cap``."""
    return lambda moved: float(cloud.nn(moved, cap=cloud.cap).mean())


def _refine_plane(
    cloud: _Cloud,
    p0: np.ndarray,
    n0: np.ndarray,
    pts: np.ndarray,
    step_deg: float,
    fev: int,
    cost: Callable[[np.ndarray], float] | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Nelder-Mead over (tilt, tilt, offset) of a plane, scoring the cost of pts moved
    (default :func:`_truncated_cost`); returns (point, normal)."""
    cost = cost or _truncated_cost(cloud)
    plane = _PlaneMotion(p0, n0, cloud.diameter)
    step = math.radians(step_deg)
    return plane.shape(_nelder_mead(lambda x: cost(plane.move(x, pts)), 3,
                                    [step, step, step / 4], fev))  # fmt: skip


def _refine_axis(
    cloud: _Cloud,
    p0: np.ndarray,
    a0: np.ndarray,
    angles: np.ndarray,
    pts: np.ndarray,
    step_deg: float,
    fev: int,
    cost: Callable[[np.ndarray], float] | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Nelder-Mead over (tilt, tilt, shift, shift) of an axis, scoring the cost of pts rotated
    by angles (default :func:`_truncated_cost`)."""
    cost = cost or _truncated_cost(cloud)
    axis = _AxisMotion(p0, a0, angles, cloud.diameter)
    step = math.radians(step_deg)
    steps = [step, step, step / 4, step / 4]
    return axis.shape(_nelder_mead(lambda x: cost(axis.move(x, pts)), 4, steps, fev))


def _point_to_plane(
    cloud: _Cloud, motion: _PlaneMotion | _AxisMotion, radii: np.ndarray, pts: np.ndarray
) -> np.ndarray:
    """Parameters x of ``motion`` from 0 that move the points pts (M, 3) onto the cloud's
    surface, as point-to-plane ICP does: for each inlier radius in turn (metres, shrinking),
    each moved point is paired with its nearest cloud point if within the radius,
    and one damped Gauss-Newton step (the motion's exact Jacobian along the normals,
    ``motion.along``; damping 1e-3 x the mean
    diagonal of J^T J) minimises the pairs' distances along the cloud's normals, (m - q) . n_q,
    with the pairs fixed. Points farther than the radius (out of sight on a partial view) do not
    count. Stops early when fewer than 2 x dim pairs are left. One step a pairing rather than
    ``scipy.optimize.least_squares`` to convergence: with the pairs fixed the problem is
    nearly linear, and least_squares' own overhead (~5 ms a call, measured) is ten times the
    step."""
    dim = motion.dim
    x = np.zeros(dim)
    normals = cloud.normals
    eye = np.eye(dim)
    for radius in radii:
        moved = motion.move(x, pts).reshape(-1, 3)
        d, idx = cloud.tree.query(moved, distance_upper_bound=radius)
        pair = np.flatnonzero(np.isfinite(d))
        if len(pair) < 2 * dim:
            break
        q, n = cloud.points[idx[pair]], normals[idx[pair]]
        r = np.einsum("ij,ij->i", moved[pair] - q, n)
        J = motion.along(x, pts, pair, n)
        A = J.T @ J
        A += _DAMPING * max(float(np.trace(A)) / dim, 1e-12) * eye
        x = x - np.linalg.solve(A, J.T @ r)
    return x


class _PlaneMotion:
    """A plane of parameters x = (tilt, tilt, offset / diameter) about (p0, n0): n = (n0 + x0 e1
    + x1 e2) / norm, p = p0 + x2 diameter n0; points reflected in it."""

    dim = 3

    def __init__(self, p0: np.ndarray, n0: np.ndarray, diameter: float):
        self.p0, self.n0, self.diameter = p0, n0, diameter
        self.e1, self.e2 = _basis(n0)

    def shape(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(point, unit normal)."""
        n = self.n0 + x[0] * self.e1 + x[1] * self.e2
        return self.p0 + x[2] * self.diameter * self.n0, n / np.linalg.norm(n)

    def move(self, x: np.ndarray, pts: np.ndarray) -> np.ndarray:
        """pts (M, 3) reflected: (M, 3)."""
        return reflect_points_np(pts, *self.shape(x))

    def along(self, x: np.ndarray, pts: np.ndarray, rows: np.ndarray, v: np.ndarray) -> np.ndarray:
        """(R, 3): v_r . d move_r / d x for the moved points of indices rows (R,) and vectors
        v (R, 3). With d = y - p, m = y - 2 (d . n) n: a tilt turns n by dn = (I - n n^T) e /
        |n0 + ...|, dm = -2 ((d . dn) n + (d . n) dn); the offset moves p by diameter n0,
        dm = 2 diameter (n0 . n) n."""
        raw = self.n0 + x[0] * self.e1 + x[1] * self.e2
        p, n = self.shape(x)
        d = pts[rows] - p
        dist, vn = d @ n, v @ n
        cols = [
            -2 * ((d @ dn) * vn + dist * (v @ dn))
            for dn in ((e - (e @ n) * n) / np.linalg.norm(raw) for e in (self.e1, self.e2))
        ]
        cols.append(2 * self.diameter * (self.n0 @ n) * vn)
        return np.stack(cols, axis=-1)


class _AxisMotion:
    """An axis of parameters x = (tilt, tilt, shift / diameter, shift / diameter) about
    (p0, a0): a = (a0 + x0 e1 + x1 e2) / norm, p = p0 + diameter (x2 e1 + x3 e2); points
    rotated about it by each of angles (K,) radians."""

    dim = 4

    def __init__(self, p0: np.ndarray, a0: np.ndarray, angles: np.ndarray, diameter: float):
        self.p0, self.a0, self.diameter = p0, a0, diameter
        self.angles = np.asarray(angles, dtype=np.float64)
        self.e1, self.e2 = _basis(a0)

    def shape(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(point, unit axis)."""
        a = self.a0 + x[0] * self.e1 + x[1] * self.e2
        return self.p0 + self.diameter * (x[2] * self.e1 + x[3] * self.e2), a / np.linalg.norm(a)

    def move(self, x: np.ndarray, pts: np.ndarray) -> np.ndarray:
        """pts (M, 3) rotated by each angle: (K, M, 3)."""
        return _rotate(pts, *self.shape(x), self.angles)

    def along(self, x: np.ndarray, pts: np.ndarray, rows: np.ndarray, v: np.ndarray) -> np.ndarray:
        """(R, 4): v_r . d move_r / d x for the moved points of flat indices rows (R,) into
        :meth:`move`'s (K, M, 3) (angle rows // M, point rows % M) and vectors v (R, 3). With
        d = y - p and R d = c d + s (a x d) + (1 - c) (a . d) a: a tilt turns a by da = (I -
        a a^T) e / |a0 + ...|, dm = s (da x d) + (1 - c) ((da . d) a + (a . d) da); a shift u
        of p gives dm = u - R u."""
        raw = self.a0 + x[0] * self.e1 + x[1] * self.e2
        p, a = self.shape(x)
        k, i = np.divmod(rows, len(pts))
        d = pts[i] - p
        c, s = np.cos(self.angles)[k], np.sin(self.angles)[k]
        along, va = d @ a, v @ a
        cols = []
        for e in (self.e1, self.e2):
            da = (e - (e @ a) * a) / np.linalg.norm(raw)
            cols.append(s * np.einsum("ij,ij->i", np.cross(da, d), v)
                        + (1 - c) * ((d @ da) * va + along * (v @ da)))  # fmt: skip
        R = _rotation_matrices(a[None], self.angles)[0]  # (K, 3, 3)
        for e in (self.e1, self.e2):
            u = self.diameter * e
            cols.append(v @ u - np.einsum("ij,ij->i", v, (R @ u)[k]))
        return np.stack(cols, axis=-1)


# ---------------------------------------------------------------------------- rotations


def _angle_table(cfg: DetectorConfig) -> tuple[np.ndarray, dict[int, list[int]], list[int]]:
    """All tested angles (degrees, each once), for each order the indices of its angles
    2 pi j / k (j = 1..k // 2) among them, and the indices of the continuous angles."""
    keys: dict[float, int] = {}
    angles: list[float] = []

    def index(deg: float) -> int:
        key = round(deg, 6)
        if key not in keys:
            keys[key] = len(angles)
            angles.append(key)
        return keys[key]

    by_order = {k: [index(360.0 * j / k) for j in range(1, k // 2 + 1)] for k in cfg.orders}
    continuous = [index(float(a)) for a in cfg.continuous_angles_deg]
    return np.array(angles), by_order, continuous


def _choose_order(r: np.ndarray, by_order: dict[int, list[int]], ratio: float) -> int:
    """0 if every angle fits (residual r within ratio of the best), else the largest order
    whose angles all fit, else -1."""
    fits = r <= ratio * r.min()
    if fits.all():
        return 0
    for k in sorted(by_order, reverse=True):
        if fits[by_order[k]].all():
            return k
    return -1


def _rotation_angles_rad(order: int, cfg: DetectorConfig) -> np.ndarray:
    if order == 0:
        return np.radians(np.asarray(cfg.continuous_angles_deg, dtype=np.float64))
    return 2.0 * math.pi * np.arange(1, order // 2 + 1) / order


@dataclass
class _AxisCandidate:
    point: np.ndarray
    axis: np.ndarray
    order: int  # tentative, from the subsample
    screen_residual: float


def _screen_axes(
    cloud: _Cloud, directions: np.ndarray, cfg: DetectorConfig
) -> list[_AxisCandidate]:
    """Grid minima of the axis score, refined on the subsample, with a tentative order."""
    cap = cloud.cap
    primes = [p for p in _PRIMES if any(k % p == 0 for k in cfg.orders)]
    angles = np.array([2.0 * math.pi / p for p in primes])
    R = _rotation_matrices(directions, angles)  # (D, P, 3, 3)
    starts = _axis_starts(cloud, directions)  # (S, D, 3)
    rel = cloud.screen[None, None] - starts[:, :, None, :]  # (S, D, M, 3)
    moved = np.einsum("dpij,sdmj->sdpmi", R, rel) + starts[:, :, None, None, :]
    scores = cloud.nn(moved, cap=cap).mean(-1)  # (S, D, P)
    flat = scores.transpose(1, 0, 2).reshape(len(directions), -1)  # (D, S * P)
    best, score = flat.argmin(axis=1), flat.min(axis=1)
    table, by_order, _ = _angle_table(cfg)
    out: list[_AxisCandidate] = []
    for i in _local_minima(directions, score)[: cfg.max_candidates]:
        if score[i] >= _GRID_MARGIN * cloud.threshold:
            break
        start, angle = divmod(int(best[i]), len(primes))
        p, a = _refine_axis(
            cloud, starts[start, i], directions[i], angles[[angle]], cloud.screen, 4.0, 60
        )
        r = cloud.nn(_rotate(cloud.screen, p, a, np.radians(table)), cap=cap).mean(-1)
        order = _choose_order(r, by_order, 1.2 * cfg.fit_ratio)  # looser: a subsample
        if order >= 0 and r.min() <= _SCREEN_MARGIN * cloud.threshold:
            out.append(_AxisCandidate(p, a, order, float(r.min())))
    return out


def _axis_score(
    cloud: _Cloud, p: np.ndarray, a: np.ndarray, cfg: DetectorConfig
) -> tuple[Rotation | None, _Score]:
    """The axis (p, a) in canonical form with its order on all points (None: no order fits)
    and its statistics, scored about the canonical direction (rotating by +angle about -a is
    rotating by -angle about a, which gives a slightly different residual)."""
    canon = Rotation(p, a).canonical()
    p, a = canon.point, canon.axis
    table, by_order, continuous = _angle_table(cfg)
    moved = _rotate(cloud.points, p, a, np.radians(table))  # (K, N, 3)
    d = cloud.nn(moved)
    r = d.mean(-1)
    order = _choose_order(r, by_order, cfg.fit_ratio)
    logger.debug("axis %s: order %d, residuals %s", np.round(a, 3), order, np.round(r, 5))
    use = continuous if order == 0 else by_order.get(order, [int(np.argmin(r))])
    disp = float(np.linalg.norm(moved[use] - cloud.points, axis=-1).mean())
    score = _Score(float(d[use].mean()), float(np.quantile(d[use], 0.99)), disp)
    score.angle_residuals = {float(t): float(x) for t, x in zip(table, r, strict=True)}
    return (Rotation(p, a, order) if order >= 0 else None), score


def _refinement_angles(order: int, cfg: DetectorConfig) -> np.ndarray:
    """Angles that place an axis of the order (a continuous one: two suffice)."""
    return np.radians([90.0, 180.0]) if order == 0 else _rotation_angles_rad(order, cfg)


def _finish_axis(
    cloud: _Cloud,
    cand: _AxisCandidate,
    cfg: DetectorConfig,
    found: list[DetectedSymmetry],
    drop: Callable[[Rotation], bool] | None = None,
) -> DetectedSymmetry | None:
    """Refine an axis on the larger subsample, choose its order on all points, accept it or
    not (not either if ``drop`` says so), and polish an accepted one."""
    angles = _refinement_angles(cand.order, cfg)
    p, a = _refine_axis(cloud, cand.point, cand.axis, angles, cloud.refine, 1.0, 80)
    sym, score = _axis_score(cloud, p, a, cfg)
    if (
        sym is None
        or not score.accepted(cloud, cfg)
        or _known(sym, found, _Tolerances.of(cfg, cloud))
    ):
        return None
    if drop is not None and drop(sym):
        return None
    angles = _refinement_angles(sym.order, cfg)
    p, a = _refine_axis(cloud, sym.point, sym.axis, angles, cloud.polish, _POLISH_DEG, _POLISH_FEV)
    sym2, score2 = _axis_score(cloud, p, a, cfg)
    if (
        sym2 is not None
        and sym2.order == sym.order
        and score2.residual < score.residual
        and score2.accepted(cloud, cfg)
    ):
        sym, score = sym2, score2
    rel = score.residual / cloud.diameter
    return DetectedSymmetry(sym, score.residual, rel, details=score.details(cloud))


# ---------------------------------------------------------------------------- reflections


def _screen_planes(
    cloud: _Cloud, directions: np.ndarray
) -> list[tuple[np.ndarray, np.ndarray, float]]:
    """Grid minima of the plane score: (point, normal, screen residual), best first."""
    starts = _plane_starts(cloud, directions)  # (S, D, 3)
    offsets = np.einsum("sdmj,dj->sdm", cloud.screen[None, None] - starts[:, :, None], directions)
    moved = cloud.screen[None, None] - 2.0 * offsets[..., None] * directions[None, :, None, :]
    scores = cloud.nn(moved, cap=cloud.cap).mean(-1)  # (S, D)
    best, score = scores.argmin(axis=0), scores.min(axis=0)
    return [
        (starts[best[i], i], directions[i], float(score[i]))
        for i in _local_minima(directions, score)
    ]


def _plane_starts(cloud: _Cloud, directions: np.ndarray) -> np.ndarray:
    """(2, D, 3) a point for each candidate plane normal: the centroid, and the middle of the
    cloud's extent along the normal (on the plane of an exact mirror symmetry whatever the
    sampling density; the centroid is only if the density is symmetric too)."""
    c = cloud.centroid
    proj = cloud.points @ directions.T  # (N, D)
    mid = 0.5 * (proj.max(axis=0) + proj.min(axis=0)) - directions @ c
    return np.stack([np.broadcast_to(c, directions.shape), c + mid[:, None] * directions])


def _axis_starts(cloud: _Cloud, directions: np.ndarray) -> np.ndarray:
    """(2, D, 3) a point for each candidate axis: the centroid, and the middle of the extent
    along two directions perpendicular to the axis."""
    c = cloud.centroid
    helper = np.eye(3)[np.argmin(np.abs(directions), axis=1)]
    e1 = np.cross(directions, helper)
    e1 /= np.linalg.norm(e1, axis=1, keepdims=True)
    e2 = np.cross(directions, e1)
    shift = np.zeros_like(directions)
    for e in (e1, e2):
        proj = cloud.points @ e.T  # (N, D)
        mid = 0.5 * (proj.max(axis=0) + proj.min(axis=0)) - (e @ c)
        shift += mid[:, None] * e
    return np.stack([np.broadcast_to(c, directions.shape), c + shift])


def _finish_plane(
    cloud: _Cloud,
    p0: np.ndarray,
    n0: np.ndarray,
    cfg: DetectorConfig,
    found: list[DetectedSymmetry],
) -> DetectedSymmetry | None:
    p, n = _refine_plane(cloud, p0, n0, cloud.screen, 4.0, 60)
    if cloud.nn(reflect_points_np(cloud.screen, p, n)).mean() > _SCREEN_MARGIN * cloud.threshold:
        return None
    p, n = _refine_plane(cloud, p, n, cloud.refine, 1.0, 60)
    score = _score(cloud, reflect_points_np(cloud.points, p, n)[None])
    logger.debug("plane %s: residual %.5f", np.round(n, 3), score.residual)
    if not score.accepted(cloud, cfg) or _known(
        Reflection(p, n), found, _Tolerances.of(cfg, cloud)
    ):
        return None
    p2, n2 = _refine_plane(cloud, p, n, cloud.polish, _POLISH_DEG, _POLISH_FEV)
    score2 = _score(cloud, reflect_points_np(cloud.points, p2, n2)[None])
    if score2.residual < score.residual and score2.accepted(cloud, cfg):
        p, n, score = p2, n2, score2
    sym = Reflection(p, n).canonical()
    rel = score.residual / cloud.diameter
    return DetectedSymmetry(sym, score.residual, rel, details=score.details(cloud))


# ---------------------------------------------------------------------------- implied, dedup


@dataclass(frozen=True)
class _Tolerances:
    """Tolerances for "same", "contains" and "perpendicular". Positions are compared at the
    points nearest the cloud's centroid: the canonical points (feet of the origin) of a cloud
    in the camera frame lie far away, where a small angle makes a large offset."""

    deg: float
    sin: float
    offset: float  # metres
    centre: np.ndarray

    @classmethod
    def of(cls, cfg: DetectorConfig, cloud: _Cloud) -> _Tolerances:
        deg = cfg.dedup_angle_deg
        return cls(
            deg, math.sin(math.radians(deg)), cfg.dedup_offset * cloud.diameter, cloud.centroid
        )

    def on_line(self, p: np.ndarray, a: np.ndarray) -> np.ndarray:
        """The point of the line (p, a) nearest the centre."""
        return p + float((self.centre - p) @ a) * a

    def on_plane(self, plane: Reflection) -> np.ndarray:
        """The point of the plane nearest the centre."""
        return self.centre - float((self.centre - plane.point) @ plane.normal) * plane.normal


def _contains(plane: Reflection, p: np.ndarray, a: np.ndarray, tol: _Tolerances) -> bool:
    """Whether the plane contains the line (p, a)."""
    q = tol.on_line(p, a)
    return (
        abs(float(plane.normal @ a)) < tol.sin
        and abs(float((q - plane.point) @ plane.normal)) < tol.offset
    )


def _meet(p: np.ndarray, a: np.ndarray, q: np.ndarray, b: np.ndarray, tol: _Tolerances) -> bool:
    """Whether the lines (p, a) and (q, b) pass within the offset tolerance of each other
    near the centre."""
    return _line_distance(p, a, tol.on_line(q, b)) < tol.offset


def _order2_implied(
    p: np.ndarray,
    a: np.ndarray,
    planes: list[Reflection],
    continuous: list[Rotation],
    tol: _Tolerances,
) -> bool:
    """Whether two perpendicular symmetry planes (found, or through a continuous axis) meet
    in the line (p, a)."""
    through = [q for q in planes if _contains(q, p, a, tol)]
    for c in continuous:  # the plane through the continuous axis and the line, if they meet
        m = np.cross(c.axis, a)
        if np.linalg.norm(m) > tol.sin and _meet(c.point, c.axis, p, a, tol):
            through.append(Reflection(tol.on_line(c.point, c.axis), m))
    return any(
        abs(float(q1.normal @ q2.normal)) < tol.sin
        for i, q1 in enumerate(through)
        for q2 in through[i + 1 :]
    )


def _same_symmetry(sa: Reflection | Rotation, sb: Reflection | Rotation, tol: _Tolerances) -> bool:
    """Whether two symmetries are one."""
    if isinstance(sa, Reflection) and isinstance(sb, Reflection):
        return (
            _line_angle_deg(sa.normal, sb.normal) < tol.deg
            and abs(float((tol.on_plane(sb) - sa.point) @ sa.normal)) < tol.offset
        )
    if isinstance(sa, Rotation) and isinstance(sb, Rotation):
        return _line_angle_deg(sa.axis, sb.axis) < tol.deg and _meet(
            sa.point, sa.axis, sb.point, sb.axis, tol
        )
    return False


def _known(sym: Reflection | Rotation, found: list[DetectedSymmetry], tol: _Tolerances) -> bool:
    """Whether sym is one of the found symmetries."""
    return any(_same_symmetry(o.symmetry, sym, tol) for o in found)


def _flag(s: DetectedSymmetry, implied: bool) -> DetectedSymmetry:
    return DetectedSymmetry(s.symmetry, s.residual, s.relative_residual, implied, s.details)


# ---------------------------------------------------------------------------- entry points


def _as_points(points: Any) -> np.ndarray:
    if hasattr(points, "detach"):
        points = points.detach().cpu().numpy()
    p = np.asarray(points, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 3:
        raise ValueError(f"points must have shape (N, 3), got {p.shape}")
    if len(p) < 10:
        raise ValueError(f"points must hold at least 10 points, got {len(p)}")
    if not np.isfinite(p).all():
        raise ValueError("points must be finite")
    return p


def _cloud(points: np.ndarray, cfg: DetectorConfig) -> _Cloud:
    rng = np.random.default_rng(cfg.seed)

    def subsample(p: np.ndarray, m: int) -> np.ndarray:
        return p if len(p) <= m else p[np.sort(rng.choice(len(p), m, replace=False))]

    pts = subsample(points, cfg.max_points)
    surface = _surface(pts)
    return _Cloud(
        pts,
        surface.tree,
        pts.mean(axis=0),
        surface.diameter,
        subsample(pts, cfg.sample_size),
        subsample(pts, cfg.refine_sample_size),
        subsample(pts, _POLISH_POINTS),
        cfg.workers,
        surface=surface,
    )


def detect_symmetries(points: Any, config: DetectorConfig | None = None) -> list[DetectedSymmetry]:
    """Reflection planes and rotation axes of a point cloud, best (lowest residual) first.

    Args:
        points: (N, 3) metres, numpy array or tensor; a complete model or a partial view.
        config: thresholds and search sizes; default ``DetectorConfig()``.

    Returns:
        The accepted symmetries in canonical form, sorted by residual (module docstring: what
        residual means, which symmetries are accepted, which implied ones are left out).

    Raises:
        ValueError: points not (N, 3), fewer than 10, not finite, or all at one place.
    """
    cfg = config or DetectorConfig()
    cloud = _cloud(_as_points(points), cfg)
    cloud.threshold = min(
        cfg.max_relative_residual * cloud.diameter, cfg.max_spacing_ratio * cloud.spacing
    )
    cloud.cap = 3.0 * cloud.threshold  # truncates distances while searching
    _, vecs = np.linalg.eigh(np.cov((cloud.points - cloud.centroid).T))
    directions = np.concatenate([vecs.T, _fibonacci_hemisphere(cfg.num_directions)])
    tol = _Tolerances.of(cfg, cloud)
    found: list[DetectedSymmetry] = []

    def near_found_axis(a: np.ndarray) -> bool:
        return any(
            isinstance(o.symmetry, Rotation)
            and _line_angle_deg(o.symmetry.axis, a) < cfg.dedup_angle_deg
            for o in found
        )

    # 1. continuous axes (they decide which planes are implied)
    axes = sorted(_screen_axes(cloud, directions, cfg), key=lambda c: c.screen_residual)
    for cand in [c for c in axes if c.order == 0]:
        if near_found_axis(cand.axis):
            continue
        s = _finish_axis(cloud, cand, cfg, found)
        if s is not None and not _known(s.symmetry, found, tol):
            found.append(s)
    continuous = [
        s.symmetry for s in found if isinstance(s.symmetry, Rotation) and s.symmetry.order == 0
    ]

    # 2. reflection planes; those through a continuous axis are implied
    refined = 0
    for p0, n0, score in _screen_planes(cloud, directions):
        if score >= _GRID_MARGIN * cloud.threshold or refined >= cfg.max_candidates:
            break
        through_axis = any(abs(float(n0 @ c.axis)) < 2.0 * tol.sin for c in continuous)
        seen = any(
            isinstance(o.symmetry, Reflection)
            and _line_angle_deg(o.symmetry.normal, n0) < cfg.dedup_angle_deg
            for o in found
        )
        if seen or (through_axis and not cfg.report_implied):
            continue
        refined += 1
        s = _finish_plane(cloud, p0, n0, cfg, found)
        if s is not None and not _known(s.symmetry, found, tol):
            found.append(s)
    planes = [s.symmetry for s in found if isinstance(s.symmetry, Reflection)]

    # 3. discrete axes; order-2 ones on two perpendicular planes are implied (a discrete axis
    # perpendicular to a continuous one can only be such: skipped before refinement)
    def drop(sym: Rotation) -> bool:
        implied = sym.order == 2 and _order2_implied(sym.point, sym.axis, planes, continuous, tol)
        return implied and not cfg.report_implied

    for cand in [c for c in axes if c.order != 0]:
        if near_found_axis(cand.axis):
            continue
        if not cfg.report_implied and any(
            abs(float(cand.axis @ c.axis)) < tol.sin
            and _meet(c.point, c.axis, cand.point, cand.axis, tol)
            for c in continuous
        ):
            continue
        s = _finish_axis(cloud, cand, cfg, found, drop)
        if s is not None and not _known(s.symmetry, found, tol):
            found.append(s)

    continuous = [
        s.symmetry for s in found if isinstance(s.symmetry, Rotation) and s.symmetry.order == 0
    ]
    out = []
    for s in found:
        sym = s.symmetry
        if isinstance(sym, Reflection):
            implied = any(_contains(sym, c.point, c.axis, tol) for c in continuous)
        else:
            implied = sym.order == 2 and _order2_implied(
                sym.point, sym.axis, planes, continuous, tol
            )
        if implied and not cfg.report_implied:
            continue
        out.append(_flag(s, implied))
    out.sort(key=lambda s: s.residual)
    logger.info(
        "%d symmetries (%d points, diameter %.4f m, spacing %.5f m)",
        len(out),
        len(cloud.points),
        cloud.diameter,
        cloud.spacing,
    )
    return out


def to_registry_entry(detections: list[DetectedSymmetry]) -> dict:
    """One object's entry in the registry's table format (``ycbv_symmetries.json``):
    ``{"reflections": [{"point", "normal", "residual_mm"}], "rotations": [{"point", "axis",
    "order", "residual_mm"}]}``, metres, each list sorted by residual. Implied detections are
    left out (the registry lists none).
    """
    reflections: list[dict] = []
    rotations: list[dict] = []
    for d in sorted(detections, key=lambda d: d.residual):
        if d.implied:
            continue
        s = d.symmetry
        residual_mm = round(1000.0 * d.residual, 3)
        if isinstance(s, Reflection):
            reflections.append(
                {
                    "point": _rounded(s.point),
                    "normal": _rounded(s.normal),
                    "residual_mm": residual_mm,
                }
            )
        else:
            rotations.append(
                {
                    "point": _rounded(s.point),
                    "axis": _rounded(s.axis),
                    "order": int(s.order),
                    "residual_mm": residual_mm,
                }
            )
    return {"reflections": reflections, "rotations": rotations}


def _rounded(v: np.ndarray) -> list[float]:
    return [round(float(x), 9) + 0.0 for x in v]


# ---------------------------------------------------------------------------- proposals


def _weighed(cost: Callable[[np.ndarray], float], moved: np.ndarray, confidence: float | None,
             weigh: bool, cap: float):  # fmt: skip
    """confidence x (1 - refinement cost of the moved points / cap) when ``weigh``."""
    if not weigh or confidence is None:
        return confidence
    return confidence * max(0.0, 1.0 - cost(moved) / cap)


def _refinement_cost(
    cloud: _Cloud,
    cap: float,
    occluded: float,
    free_space: Callable[[np.ndarray], np.ndarray] | None,
) -> Callable[[np.ndarray], float]:
    """The mean cost of moved points (..., 3): each point's nearest-neighbour distance
    truncated at ``occluded`` x cap, or cap when ``free_space`` says it lies in seen-empty
    space."""
    low = occluded * cap

    def cost(moved: np.ndarray) -> float:
        flat = moved.reshape(-1, 3)
        d = cloud.nn(flat, cap=low)
        if free_space is not None:
            d = np.where(free_space(flat), cap, d)
        return float(d.mean())

    return cost


REFINE_METHODS = ("point-to-plane", "nelder-mead")
"""How :func:`refine_symmetries` moves a proposal (its docstring)."""


def refine_symmetries(
    points: Any,
    symmetries: Sequence[Reflection | Rotation],
    cap: float = 0.01,
    step_deg: float = 2.0,
    evaluations: int = 80,
    seed: int = 0,
    continuous_angles_deg: tuple[float, ...] = (10.0, 20.0, 30.0),
    weigh_confidence: bool = False,
    sample: int = 600,
    free_space: Callable[[np.ndarray], np.ndarray] | None = None,
    occluded: float = 1.0,
    method: str = "point-to-plane",
    iterations: int = 4,
) -> list[Reflection | Rotation]:
    """Proposed symmetries (e.g. SymmetryNet's), each moved toward the nearest local minimum
    of the cost of the observed points (N, 3) (camera frame, metres) it moves, over tilt and
    offset from the proposal, on a seeded subsample of ``sample`` points.

    The cost of a moved point is its distance to the nearest observed point truncated at
    ``occluded`` x ``cap`` metres, or ``cap`` when ``free_space`` (a function of (M, 3) points
    returning (M,) booleans, e.g. :class:`symmetrynet.verify.FreeSpace`) says it lies in
    seen-empty space. On a partial view most points of a true symmetry land on the unseen side,
    where they say nothing; the truncation makes every such point weigh the same whatever the
    candidate, and the free-space cost makes a candidate that carries points where the camera
    sees through dearer than one that carries them out of sight. With ``free_space`` None and
    ``occluded`` 1 the cost is the truncated nearest-neighbour residual. Measured on 432
    held-out rendered objects (the shipped network's proposals, Nelder-Mead, verification on):
    reflection best F1 0.62 with that residual at cap 1 cm, 0.65 at 5 mm, 0.68 with the
    free-space cost (cap 1 cm, occluded 0.2 to 0.3).

    ``method``:
    - ``"point-to-plane"`` (default): ``iterations`` rounds of point-to-plane least squares
      (the moved points paired with their nearest observed points within a radius shrinking
      from 2 x cap to 0.4 x cap, distances along the observed surface's normals, as
      point-to-plane ICP; one Gauss-Newton step a round), after which the result is kept only
      if it lowers the cost above (with the free space) on the subsample; else the proposal
      stays.
    - ``"nelder-mead"``: Nelder-Mead on that cost, simplex steps ``step_deg`` degrees,
      ``evaluations`` cost evaluations a symmetry.
    Measured with the shipped network in the predictor (verification on, best F1 reflection /
    rotation, ``scripts/symnet_variants.py``): on the 133 objects of the 31 real development
    frames point-to-plane 0.487 / 0.065, Nelder-Mead 0.485 / 0.000; on 186 held-out rendered
    objects (the first 40 test frames of the realistic renders) 0.415 / 0.704 against
    0.429 / 0.602; the post-processing takes about an eighth of Nelder-Mead's time. On 93 GT
    planes of rendered views (no sensor noise) nudged by 5 degrees and 3 mm, point-to-plane
    brings 66 back (dense error < 0.25), Nelder-Mead with the free-space cost 76: on a partial
    view the surface-distance fit alone can prefer a plane that maps more of the visible
    surface onto itself, which only the free-space cost tells apart.

    A rotation is scored at 2 pi j / k (j = 1..k // 2) for order k, at
    ``continuous_angles_deg`` when continuous (small turns). Orders and the order of the list
    are kept; so are the confidences, unless ``weigh_confidence``: then each is multiplied by
    1 - c / cap, c the refined cost on all points (how well the observed points support it).
    """
    if not cap > 0:
        raise ValueError(f"cap must be > 0 metres, got {cap}")
    if not 0 < occluded <= 1:
        raise ValueError(f"occluded must be in (0, 1], got {occluded}")
    if method not in REFINE_METHODS:
        raise ValueError(f"method must be one of {REFINE_METHODS}, got {method!r}")
    if iterations < 1:
        raise ValueError(f"iterations must be >= 1, got {iterations}")
    if not symmetries:
        return []
    cfg = DetectorConfig(seed=seed, refine_sample_size=sample)
    cloud = _cloud(_as_points(points), cfg)
    cost = _refinement_cost(cloud, cap, occluded, free_space)
    radii = np.geomspace(2 * cap, 0.4 * cap, iterations)

    def point_to_plane(motion: _PlaneMotion | _AxisMotion) -> tuple[np.ndarray, np.ndarray]:
        x = _point_to_plane(cloud, motion, radii, cloud.refine)
        zero = np.zeros(motion.dim)
        moved, start = motion.move(x, cloud.refine), motion.move(zero, cloud.refine)
        return motion.shape(x if cost(moved) <= cost(start) else zero)

    out: list[Reflection | Rotation] = []
    for sym in symmetries:
        if isinstance(sym, Reflection):
            if method == "point-to-plane":
                p, n = point_to_plane(_PlaneMotion(sym.point, sym.normal, cloud.diameter))
            else:
                p, n = _refine_plane(cloud, sym.point, sym.normal, cloud.refine, step_deg,
                                     evaluations, cost)  # fmt: skip
            moved = reflect_points_np(cloud.points, p, n)
            out.append(Reflection(p, n, _weighed(cost, moved, sym.confidence,
                                                 weigh_confidence, cap)))  # fmt: skip
        elif isinstance(sym, Rotation):
            if sym.order:
                angles = 2 * np.pi * np.arange(1, sym.order // 2 + 1) / sym.order
            else:
                angles = np.radians(continuous_angles_deg)
            if method == "point-to-plane":
                p, a = point_to_plane(_AxisMotion(sym.point, sym.axis, angles, cloud.diameter))
            else:
                p, a = _refine_axis(cloud, sym.point, sym.axis, angles, cloud.refine, step_deg,
                                    evaluations, cost)  # fmt: skip
            moved = _rotate(cloud.points, p, a, angles)
            conf = _weighed(cost, moved, sym.confidence, weigh_confidence, cap)
            out.append(Rotation(p, a, sym.order, conf))
        else:
            raise TypeError(f"symmetry must be a Reflection or a Rotation, got {type(sym)}")
    return out


def turn_support(
    points: Any,
    rotation: Rotation,
    tolerance: float = 0.0025,
    angles_deg: tuple[float, ...] = (10.0, 20.0, 30.0),
) -> float:
    """Fraction in [0, 1] of the points (N, 3), metres, turned about the rotation's axis by
    each of ``angles_deg`` that land within ``tolerance`` metres of a point: how much of the
    observed surface a continuous axis carries onto itself at small turns."""
    pts = _as_points(points)
    return _turn_support(pts, cKDTree(pts), rotation, tolerance, angles_deg)


def _turn_support(
    pts: np.ndarray,
    tree: cKDTree,
    rotation: Rotation,
    tolerance: float,
    angles_deg: tuple[float, ...] = (10.0, 20.0, 30.0),
) -> float:
    """:func:`turn_support` against the k-d tree of pts."""
    moved = _rotate(pts, rotation.point, rotation.axis, np.radians(angles_deg)).reshape(-1, 3)
    d, _ = tree.query(moved, distance_upper_bound=tolerance)
    return float((d < tolerance).mean())


def axes_from_planes(
    points: Any,
    symmetries: Sequence[Reflection | Rotation],
    centre: Any,
    support: float = 0.45,
    weight: float = 0.25,
    screen: float = 0.2,
    tolerance: float = 0.0025,
    same_deg: float = 15.0,
    sample: int = 150,
    **refine: Any,
) -> list[Rotation]:
    """Continuous axes that the planes among ``symmetries`` point at: each plane's normal,
    through ``centre`` (3,), is taken for an axis of revolution of the observed points (N, 3)
    unless a continuous rotation of ``symmetries`` lies within ``same_deg`` of it.

    A network that has not seen an object of revolution without a mid-plane (a bowl) still
    finds a plane across its axis, like a can's mid-plane, but no axis. A hypothesis is kept
    when :func:`turn_support` (at ``tolerance``) is above ``screen`` as proposed and above
    ``support`` once refined (:func:`refine_symmetries` on ``sample`` points, with the keyword
    arguments ``refine``), the support counted on a seeded subsample of ``sample`` points; its
    confidence is ``weight`` x the plane's x that support (below the network's own axes).
    Measured on 112 views of the bowl held out of training: rotation best F1 0.0 -> 0.80; on 432
    views of the training objects (``data_val``) rotation AP 0.86 -> 0.95, best F1 0.89 either
    way (weight 0.5: 0.86, 1: 0.84; the false axes are mostly mugs whose handle is out of
    sight). Refining on 300 points rather than 600 costs nothing measurable there and saves
    about a third of the time. The predictor passes its refined planes and one point-to-plane
    round on 150 points (support counted on those 150): on the real development frames the
    same best F1 as four rounds on 300 from the unrefined planes with support on all points
    (reflection 0.487, rotation 0.065), on 186 held-out rendered objects rotation 0.704
    against 0.725, in about 0.8x the predictor's time (``scripts/symnet_variants.py``).
    """
    pts = _as_points(points)
    centre = np.asarray(centre, dtype=np.float64)
    cos_same = math.cos(math.radians(same_deg))
    axes = [s.axis for s in symmetries if isinstance(s, Rotation) and s.order == 0]
    proposals = [
        Rotation(centre, s.normal, 0, s.confidence)
        for s in symmetries
        if isinstance(s, Reflection) and all(abs(float(s.normal @ a)) <= cos_same for a in axes)
    ]
    tree = cKDTree(pts)
    probe = pts  # the points whose turns are counted: a seeded subsample of ``sample``
    if len(pts) > sample:
        probe = pts[np.sort(np.random.default_rng(0).choice(len(pts), sample, replace=False))]
    proposals = [r for r in proposals if _turn_support(probe, tree, r, tolerance) > screen]
    out = []
    # refining keeps each symmetry's kind: the proposals are rotations, so are the results
    refined = cast(list[Rotation], refine_symmetries(pts, proposals, sample=sample, **refine))
    for r in refined:
        share = _turn_support(probe, tree, r, tolerance)
        if share > support:
            out.append(Rotation(r.point, r.axis, 0, weight * (r.confidence or 0.0) * share))
    return out
