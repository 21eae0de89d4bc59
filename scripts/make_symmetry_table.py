"""One-off generator of ``data/ycb_tools/tables/ycbv_symmetries.json``.

Reads (at build time only; the package never reads these) the hand annotations
``symmetry_reference/symmetries.txt`` (Wu, Jiang, He; MIT; SymmetryNet format: per object
five rows, centre, three reflection normals, one rotation axis, zero rows = absent, objects in
class-id order) and YCB-Video ``models/NAME/points.xyz``, refines every plane and axis against
the points and writes the table.

Refinement: Nelder-Mead on the mean nearest-neighbour residual (metres) of the transformed
points to the points, over the plane offset / axis position and the direction, with the
direction held within ``MAX_TILT_DEG`` of the annotation. Where the annotated rotation axis is
also a reflection normal (the cans), axis and plane are refined together and share one
centre. Rotation orders stay as annotated (all continuous); the residual over 15..180 degrees
is logged to show it is flat.

Usage (from the project root)::

    PYTHONPATH=data .venv/bin/python scripts/make_symmetry_table.py \
        --reference ../shared/data/symmetry_reference/symmetries.txt \
        --models ../shared/data/ycbv_mini/models
"""

from __future__ import annotations

import argparse
import json
import logging
import os
from pathlib import Path

import numpy as np
from scipy.optimize import minimize
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from symmetrynet.geometry import reflect_points_np
from ycb_tools.meshes import read_points_xyz
from ycb_tools.registry import CLASS_NAMES

logger = logging.getLogger("make_symmetry_table")

PROJECT = Path(__file__).resolve().parents[1]
SHARED = PROJECT.parent / "shared" / "data"
OUT = PROJECT / "data" / "ycb_tools" / "tables" / "ycbv_symmetries.json"

NO_SYMMETRY = ("011_banana", "035_power_drill", "037_scissors")
"""Annotated with one plane in symmetries.txt, but left out by SymmetryNet (and here)."""
MAX_TILT_DEG = 1.9
ROTATION_ANGLES_DEG = (30.0, 60.0, 90.0, 120.0, 150.0, 180.0)
PROFILE_ANGLES_DEG = tuple(range(15, 181, 15))

SOURCE = (
    "Hand annotations by Zhelun Wu, Hongyan Jiang, Siyun He (Symmetry Detection of Occluded "
    "Point Cloud Using Deep Learning, arXiv 2003.06520; "
    "Allen--Wu/Symmetry-Detection-of-Occluded-Point-Cloud-Using-Deep-Learning@aa388793 "
    "symmetries.txt, MIT licence; SymmetryNet format: centre, 3 reflection normals, 1 rotation "
    "axis, zero = absent). 011_banana, 035_power_drill and 037_scissors have none, as "
    "SymmetryNet treats them. Refined by scripts/make_symmetry_table.py against YCB-Video "
    "models/NAME/points.xyz: Nelder-Mead on the mean nearest-neighbour residual over plane "
    f"offset / axis position and direction, each direction kept within {MAX_TILT_DEG} deg of "
    "the annotation (tilt_deg); the cans' axis and top/bottom plane refined together through "
    "one centre. Orders as annotated: all rotations continuous (0), residual checked flat "
    "over 15..180 deg. reference_residual_mm: the unrefined annotation."
)
FRAME = (
    "YCB-Video model frame (models/NAME/points.xyz), metres. residual_mm: mean nearest-"
    "neighbour distance (mm) from the transformed points.xyz to points.xyz; for continuous "
    "rotations averaged over " + ", ".join(f"{a:g}" for a in ROTATION_ANGLES_DEG) + " deg."
)


def parse_reference(path: Path) -> dict[str, tuple[np.ndarray, list, list]]:
    """name -> (centre (3,), reflection normals, rotation axes) from symmetries.txt."""
    rows = [[float(x) for x in line.split()] for line in path.read_text().splitlines()]
    rows = [r for r in rows if r]
    if len(rows) != 5 * len(CLASS_NAMES) or any(len(r) != 3 for r in rows):
        raise ValueError(f"{path}: expected {5 * len(CLASS_NAMES)} rows of 3 numbers")
    out = {}
    for i, name in enumerate(CLASS_NAMES):
        block = np.asarray(rows[5 * i : 5 * i + 5])
        normals = [v / np.linalg.norm(v) for v in block[1:4] if np.linalg.norm(v) > 0]
        axes = [block[4] / np.linalg.norm(block[4])] if np.linalg.norm(block[4]) > 0 else []
        out[name] = (block[0], normals, axes)
    return out


def rotate(points: np.ndarray, point: np.ndarray, axis: np.ndarray, deg: float) -> np.ndarray:
    R = Rotation.from_rotvec(np.deg2rad(deg) * axis).as_matrix()
    return (points - point) @ R.T + point


def reflection_residual(tree: cKDTree, points, point, normal) -> float:
    return float(tree.query(reflect_points_np(points, point, normal))[0].mean())


def rotation_residual(tree: cKDTree, points, point, axis, angles=ROTATION_ANGLES_DEG) -> float:
    return float(np.mean([tree.query(rotate(points, point, axis, a))[0].mean() for a in angles]))


def tangent_basis(n: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    e1 = np.cross(n, np.eye(3)[np.argmin(np.abs(n))])
    e1 /= np.linalg.norm(e1)
    return e1, np.cross(n, e1)


def tilted(n0: np.ndarray, e1, e2, uv) -> np.ndarray:
    """n0 tilted by the tangent vector uv, the tilt clipped to MAX_TILT_DEG."""
    v = uv[0] * e1 + uv[1] * e2
    size = np.linalg.norm(v)
    limit = np.tan(np.deg2rad(MAX_TILT_DEG))
    if size > limit:
        v *= limit / size
    n = n0 + v
    return n / np.linalg.norm(n)


def angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.rad2deg(np.arccos(np.clip(abs(a @ b), 0.0, 1.0))))


def mid_offset(points: np.ndarray, centre: np.ndarray, n: np.ndarray) -> float:
    s = points @ n
    return float((s.max() + s.min()) / 2 - centre @ n)


def nelder_mead(f, starts: list[np.ndarray], steps: np.ndarray):
    best = None
    for x0 in starts:
        simplex = np.vstack([x0, x0 + np.diag(steps)])
        r = minimize(
            f,
            x0,
            method="Nelder-Mead",
            options={"initial_simplex": simplex, "xatol": 1e-7, "fatol": 1e-8, "maxiter": 4000},
        )
        if best is None or r.fun < best.fun:
            best = r
    return best


def refine_plane(tree, points, centre, n0) -> dict:
    e1, e2 = tangent_basis(n0)

    def f(x):
        return reflection_residual(tree, points, centre + x[2] * n0, tilted(n0, e1, e2, x[:2]))

    r = nelder_mead(
        f,
        [np.zeros(3), np.array([0.0, 0.0, mid_offset(points, centre, n0)])],
        np.array([0.01, 0.01, 0.003]),
    )
    normal = tilted(n0, e1, e2, r.x[:2])
    point = centre + r.x[2] * n0
    point = centre + ((point - centre) @ normal) * normal  # foot of the centre on the plane
    return {
        "point": point,
        "normal": normal,
        "residual": reflection_residual(tree, points, point, normal),
        "reference_residual": reflection_residual(tree, points, centre, n0),
        "tilt": angle_deg(normal, n0),
    }


def refine_axis(tree, points, centre, a0, with_plane: bool) -> tuple[dict, dict | None]:
    """Refine a rotation axis; with_plane: also the plane normal to it through one centre."""
    e1, e2 = tangent_basis(a0)

    def unpack(x):
        return centre + x[2] * e1 + x[3] * e2 + x[4] * a0, tilted(a0, e1, e2, x[:2])

    def f(x):
        point, axis = unpack(x)
        res = rotation_residual(tree, points, point, axis)
        if with_plane:
            res += reflection_residual(tree, points, point, axis)
        return res

    starts = [np.zeros(5)]
    if with_plane:
        starts.append(np.array([0.0, 0.0, 0.0, 0.0, mid_offset(points, centre, a0)]))
    steps = np.array([0.01, 0.01, 0.003, 0.003, 0.003 if with_plane else 0.0])
    if not with_plane:  # the position along the axis does not matter: keep it fixed
        starts = [s[:4] for s in starts]
        steps = steps[:4]
        r = nelder_mead(lambda x: f(np.append(x, 0.0)), starts, steps)
        x = np.append(r.x, 0.0)
    else:
        r = nelder_mead(f, starts, steps)
        x = r.x
    point, axis = unpack(x)
    if not with_plane:
        point = point + ((centre - point) @ axis) * axis  # foot of the centre on the axis
    rot = {
        "point": point,
        "axis": axis,
        "order": 0,
        "residual": rotation_residual(tree, points, point, axis),
        "reference_residual": rotation_residual(tree, points, centre, a0),
        "tilt": angle_deg(axis, a0),
        "profile": [rotation_residual(tree, points, point, axis, [a]) for a in PROFILE_ANGLES_DEG],
    }
    plane = None
    if with_plane:
        plane = {
            "point": point,
            "normal": axis,
            "residual": reflection_residual(tree, points, point, axis),
            "reference_residual": reflection_residual(tree, points, centre, a0),
            "tilt": angle_deg(axis, a0),
        }
    return rot, plane


def _vec(v) -> list[float]:
    return [round(float(x), 9) for x in v]


def _entry(d: dict, key: str) -> dict:
    out = {"point": _vec(d["point"]), key: _vec(d[key])}
    if key == "axis":
        out["order"] = int(d["order"])
    out["residual_mm"] = round(1000 * d["residual"], 3)
    out["reference_residual_mm"] = round(1000 * d["reference_residual"], 3)
    out["tilt_deg"] = round(d["tilt"], 3)
    return out


def build_table(reference: Path, models: Path) -> dict:
    annotations = parse_reference(reference)
    objects = {}
    for name in CLASS_NAMES:
        centre, normals, axes = annotations[name]
        if name in NO_SYMMETRY:
            objects[name] = {"reflections": [], "rotations": []}
            logger.info("%s: left without symmetries (SymmetryNet)", name)
            continue
        points = read_points_xyz(models / name / "points.xyz")
        tree = cKDTree(points)
        reflections: list[dict | None] = [None] * len(normals)
        rotations = []
        for a0 in axes:
            shared = [i for i, n in enumerate(normals) if angle_deg(n, a0) < 1e-6]
            rot, plane = refine_axis(tree, points, centre, a0, with_plane=bool(shared))
            for i in shared:
                reflections[i] = plane
            profile = np.asarray(rot["profile"])
            if profile.max() > 1.5 * profile.min():
                logger.warning("%s: rotation residual not flat over angles: %s", name, profile)
            logger.info(
                "%s: axis %.2f -> %.2f mm (tilt %.2f deg), over %s deg: %s mm",
                name,
                1000 * rot["reference_residual"],
                1000 * rot["residual"],
                rot["tilt"],
                PROFILE_ANGLES_DEG,
                np.round(1000 * profile, 2),
            )
            rotations.append(rot)
        for i, n0 in enumerate(normals):
            if reflections[i] is None:
                reflections[i] = refine_plane(tree, points, centre, n0)
            p = reflections[i]
            logger.info(
                "%s: plane %d %.2f -> %.2f mm (tilt %.2f deg)",
                name,
                i,
                1000 * p["reference_residual"],
                1000 * p["residual"],
                p["tilt"],
            )
        objects[name] = {
            "reflections": [_entry(p, "normal") for p in reflections],
            "rotations": [_entry(r, "axis") for r in rotations],
        }
    return {"_source": SOURCE, "_frame": FRAME, "objects": objects}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--reference", type=Path, default=SHARED / "symmetry_reference" / "symmetries.txt"
    )
    parser.add_argument("--models", type=Path, default=SHARED / "ycbv_mini" / "models")
    parser.add_argument("--out", type=Path, default=OUT)
    args = parser.parse_args()
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    table = build_table(args.reference, args.models)
    tmp = args.out.with_name(f".{args.out.name}.tmp")
    tmp.write_text(json.dumps(table, indent=1) + "\n")
    os.replace(tmp, args.out)
    logger.info("wrote %s", args.out)


if __name__ == "__main__":
    main()
