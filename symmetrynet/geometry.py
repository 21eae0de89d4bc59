"""Symmetry geometry: typed reflections and rotation symmetries, applying them to points, and
SymmetryNet's dense symmetry error and assignment benefit.

Conventions:
- Units: metres.
- Rotations are 3x3 matrices acting on column vectors; quaternions, where used, are (w, x, y, z)
  as in ``pytorch_kinematics.transforms``.
- Pose: object-to-camera, x_cam = R x_model + t. ``transformed(R, t)`` carries a symmetry from
  the frame of x to the frame of R x + t (annotations: model frame -> camera frame by the GT pose).
- Reflection: the plane through ``point`` p with unit ``normal`` n, T(x) = x - 2 ((x - p) . n) n.
  n and -n give the same plane.
- Rotation symmetry: the axis through ``point`` p with unit direction ``axis`` a, rotated by the
  right-hand rule; ``order`` 0 = continuous, k >= 2 = discrete (angle 2 pi / k). Rotating by
  gamma about -a is rotating by -gamma about a, so comparing two axes needs their signs aligned.
- Canonical form: a direction is flipped so that its component of largest absolute value is
  positive; a plane's point becomes the foot of the origin on the plane, (p . n) n; an axis's
  point becomes the foot of the origin on the axis, p - (p . a) a.

The torch functions take batched tensors (leading dimensions broadcast), keep the dtype and
device of their inputs and are differentiable; directions passed to them need not be unit (they
are normalised). The numpy dataclass methods call the same torch functions in float64.
Dense error and benefit follow the paper (Eq. metric_ref / metric_rot, benefit_ref / benefit_rot)
with the comparison angles Gamma = {k pi / 8, k = 1..16}: the error is normalised by rho, the
largest distance of the points to the GT plane / axis. The ``released_*`` errors follow
SymmetryNet's released evaluation scripts instead: normalised by the largest displacement of a
point under the GT symmetry, max_i ||T_gt(P_i) - P_i|| (2 rho for a reflection), and rotations
compared at the single angle pi (``RELEASED_ROTATION_ANGLES``).
"""

from __future__ import annotations

import logging
import math
import operator
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

logger = logging.getLogger(__name__)

BENEFIT_EPSILON: float = 0.01
"""epsilon of Eq. benefit_ref / benefit_rot (paper: 0.01), metres."""

COMPARISON_ANGLES: tuple[float, ...] = tuple(k * math.pi / 8 for k in range(1, 17))
"""Gamma of Eq. metric_rot / benefit_rot: k pi / 8 for k = 1..16 (radians)."""

RELEASED_ROTATION_ANGLES: tuple[float, ...] = (math.pi,)
"""Angles of :func:`released_rotation_error`: the released scripts rotate by 180 deg only."""


# ---------------------------------------------------------------------------- argument checks


def _check(min_ndim: int, **tensors: Any) -> None:
    """Each named tensor must be (..., 3) (min_ndim 1) or (..., N, 3) (min_ndim 2)."""
    for name, x in tensors.items():
        if not isinstance(x, torch.Tensor):
            raise TypeError(f"{name} must be a torch.Tensor, got {type(x).__name__}")
        if x.ndim < min_ndim or x.shape[-1] != 3:
            shape = "(..., N, 3)" if min_ndim == 2 else "(..., 3)"
            raise ValueError(f"{name} must have shape {shape}, got {tuple(x.shape)}")


def _unit(v: torch.Tensor) -> torch.Tensor:
    return v / torch.linalg.vector_norm(v, dim=-1, keepdim=True)


def _dot(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    return (a * b).sum(-1)


# ---------------------------------------------------------------------------- torch, batched


def reflect_points(
    points: torch.Tensor, plane_point: torch.Tensor, normal: torch.Tensor
) -> torch.Tensor:
    """Reflect points (..., N, 3) about planes through plane_point (..., 3) with normal (..., 3).

    Returns (..., N, 3), same units as the inputs.
    """
    _check(2, points=points)
    _check(1, plane_point=plane_point, normal=normal)
    n = _unit(normal)[..., None, :]
    offset = _dot(points - plane_point[..., None, :], n)[..., None]
    return points - 2.0 * offset * n


def reflect_points_np(
    points: np.ndarray, plane_point: np.ndarray, normal: np.ndarray
) -> np.ndarray:
    """Reflect points (..., N, 3), metres, about one plane through plane_point (3,), metres,
    with unit normal (3,): T(x) = x - 2 ((x - p) . n) n. Returns (..., N, 3), metres.

    The numpy counterpart of :func:`reflect_points` for hot loops: nothing is checked and the
    normal is used as given (not normalised), so pass a unit vector.
    """
    return points - 2.0 * ((points - plane_point) @ normal)[..., None] * normal


def rotate_points(
    points: torch.Tensor,
    axis_point: torch.Tensor,
    axis: torch.Tensor,
    angle: torch.Tensor | float,
) -> torch.Tensor:
    """Rotate points (..., N, 3) by ``angle`` (..., ) or scalar, radians, about the axes through
    axis_point (..., 3) with direction axis (..., 3) (right-hand rule). Returns (..., N, 3).
    """
    # Imported here: pytorch_kinematics' package __init__ pulls in URDF/MJCF parsers and
    # matplotlib. Its axis_angle_to_matrix is deprecated (warns on every call) and not exported
    # from .transforms; axis_and_angle_to_matrix_33 is the replacement it names (unit axis).
    from pytorch_kinematics.transforms import axis_and_angle_to_matrix_33

    _check(2, points=points)
    _check(1, axis_point=axis_point, axis=axis)
    angle = torch.as_tensor(angle, dtype=points.dtype, device=points.device)
    a = _unit(axis)
    batch = torch.broadcast_shapes(a.shape[:-1], angle.shape)
    rotation = axis_and_angle_to_matrix_33(a.expand(*batch, 3), angle.expand(batch))  # (..., 3, 3)
    p = axis_point[..., None, :]
    return (points - p) @ rotation.transpose(-1, -2) + p


def canonicalize_direction(v: torch.Tensor, reference: torch.Tensor | None = None) -> torch.Tensor:
    """Sign-canonicalise directions v (..., 3): with ``reference`` (..., 3), flip v where
    v . reference < 0; without, flip v so that its component of largest magnitude is positive
    (ties: the first such component). Returns (..., 3); the length is kept.
    """
    _check(1, v=v)
    if reference is not None:
        _check(1, reference=reference)
        flip = _dot(v, reference) < 0
    else:
        largest = v.gather(-1, v.abs().argmax(dim=-1, keepdim=True))[..., 0]
        flip = largest < 0
    return torch.where(flip[..., None], -v, v)


def _plane_distance(points: torch.Tensor, p: torch.Tensor, n: torch.Tensor) -> torch.Tensor:
    """Max distance (...,) of points (..., N, 3) to the planes (p, n) (..., 3)."""
    return _dot(points - p[..., None, :], _unit(n)[..., None, :]).abs().amax(-1)


def _axis_distance(points: torch.Tensor, p: torch.Tensor, a: torch.Tensor) -> torch.Tensor:
    """Max distance (...,) of points (..., N, 3) to the axes (p, a) (..., 3)."""
    v = points - p[..., None, :]
    u = _unit(a)[..., None, :]
    return torch.linalg.vector_norm(v - _dot(v, u)[..., None] * u, dim=-1).amax(-1)


def _gamma(like: torch.Tensor) -> torch.Tensor:
    return torch.tensor(COMPARISON_ANGLES, dtype=like.dtype, device=like.device)


def reflection_error(
    points: torch.Tensor,
    p_pred: torch.Tensor,
    n_pred: torch.Tensor,
    p_gt: torch.Tensor,
    n_gt: torch.Tensor,
) -> torch.Tensor:
    """Dense reflection error (Eq. metric_ref), unitless (...,).

    E = mean_i ||T_pred(P_i) - T_gt(P_i)|| / rho with points P (..., N, 3), planes (..., 3) and
    rho the max distance of the points to the GT plane (points all on it give inf / nan).
    """
    _check(2, points=points)
    _check(1, p_pred=p_pred, n_pred=n_pred, p_gt=p_gt, n_gt=n_gt)
    diff = reflect_points(points, p_pred, n_pred) - reflect_points(points, p_gt, n_gt)
    return torch.linalg.vector_norm(diff, dim=-1).mean(-1) / _plane_distance(points, p_gt, n_gt)


def rotation_error(
    points: torch.Tensor,
    p_pred: torch.Tensor,
    a_pred: torch.Tensor,
    p_gt: torch.Tensor,
    a_gt: torch.Tensor,
) -> torch.Tensor:
    """Dense rotation-symmetry error (Eq. metric_rot), unitless (...,).

    E = mean over gamma in Gamma and over i of ||T_pred^gamma(P_i) - T_gt^gamma(P_i)|| / rho,
    points P (..., N, 3), axes (..., 3), rho the max distance of the points to the GT axis. The
    predicted axis is first flipped to a_pred . a_gt >= 0 (rotating by gamma about -a is rotating
    by -gamma about a), so the error does not depend on the sign of either axis. The order is
    not used, as in the paper.
    """
    _check(2, points=points)
    _check(1, p_pred=p_pred, a_pred=a_pred, p_gt=p_gt, a_gt=a_gt)
    a_pred = canonicalize_direction(a_pred, reference=a_gt)
    gamma, pts = _gamma(points), points[..., None, :, :]  # (G,), (..., 1, N, 3)
    pred = rotate_points(pts, p_pred[..., None, :], a_pred[..., None, :], gamma)
    gt = rotate_points(pts, p_gt[..., None, :], a_gt[..., None, :], gamma)  # (..., G, N, 3)
    mean = torch.linalg.vector_norm(pred - gt, dim=-1).mean((-1, -2))
    return mean / _axis_distance(points, p_gt, a_gt)


def released_reflection_error(
    points: torch.Tensor,
    p_pred: torch.Tensor,
    n_pred: torch.Tensor,
    p_gt: torch.Tensor,
    n_gt: torch.Tensor,
) -> torch.Tensor:
    """Dense reflection error as SymmetryNet's released scripts take it, unitless (...,).

    E = mean_i ||T_pred(P_i) - T_gt(P_i)|| / max_i ||T_gt(P_i) - P_i|| with points P
    (..., N, 3) and planes (..., 3). The denominator is 2 rho, so this is exactly half of
    :func:`reflection_error` (points all on the GT plane give inf / nan).
    """
    _check(2, points=points)
    _check(1, p_pred=p_pred, n_pred=n_pred, p_gt=p_gt, n_gt=n_gt)
    gt = reflect_points(points, p_gt, n_gt)
    diff = reflect_points(points, p_pred, n_pred) - gt
    scale = torch.linalg.vector_norm(gt - points, dim=-1).amax(-1)
    return torch.linalg.vector_norm(diff, dim=-1).mean(-1) / scale


def released_rotation_error(
    points: torch.Tensor,
    p_pred: torch.Tensor,
    a_pred: torch.Tensor,
    p_gt: torch.Tensor,
    a_gt: torch.Tensor,
    angles: tuple[float, ...] = RELEASED_ROTATION_ANGLES,
) -> torch.Tensor:
    """Dense rotation-symmetry error as SymmetryNet's released scripts take it, unitless (...,).

    E = mean over gamma in ``angles`` and over i of ||T_pred^gamma(P_i) - T_gt^gamma(P_i)||,
    divided by the max over the same gamma and i of ||T_gt^gamma(P_i) - P_i||; points P
    (..., N, 3), axes (..., 3). With the default angle pi the denominator is 2 rho (rho the
    max distance of the points to the GT axis) and the sign of either axis does not matter;
    for other angles the predicted axis is first flipped to a_pred . a_gt >= 0, as in
    :func:`rotation_error`. The order is not used.
    """
    _check(2, points=points)
    _check(1, p_pred=p_pred, a_pred=a_pred, p_gt=p_gt, a_gt=a_gt)
    if not angles:
        raise ValueError("angles must not be empty")
    a_pred = canonicalize_direction(a_pred, reference=a_gt)
    gamma = torch.tensor(angles, dtype=points.dtype, device=points.device)
    pts = points[..., None, :, :]  # (..., 1, N, 3)
    pred = rotate_points(pts, p_pred[..., None, :], a_pred[..., None, :], gamma)
    gt = rotate_points(pts, p_gt[..., None, :], a_gt[..., None, :], gamma)  # (..., G, N, 3)
    mean = torch.linalg.vector_norm(pred - gt, dim=-1).mean((-1, -2))
    return mean / torch.linalg.vector_norm(gt - pts, dim=-1).amax((-1, -2))


def _check_eps(eps: float) -> None:
    if not (eps > 0 and math.isfinite(eps)):
        raise ValueError(f"eps must be a positive finite number, got {eps}")


def reflection_benefit(
    points: torch.Tensor,
    p_m: torch.Tensor,
    n_m: torch.Tensor,
    p_k: torch.Tensor,
    n_k: torch.Tensor,
    eps: float = BENEFIT_EPSILON,
) -> torch.Tensor:
    """Benefit matrix (..., M, K) of matching M predicted to K GT planes (Eq. benefit_ref).

    B_mk = sum_j 1 / (||T_m(P_j) - T_k(P_j)|| + eps), points P (..., N, 3) in metres, planes
    p_m, n_m (..., M, 3) and p_k, n_k (..., K, 3); identical planes give N / eps.
    """
    _check(2, points=points, p_m=p_m, n_m=n_m, p_k=p_k, n_k=n_k)
    _check_eps(eps)
    pts = points[..., None, :, :]  # (..., 1, N, 3)
    t_m = reflect_points(pts, p_m, n_m)[..., :, None, :, :]  # (..., M, 1, N, 3)
    t_k = reflect_points(pts, p_k, n_k)[..., None, :, :, :]  # (..., 1, K, N, 3)
    return (1.0 / (torch.linalg.vector_norm(t_m - t_k, dim=-1) + eps)).sum(-1)


def rotation_benefit(
    points: torch.Tensor,
    p_m: torch.Tensor,
    a_m: torch.Tensor,
    p_k: torch.Tensor,
    a_k: torch.Tensor,
    eps: float = BENEFIT_EPSILON,
) -> torch.Tensor:
    """Benefit matrix (..., M, K) of matching M predicted to K GT axes (Eq. benefit_rot).

    B_mk = mean over gamma in Gamma of sum_j 1 / (||T_m^gamma(P_j) - T_k^gamma(P_j)|| + eps),
    points (..., N, 3), axes p_m, a_m (..., M, 3) and p_k, a_k (..., K, 3). Each a_m is
    sign-aligned to each a_k before comparing (see :func:`rotation_error`).
    """
    _check(2, points=points, p_m=p_m, a_m=a_m, p_k=p_k, a_k=a_k)
    _check_eps(eps)
    a_mk = canonicalize_direction(a_m[..., :, None, :], reference=a_k[..., None, :, :])
    gamma = _gamma(points)  # (G,)
    pts = points[..., None, None, None, :, :]  # (..., 1, 1, 1, N, 3)
    t_m = rotate_points(pts, p_m[..., :, None, None, :], a_mk[..., None, :], gamma)
    t_k = rotate_points(pts, p_k[..., None, :, None, :], a_k[..., None, :, None, :], gamma)
    dist = torch.linalg.vector_norm(t_m - t_k, dim=-1)  # (..., M, K, G, N)
    return (1.0 / (dist + eps)).sum(-1).mean(-1)


# ---------------------------------------------------------------------------- numpy, typed


def _vector(name: str, value: Any, unit: bool = False) -> np.ndarray:
    if isinstance(value, torch.Tensor):
        value = value.detach().cpu().numpy()
    v = np.array(value, dtype=np.float64)
    if v.shape != (3,):
        raise ValueError(f"{name} must have shape (3,), got {v.shape}")
    if not np.all(np.isfinite(v)):
        raise ValueError(f"{name} must be finite, got {v.tolist()}")
    if unit:
        norm = np.linalg.norm(v)
        if norm < 1e-12:
            raise ValueError(f"{name} must be a non-zero vector, got {v.tolist()}")
        v = v / norm
    v.setflags(write=False)
    return v


def _pose(R: Any, t: Any) -> tuple[np.ndarray, np.ndarray]:
    R = np.asarray(R, dtype=np.float64)
    if R.shape != (3, 3) or not np.all(np.isfinite(R)):
        raise ValueError(f"R must be a finite (3, 3) rotation matrix, got shape {R.shape}")
    return R, _vector("t", np.asarray(t, dtype=np.float64).reshape(-1))


def _points(points: Any) -> torch.Tensor:
    p = np.asarray(points, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 3:
        raise ValueError(f"points must have shape (N, 3), got {p.shape}")
    return _t(p)


def _t(a: np.ndarray) -> torch.Tensor:
    """A float64 CPU copy (the dataclass arrays are read-only, which torch.from_numpy dislikes)."""
    return torch.tensor(a, dtype=torch.float64)


def _confidence(value: Any) -> float | None:
    return None if value is None else float(value)


def _canonical(point: np.ndarray, direction: np.ndarray, on_plane: bool) -> tuple:
    d = canonicalize_direction(_t(direction)).numpy()
    along = float(point @ d) * d
    point = along if on_plane else point - along
    return point + 0.0, d + 0.0  # + 0.0 turns -0.0 into 0.0 for tidy JSON


@dataclass(frozen=True, eq=False)
class Reflection:
    """A reflection symmetry: the plane through ``point`` (3,) m with unit ``normal`` (3,).

    Arrays are float64 and read-only; the normal is normalised here. ``confidence`` is set on
    predictions. Equality is identity (compare arrays with np.allclose).
    """

    point: np.ndarray
    normal: np.ndarray
    confidence: float | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "point", _vector("point", self.point))
        object.__setattr__(self, "normal", _vector("normal", self.normal, unit=True))
        object.__setattr__(self, "confidence", _confidence(self.confidence))

    def transformed(self, R: Any, t: Any) -> Reflection:
        """The same plane in the frame reached by x' = R x + t."""
        R, t = _pose(R, t)
        return Reflection(R @ self.point + t, R @ self.normal, self.confidence)

    def apply(self, points: Any) -> np.ndarray:
        """Reflect points (N, 3) about the plane; returns (N, 3) float64."""
        return reflect_points(_points(points), _t(self.point), _t(self.normal)).numpy()

    def canonical(self) -> Reflection:
        """The same plane with a sign-canonical normal and its point at (p . n) n."""
        point, normal = _canonical(self.point, self.normal, on_plane=True)
        return Reflection(point, normal, self.confidence)

    def to_dict(self) -> dict:
        return {
            "type": "reflection",
            "point": self.point.tolist(),
            "normal": self.normal.tolist(),
            "confidence": self.confidence,
        }

    @classmethod
    def from_dict(cls, d: dict) -> Reflection:
        if d.get("type", "reflection") != "reflection":
            raise ValueError(f"type must be 'reflection', got {d.get('type')!r}")
        return cls(d["point"], d["normal"], d.get("confidence"))


@dataclass(frozen=True, eq=False)
class Rotation:
    """A rotation symmetry: the axis through ``point`` (3,) m with unit direction ``axis`` (3,)
    and ``order`` (0 = continuous, k >= 2 = discrete, angle 2 pi / k).

    Arrays are float64 and read-only; the axis is normalised here. Equality is identity.
    """

    point: np.ndarray
    axis: np.ndarray
    order: int = 0
    confidence: float | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "point", _vector("point", self.point))
        object.__setattr__(self, "axis", _vector("axis", self.axis, unit=True))
        try:
            order = operator.index(self.order)
        except TypeError:
            raise ValueError(f"order must be an int, got {self.order!r}") from None
        if order < 0 or order == 1:
            raise ValueError(f"order must be 0 (continuous) or >= 2, got {order}")
        object.__setattr__(self, "order", order)
        object.__setattr__(self, "confidence", _confidence(self.confidence))

    @property
    def angle(self) -> float | None:
        """The smallest symmetry angle 2 pi / order (radians), None if continuous."""
        return 2.0 * math.pi / self.order if self.order else None

    def transformed(self, R: Any, t: Any) -> Rotation:
        """The same axis in the frame reached by x' = R x + t."""
        R, t = _pose(R, t)
        return Rotation(R @ self.point + t, R @ self.axis, self.order, self.confidence)

    def apply(self, points: Any, angle: float | None = None) -> np.ndarray:
        """Rotate points (N, 3) about the axis by ``angle`` radians (default 2 pi / order;
        required for a continuous symmetry). Returns (N, 3) float64.
        """
        if angle is None:
            if self.angle is None:
                raise ValueError("angle is required for a continuous rotation (order 0)")
            angle = self.angle
        pts = _points(points)
        return rotate_points(pts, _t(self.point), _t(self.axis), float(angle)).numpy()

    def canonical(self) -> Rotation:
        """The same axis with a sign-canonical direction and its point at the foot of the origin."""
        point, axis = _canonical(self.point, self.axis, on_plane=False)
        return Rotation(point, axis, self.order, self.confidence)

    def to_dict(self) -> dict:
        return {
            "type": "rotation",
            "point": self.point.tolist(),
            "axis": self.axis.tolist(),
            "order": self.order,
            "confidence": self.confidence,
        }

    @classmethod
    def from_dict(cls, d: dict) -> Rotation:
        if d.get("type", "rotation") != "rotation":
            raise ValueError(f"type must be 'rotation', got {d.get('type')!r}")
        return cls(d["point"], d["axis"], d.get("order", 0), d.get("confidence"))


Symmetry = Reflection | Rotation


def symmetry_from_dict(d: dict) -> Symmetry:
    """A Reflection or Rotation from its ``to_dict`` JSON form (dispatch on ``"type"``)."""
    kinds: dict[str, type[Reflection] | type[Rotation]] = {
        "reflection": Reflection,
        "rotation": Rotation,
    }
    if d.get("type") not in kinds:
        raise ValueError(f"type must be one of {sorted(kinds)}, got {d.get('type')!r}")
    return kinds[d["type"]].from_dict(d)


def symmetries_from_annotation(annotation: Any) -> list[Symmetry]:
    """Typed symmetries from a ``ycb_tools.registry.SymmetryAnnotation`` (duck-typed: arrays
    reflection_points/normals (R, 3), rotation_points/axes (A, 3), rotation_orders (A,)), in the
    annotation's frame: reflections first, then rotations.
    """
    out: list[Symmetry] = [
        Reflection(p, n)
        for p, n in zip(annotation.reflection_points, annotation.reflection_normals, strict=True)
    ]
    out += [
        Rotation(p, a, int(k))
        for p, a, k in zip(
            annotation.rotation_points,
            annotation.rotation_axes,
            annotation.rotation_orders,
            strict=True,
        )
    ]
    logger.debug("built %d symmetries from an annotation", len(out))
    return out


def _pair_error(predicted: Symmetry, ground_truth: Symmetry, points: Any, ref_fn, rot_fn) -> float:
    """``ref_fn`` (two Reflections) or ``rot_fn`` (two Rotations) of the pair over points."""
    pts = _points(points)
    if isinstance(predicted, Reflection) and isinstance(ground_truth, Reflection):
        error_fn, p_dir, g_dir = ref_fn, predicted.normal, ground_truth.normal
    elif isinstance(predicted, Rotation) and isinstance(ground_truth, Rotation):
        error_fn, p_dir, g_dir = rot_fn, predicted.axis, ground_truth.axis
    else:
        raise TypeError(
            "predicted and ground_truth must be two Reflections or two Rotations, got "
            f"{type(predicted).__name__} and {type(ground_truth).__name__}"
        )
    args = (predicted.point, p_dir, ground_truth.point, g_dir)
    return float(error_fn(pts, *(_t(a) for a in args)))


def dense_symmetry_error(predicted: Symmetry, ground_truth: Symmetry, points: Any) -> float:
    """Dense symmetry error (Eq. metric_ref / metric_rot) of two Reflections or two Rotations
    over the object's points (N, 3), in the symmetries' frame; unitless (paper threshold 0.25).
    """
    return _pair_error(predicted, ground_truth, points, reflection_error, rotation_error)


def released_symmetry_error(predicted: Symmetry, ground_truth: Symmetry, points: Any) -> float:
    """Dense symmetry error of two Reflections or two Rotations as SymmetryNet's released
    scripts take it (:func:`released_reflection_error`, :func:`released_rotation_error`) over
    the object's points (N, 3), in the symmetries' frame; unitless (released threshold
    tan 15 deg).
    """
    return _pair_error(
        predicted, ground_truth, points, released_reflection_error, released_rotation_error
    )
