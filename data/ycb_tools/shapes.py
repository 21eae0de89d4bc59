"""Procedural object meshes whose symmetries are known by construction: training and
validation shapes for SymmetryNet beyond the 21 YCB-Video objects.

Families (each a function of a generator, so a shape is fixed by its seed):
- ``revolution``: a solid of revolution of a random smooth profile: a continuous rotation
  axis, and the plane across it when the profile is mirrored (a can has it, a bowl not).
- ``prism``: the extrusion of a regular polygon or a star of n = 3-6 points: n planes through
  its axis, the mid-plane across it and an axis of order n.
- ``box``: a cuboid of three different sides, its edges bevelled or not: three planes.
- ``superquadric``: a superellipsoid of three different radii (three planes), of two equal
  radii with a round cross-section (a continuous axis and the plane across it) or a squarish
  one (an axis of order 4, four planes through it and the plane across it).
- ``handle``: a solid of revolution with a handle or a spout on one side: only the plane
  through the axis and the attachment (a mug).
- ``bump``: a box or a prism with a knob off every symmetry plane: no symmetry at all.
- ``stack``: a solid of revolution on a prism, on one axis: the prism's n planes through the
  axis and its axis of order n; the plane across the axis is lost.

The registry's convention is kept (:mod:`symmetrynet.detect`): the planes through a continuous
axis and the order-2 axes where two perpendicular planes meet are implied and not listed; an
axis of order >= 3 is always listed. Proportions stay away from shapes with more symmetry than
their family names (a square prism as tall as it is wide, a sphere).

Conventions: metres; model frame with the object's centre at the origin and its main axis
along z; planes are (point, unit normal), axes (point, unit direction, order: 0 =
continuous).
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import trimesh

from ycb_tools.files import write_bytes_atomic
from ycb_tools.registry import SymmetryAnnotation, entry_from_annotation

FAMILIES = ("revolution", "prism", "box", "superquadric", "handle", "bump", "stack")
"""Every family of :func:`make_shape`."""
VALIDATION_FAMILIES = ("superquadric", "stack")
"""Families kept out of training, to validate on shapes of kinds never seen."""
TRAINING_FAMILIES = tuple(f for f in FAMILIES if f not in VALIDATION_FAMILIES)

SECTIONS = 96
"""Facets around an axis of revolution (a multiple of 4 and of every prism order's 2n is not
needed: the detector sees a 96-gon as round)."""

_Z = np.array([0.0, 0.0, 1.0])
_ORIGIN = np.zeros(3)


@dataclass(frozen=True)
class ProceduralShape:
    """One generated object: ``name``, its ``family``, a closed triangle ``mesh`` (metres,
    model frame) and its ``symmetries`` (model frame)."""

    name: str
    family: str
    mesh: trimesh.Trimesh
    symmetries: SymmetryAnnotation


def _annotation(
    reflections: Sequence[tuple[np.ndarray, np.ndarray]] = (),
    rotations: Sequence[tuple[np.ndarray, np.ndarray, int]] = (),
) -> SymmetryAnnotation:
    normals = np.array([n for _, n in reflections], np.float64).reshape(-1, 3)
    axes = np.array([a for _, a, _ in rotations], np.float64).reshape(-1, 3)
    return SymmetryAnnotation(
        reflection_points=np.array([p for p, _ in reflections], np.float64).reshape(-1, 3),
        reflection_normals=normals / np.linalg.norm(normals, axis=1, keepdims=True).clip(1e-12),
        rotation_points=np.array([p for p, _, _ in rotations], np.float64).reshape(-1, 3),
        rotation_axes=axes / np.linalg.norm(axes, axis=1, keepdims=True).clip(1e-12),
        rotation_orders=np.array([k for _, _, k in rotations], np.int64),
    )


def _vertical_planes(n: int, phase: float = 0.0) -> list[tuple[np.ndarray, np.ndarray]]:
    """The n mirror planes through the z axis of a regular n-gon with a vertex at ``phase``
    radians: the lines at phase + k pi / n, their normals in the xy plane."""
    angles = phase + np.pi * np.arange(n) / n
    return [(_ORIGIN, np.array([-math.sin(a), math.cos(a), 0.0])) for a in angles]


# ------------------------------------------------------------------------- profiles, solids


def _profile(rng: np.random.Generator, height: float, radius: float, mirrored: bool):
    """(z (K,), r (K,)): a smooth random radius profile over z in [-height / 2, height / 2],
    between 0.25 and 1 times ``radius``; ``mirrored``: r(z) = r(-z), else clearly not."""
    z = np.linspace(-height / 2, height / 2, 48)
    for _ in range(100):
        knots = rng.uniform(0.25, 1.0, rng.integers(3, 7))
        if mirrored:
            knots = np.concatenate([knots, knots[-2::-1]])
        r = radius * np.interp(np.linspace(0, 1, len(z)), np.linspace(0, 1, len(knots)), knots)
        r = np.convolve(np.pad(r, 3, mode="edge"), np.ones(7) / 7, mode="valid")
        if mirrored:
            r = (r + r[::-1]) / 2
            return z, r
        if np.mean(np.abs(r - r[::-1])) > 0.12 * radius:
            return z, r
    raise RuntimeError("no asymmetric profile found")  # pragma: no cover (p ~ 0)


def _revolve(z: np.ndarray, r: np.ndarray) -> trimesh.Trimesh:
    """The closed solid of revolution about z of the profile r(z) (r > 0)."""
    line = np.column_stack([np.r_[0.0, r, 0.0], np.r_[z[0], z, z[-1]]])
    return trimesh.creation.revolve(line, sections=SECTIONS)


def _polygon(n: int, radius: float, inner: float | None) -> np.ndarray:
    """(V, 2) a regular n-gon of circumradius ``radius`` with a vertex on +x, or (``inner``:
    the ratio of the inner radius) a star of n points."""
    if inner is None:
        a = 2 * np.pi * np.arange(n) / n
        return radius * np.column_stack([np.cos(a), np.sin(a)])
    a = np.pi * np.arange(2 * n) / n
    rho = np.where(np.arange(2 * n) % 2 == 0, radius, inner * radius)
    return np.column_stack([rho * np.cos(a), rho * np.sin(a)])


def _extrude(outline: np.ndarray, z0: float, z1: float) -> trimesh.Trimesh:
    """The closed prism of a polygon star-shaped about the origin (V, 2) between z0 < z1."""
    v = len(outline)
    ring0 = np.column_stack([outline, np.full(v, z0)])
    ring1 = np.column_stack([outline, np.full(v, z1)])
    vertices = np.vstack([ring0, ring1, [[0, 0, z0], [0, 0, z1]]])
    i = np.arange(v)
    j = (i + 1) % v
    c0, c1 = 2 * v, 2 * v + 1
    faces = np.concatenate(
        [
            np.column_stack([i, j, v + j]),
            np.column_stack([i, v + j, v + i]),
            np.column_stack([np.full(v, c0), j, i]),
            np.column_stack([np.full(v, c1), v + i, v + j]),
        ]
    )
    mesh = trimesh.Trimesh(vertices, faces, process=True)
    mesh.fix_normals()
    return mesh


def _distinct(rng: np.random.Generator, low: float, high: float, count: int, ratio: float):
    """``count`` sizes in [low, high] each at least ``ratio`` times the next smaller."""
    for _ in range(1000):
        s = np.sort(rng.uniform(low, high, count))
        if np.all(s[1:] >= ratio * s[:-1]):
            return rng.permutation(s)
    raise RuntimeError("no distinct sizes found")  # pragma: no cover


def _tube(path: np.ndarray, radius: float, sections: int = 24) -> trimesh.Trimesh:
    """A tube of ``radius`` along a polyline ``path`` (P, 3) lying in the xz plane, closed at
    both ends (mirror symmetric about y = 0)."""
    tangent = np.gradient(path, axis=0)
    tangent /= np.linalg.norm(tangent, axis=1, keepdims=True)
    side = np.tile([0.0, 1.0, 0.0], (len(path), 1))  # y: perpendicular to the plane
    normal = np.cross(side, tangent)
    a = 2 * np.pi * np.arange(sections) / sections
    rings = (
        path[:, None]
        + radius * np.cos(a)[None, :, None] * normal[:, None]
        + radius * np.sin(a)[None, :, None] * side[:, None]
    ).reshape(-1, 3)
    p, s = len(path), sections
    i, k = np.meshgrid(np.arange(p - 1), np.arange(s), indexing="ij")
    a0, a1 = i * s + k, i * s + (k + 1) % s
    b0, b1 = a0 + s, a1 + s
    faces = np.concatenate(
        [np.stack([a0, a1, b1], -1).reshape(-1, 3), np.stack([a0, b1, b0], -1).reshape(-1, 3)]
    )
    first, last = len(rings), len(rings) + 1
    ks = np.arange(s)
    caps = np.concatenate(
        [
            np.column_stack([np.full(s, first), (ks + 1) % s, ks]),
            np.column_stack([np.full(s, last), (p - 1) * s + ks, (p - 1) * s + (ks + 1) % s]),
        ]
    )
    vertices = np.vstack([rings, path[0], path[-1]])
    mesh = trimesh.Trimesh(vertices, np.concatenate([faces, caps]), process=True)
    mesh.fix_normals()
    return mesh


# ------------------------------------------------------------------------------ families


def _revolution(rng: np.random.Generator):
    height, radius = rng.uniform(0.06, 0.22), rng.uniform(0.025, 0.07)
    mirrored = bool(rng.random() < 0.4)
    mesh = _revolve(*_profile(rng, height, radius, mirrored))
    reflections = [(_ORIGIN, _Z)] if mirrored else []
    return mesh, _annotation(reflections, [(_ORIGIN, _Z, 0)])


def _prism_parts(rng: np.random.Generator):
    """(n, circumradius, outline (V, 2)) of a prism's regular polygon or star."""
    n = int(rng.integers(3, 7))
    radius = rng.uniform(0.03, 0.08)
    inner = float(rng.uniform(0.4, 0.65)) if rng.random() < 0.4 else None
    return n, radius, inner, _polygon(n, radius, inner)


def _prism(rng: np.random.Generator):
    n, radius, inner, outline = _prism_parts(rng)
    side = radius * math.sqrt(2)
    while True:  # a square prism as tall as its side would be a cube
        height = rng.uniform(max(0.03, 0.6 * radius), 0.22)  # not flat: see the detector
        if n != 4 or inner is not None or abs(height - side) > 0.3 * side:
            break
    mesh = _extrude(outline, -height / 2, height / 2)
    return mesh, _annotation([*_vertical_planes(n), (_ORIGIN, _Z)], [(_ORIGIN, _Z, n)])


def _box(rng: np.random.Generator):
    sides = _distinct(rng, 0.03, 0.22, 3, 1.2)
    bevel = rng.uniform(0.05, 0.25) * sides.min() if rng.random() < 0.5 else 0.0
    if bevel > 0:  # the convex hull of the corners cut back along each edge
        half = sides / 2
        signs = np.array(np.meshgrid([-1, 1], [-1, 1], [-1, 1], indexing="ij")).reshape(3, -1).T
        corners = []
        for axis in range(3):
            cut = half.copy()
            cut[axis] -= bevel
            corners.append(signs * cut)
        mesh = trimesh.convex.convex_hull(np.vstack(corners))
    else:
        mesh = trimesh.creation.box(extents=sides)
    planes = [(_ORIGIN, e) for e in np.eye(3)]
    return mesh, _annotation(planes)


def _superquadric(rng: np.random.Generator):
    kind = rng.choice(["three", "round", "square"])
    e1 = rng.uniform(0.4, 1.6)
    e2 = (
        1.0
        if kind == "round"
        else float(rng.choice([rng.uniform(0.3, 0.7), rng.uniform(1.3, 1.8)]))
    )
    if kind == "three":
        a, b, c = _distinct(rng, 0.02, 0.1, 3, 1.2)
    else:
        a = b = rng.uniform(0.025, 0.08)
        c = a * float(rng.choice([rng.uniform(0.35, 0.75), rng.uniform(1.35, 2.5)]))
    sphere = trimesh.creation.uv_sphere(radius=1.0, count=[48, SECTIONS])
    x, y, z = sphere.vertices.T
    eta = np.arcsin(np.clip(z, -1, 1))
    omega = np.arctan2(y, x)

    def power(v, e):
        return np.sign(v) * np.abs(v) ** e

    ce = power(np.cos(eta), e1)
    vertices = np.column_stack(
        [
            a * ce * power(np.cos(omega), e2),
            b * ce * power(np.sin(omega), e2),
            c * power(np.sin(eta), e1),
        ]
    )
    mesh = trimesh.Trimesh(vertices, sphere.faces, process=True)
    mesh.fix_normals()
    if kind == "three":
        return mesh, _annotation([(_ORIGIN, e) for e in np.eye(3)])
    if kind == "round":
        return mesh, _annotation([(_ORIGIN, _Z)], [(_ORIGIN, _Z, 0)])
    return mesh, _annotation([*_vertical_planes(4), (_ORIGIN, _Z)], [(_ORIGIN, _Z, 4)])


def _handle(rng: np.random.Generator):
    height, radius = rng.uniform(0.07, 0.2), rng.uniform(0.03, 0.06)
    z, r = _profile(rng, height, radius, mirrored=False)
    body = _revolve(z, r)
    thick = rng.uniform(0.006, 0.012)
    if rng.random() < 0.5:  # a handle: a half ring off the side, its ends in the body
        span = rng.uniform(0.35, 0.6) * height
        zc = rng.uniform(-0.15, 0.15) * height
        side = np.interp(zc, z, r)
        reach = rng.uniform(0.5, 1.0) * span / 2
        t = np.linspace(-np.pi / 2, np.pi / 2, 40)
        path = np.column_stack(
            [side - thick + reach * np.cos(t), np.zeros_like(t), zc + span / 2 * np.sin(t)]
        )
    else:  # a spout: a straight tube out of the side, slanting up
        zc = rng.uniform(-0.1, 0.3) * height
        side = np.interp(zc, z, r)
        length, slant = rng.uniform(0.6, 1.4) * radius, rng.uniform(0.2, 1.0)
        d = np.array([math.cos(slant), 0.0, math.sin(slant)])
        start = np.array([side * 0.5, 0.0, zc])
        path = start + np.linspace(0, side * 0.5 + length, 20)[:, None] * d
    mesh = trimesh.util.concatenate([body, _tube(path, thick)])
    return mesh, _annotation([(_ORIGIN, np.array([0.0, 1.0, 0.0]))])


def _bump(rng: np.random.Generator):
    base, sym = _box(rng) if rng.random() < 0.5 else _prism(rng)
    lo, hi = base.bounds
    size = float(np.linalg.norm(hi - lo))
    # a knob standing out of the surface, its centre farthest from every plane of the base's
    # symmetry (a knob sunk into the surface moves the mirrored points too little to count)
    points, faces = trimesh.sample.sample_surface(base, 500, seed=int(rng.integers(2**31)))
    radius = rng.uniform(0.12, 0.2) * size
    centres = points + 0.8 * radius * base.face_normals[faces]
    offsets = np.einsum("npk,pk->np", centres[:, None] - sym.reflection_points[None],
                        sym.reflection_normals)  # fmt: skip
    centre = centres[np.argmax(np.abs(offsets).min(axis=1))]
    knob = trimesh.creation.icosphere(subdivisions=2, radius=radius)
    knob.apply_translation(centre)
    return trimesh.util.concatenate([base, knob]), _annotation()


def _stack(rng: np.random.Generator):
    n, radius, _, outline = _prism_parts(rng)
    # the prism at least as tall as the solid on it, whose symmetry would otherwise hide its own
    bottom_h = rng.uniform(max(0.03, 0.6 * radius), 0.12)
    top_h = rng.uniform(0.4, 1.0) * bottom_h
    prism = _extrude(outline, -bottom_h, 0.0)
    z, r = _profile(rng, top_h, rng.uniform(0.4, 0.8) * radius, mirrored=bool(rng.random() < 0.5))
    top = _revolve(z + top_h / 2, r)
    mesh = trimesh.util.concatenate([prism, top])
    centre = np.array([0.0, 0.0, (top_h - bottom_h) / 2])
    mesh.apply_translation(-centre)
    return mesh, _annotation(_vertical_planes(n), [(_ORIGIN, _Z, n)])


_MAKERS = {
    "revolution": _revolution,
    "prism": _prism,
    "box": _box,
    "superquadric": _superquadric,
    "handle": _handle,
    "bump": _bump,
    "stack": _stack,
}


def make_shape(family: str, rng: np.random.Generator, name: str | None = None) -> ProceduralShape:
    """One shape of ``family`` (:data:`FAMILIES`) drawn from ``rng``.

    Raises:
        ValueError: an unknown family.
    """
    if family not in _MAKERS:
        raise ValueError(f"unknown shape family {family!r}; choose from {', '.join(FAMILIES)}")
    mesh, symmetries = _MAKERS[family](rng)
    return ProceduralShape(name or family, family, mesh, symmetries)


def make_shapes(
    count: int, seed: int = 0, families: Sequence[str] = TRAINING_FAMILIES
) -> list[ProceduralShape]:
    """``count`` shapes cycling through ``families``; shape i depends only on (seed, i) and is
    named ``proc_{family}_{i:05d}``."""
    if count < 0:
        raise ValueError(f"count must be >= 0, got {count}")
    if not families:
        raise ValueError("give at least one shape family")
    out = []
    for i in range(count):
        family = families[i % len(families)]
        rng = np.random.default_rng([seed, i])
        out.append(make_shape(family, rng, f"proc_{family}_{i:05d}"))
    return out


SYMMETRY_TABLE = "symmetries.json"
"""The symmetry table of a shape set, beside its ``meshes/`` folder."""


def write_shapes(out: str | Path, shapes: Sequence[ProceduralShape], source: str) -> Path:
    """Write ``out/meshes/NAME.ply`` for each shape and ``out/symmetries.json`` (the registry's
    table format, each entry with its ``family``); returns the table's path. Every file is
    written through a temporary name; an existing table is replaced last.

    Raises:
        ValueError: two shapes of one name.
    """
    out = Path(out)
    names = [s.name for s in shapes]
    if len(set(names)) != len(names):
        raise ValueError("shape names must be unique")
    meshes = out / "meshes"
    meshes.mkdir(parents=True, exist_ok=True)
    objects = {}
    for shape in shapes:
        ply = shape.mesh.export(file_type="ply")  # binary PLY: bytes
        assert isinstance(ply, bytes)
        write_bytes_atomic(meshes / f"{shape.name}.ply", ply)
        objects[shape.name] = {"family": shape.family, **entry_from_annotation(shape.symmetries)}
    table = {"_source": source, "_frame": "model frame of meshes/NAME.ply, metres",
             "objects": objects}  # fmt: skip
    path = out / SYMMETRY_TABLE
    write_bytes_atomic(path, (json.dumps(table, indent=1) + "\n").encode())
    return path
