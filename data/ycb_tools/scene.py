"""Random tabletop scenes: objects resting in stable poses on a table, and a camera looking at
them (pure geometry, no rendering and no files).

Conventions: metres; the table frame ("world") has z up and the table top at z = 0; poses are
4x4 matrices on column vectors; the camera is OpenCV-like (x right, y down, z forward) and
``T_cam_world`` maps world points into it; object poses are object-to-camera,
x_cam = R x_model + t.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:  # trimesh and scipy.spatial are imported where used: placing objects and
    import trimesh  # rendering them needs neither (ycb_tools.scene_cache keeps their results)

logger = logging.getLogger(__name__)


@dataclass(frozen=True, eq=False)
class MeshArrays:
    """A triangle mesh as plain arrays (what rendering needs of a mesh), model frame.

    Attributes:
        vertices: (V, 3) float64 metres; faces: (F, 3) int64 vertex indices.
        normals: (V, 3) unit vertex normals, or None (the renderer computes them).
        closed: whether the mesh is closed and outward-wound (back faces may be culled), or
            None (the renderer decides).
        uvs: (V, 2) texture coordinates in [0, 1] (OBJ convention), or None: untextured.
        texture: (H, W, 3) uint8 RGB texture image (row 0 at the top), with ``uvs``.
    """

    vertices: np.ndarray
    faces: np.ndarray
    normals: np.ndarray | None = None
    closed: bool | None = None
    uvs: np.ndarray | None = None
    texture: np.ndarray | None = None


@dataclass(frozen=True)
class SceneObject:
    """An object that can be placed: its mesh (model frame) and resting poses.

    Attributes:
        name: class name, e.g. ``"024_bowl"``.
        class_id: 1-based class id in the dataset written.
        mesh: the mesh in the model frame, metres (a trimesh, or its arrays).
        stable_poses: (S, 4, 4) model-to-table transforms resting the mesh on z = 0 with its
            footprint centred on the table origin.
        stable_probabilities: (S,) summing to 1.
        footprints: S convex polygons (P, 2), the shadow of each resting pose on the table.
        radii: (S,) distance from the origin to the farthest footprint corner.
        hull_vertices: (H, 3) convex-hull vertices of the mesh, model frame.
    """

    name: str
    class_id: int
    mesh: trimesh.Trimesh | MeshArrays
    stable_poses: np.ndarray
    stable_probabilities: np.ndarray
    footprints: tuple[np.ndarray, ...]
    radii: np.ndarray
    hull_vertices: np.ndarray


def stable_poses(
    mesh: trimesh.Trimesh, min_probability: float = 0.02, max_poses: int = 8
) -> tuple[np.ndarray, np.ndarray]:
    """The most likely resting poses of a mesh on a plane (trimesh's quasi-static estimate).

    Returns:
        (S, 4, 4) transforms that put the mesh on z = 0, and their renormalised probabilities.
    """
    import trimesh

    transforms, probs = trimesh.poses.compute_stable_poses(mesh, n_samples=1)
    order = np.argsort(-probs)[:max_poses]
    keep = order[probs[order] >= min_probability]
    if keep.size == 0:
        keep = order[:1]
    probs = probs[keep] / probs[keep].sum()
    return np.asarray(transforms[keep], dtype=np.float64), probs


def scene_object(name: str, class_id: int, mesh: trimesh.Trimesh) -> SceneObject:
    """A :class:`SceneObject` with its stable poses and their footprints computed."""
    poses, probs = stable_poses(mesh)
    hull = np.asarray(mesh.convex_hull.vertices)
    centred, shadows = [], []
    for T in poses:
        shadow = footprint(hull, T)
        centre = shadow.mean(axis=0)
        T = yaw_matrix(0.0, -centre[0], -centre[1]) @ T
        centred.append(T)
        shadows.append(shadow - centre)
    radii = np.array([np.linalg.norm(p, axis=1).max() for p in shadows])
    return SceneObject(name, class_id, mesh, np.stack(centred), probs, tuple(shadows), radii, hull)


def yaw_matrix(angle: float, x: float = 0.0, y: float = 0.0) -> np.ndarray:
    """(4, 4) rotation by ``angle`` about the table's z axis, then a shift to (x, y, 0)."""
    c, s = np.cos(angle), np.sin(angle)
    T = np.eye(4)
    T[:2, :2] = [[c, -s], [s, c]]
    T[:2, 3] = [x, y]
    return T


def footprint(hull_vertices: np.ndarray, T_world_obj: np.ndarray) -> np.ndarray:
    """(P, 2) convex polygon (counter-clockwise) of an object's shadow on the table."""
    from scipy.spatial import ConvexHull

    xy = (hull_vertices @ T_world_obj[:3, :3].T + T_world_obj[:3, 3])[:, :2]
    return xy[ConvexHull(xy).vertices]


def polygons_overlap(a: np.ndarray, b: np.ndarray, clearance: float = 0.0) -> bool:
    """Whether two convex polygons (P, 2), (Q, 2) come closer than ``clearance`` along every
    edge normal (separating-axis test; clearance > 0 keeps a gap)."""
    normals = []
    for poly in (a, b):
        edges = np.roll(poly, -1, axis=0) - poly
        normals.append(np.stack([edges[:, 1], -edges[:, 0]], axis=1))
    axes = np.concatenate(normals)
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    pa, pb = a @ axes.T, b @ axes.T  # (P, A), (Q, A)
    gap = np.maximum(pb.min(0) - pa.max(0), pa.min(0) - pb.max(0))
    return bool(np.all(gap < clearance))


def look_at(eye: np.ndarray, target: np.ndarray, up=(0.0, 0.0, 1.0)) -> np.ndarray:
    """(4, 4) T_cam_world of an OpenCV camera at ``eye`` looking at ``target``, image rows
    pointing down the world's ``up``."""
    z = target - eye
    z = z / np.linalg.norm(z)
    x = np.cross(z, np.asarray(up, dtype=np.float64))
    if np.linalg.norm(x) < 1e-9:
        raise ValueError("camera looks straight along the up vector")
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    R = np.stack([x, y, z])  # rows: camera axes in world coordinates
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = -R @ eye
    return T


@dataclass(frozen=True)
class Placement:
    """Objects on the table: indices into the object list and their model-to-world poses."""

    objects: tuple[int, ...]
    T_world_obj: tuple[np.ndarray, ...]


def place_objects(
    rng: np.random.Generator,
    objects: list[SceneObject],
    candidates: list[int],
    count: int,
    radius: float = 0.15,
    clearance: float = 0.003,
    tries: int = 60,
) -> Placement:
    """Drop ``count`` distinct objects from ``candidates`` in random stable poses, yaws and
    positions within ``radius`` of the table centre (widening to 2 x radius for an object that
    finds no room), footprints at least ``clearance`` apart (so that no two objects
    interpenetrate). Objects that find no room are replaced by others;
    fewer than ``count`` are returned only when the candidates run out."""
    order = list(rng.permutation(candidates))
    placed: list[int] = []
    poses: list[np.ndarray] = []
    shadows: list[tuple[np.ndarray, np.ndarray, float]] = []  # polygon, centre, radius
    while order and len(placed) < count:
        k = int(order.pop())
        obj = objects[k]
        for attempt in range(tries):
            s = rng.choice(len(obj.stable_probabilities), p=obj.stable_probabilities)
            # the area searched grows with the failed tries, up to twice the radius
            reach = radius * (1.0 + attempt / tries)
            r, phi = reach * np.sqrt(rng.uniform()), rng.uniform(0, 2 * np.pi)
            centre = np.array([r * np.cos(phi), r * np.sin(phi)])
            T = yaw_matrix(rng.uniform(0, 2 * np.pi), *centre)
            shadow = obj.footprints[s] @ T[:2, :2].T + centre
            rad = obj.radii[s]
            if not any(
                np.linalg.norm(centre - c) < rad + rc + clearance
                and polygons_overlap(shadow, other, clearance)
                for other, c, rc in shadows
            ):
                placed.append(k)
                poses.append(T @ obj.stable_poses[s])
                shadows.append((shadow, centre, rad))
                break
    return Placement(tuple(placed), tuple(poses))


def sample_camera(
    rng: np.random.Generator,
    target: np.ndarray,
    distance: tuple[float, float] = (0.5, 1.3),
    elevation_deg: tuple[float, float] = (20.0, 80.0),
    jitter: float = 0.03,
) -> np.ndarray:
    """(4, 4) T_cam_world on the upper hemisphere around ``target``: distance and elevation
    uniform in the given ranges, any azimuth, looking at the target (jittered)."""
    d = rng.uniform(*distance)
    elev = np.deg2rad(rng.uniform(*elevation_deg))
    azim = rng.uniform(0, 2 * np.pi)
    look = target + rng.uniform(-jitter, jitter, 3) * [1, 1, 0.5]
    eye = look + d * np.array(
        [np.cos(elev) * np.cos(azim), np.cos(elev) * np.sin(azim), np.sin(elev)]
    )
    return look_at(eye, look)
