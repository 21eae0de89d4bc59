"""Clutter around a tabletop scene: distractor shapes on the table and walls behind it (pure
geometry, no rendering and no files). Both are background (label 0): they only hide, frame
and light the objects as a room would.

Conventions (as in :mod:`ycb_tools.scene`): metres; the table frame ("world") has z up and the
table top at z = 0; poses are 4x4 matrices on column vectors; ``T_cam_world`` maps world points
into the OpenCV camera.
"""

from __future__ import annotations

import functools

import numpy as np

__all__ = [
    "DISTRACTOR_SHAPES",
    "distractor_meshes",
    "place_distractors",
    "wall_mesh",
    "wall_pose",
]

DISTRACTOR_SHAPES = ("box", "cylinder", "sphere", "cone")
"""The distractors' shapes, each a unit mesh scaled per placement."""


def _cylinder(sections: int, top_radius: float) -> tuple[np.ndarray, np.ndarray]:
    """A closed, outward-wound cylinder (or cone, top_radius 0) of radius 0.5 at the base,
    z from 0 to 1."""
    angles = np.linspace(0, 2 * np.pi, sections, endpoint=False)
    ring = np.stack([np.cos(angles), np.sin(angles)], axis=1) * 0.5
    bottom = np.hstack([ring, np.zeros((sections, 1))])
    top = np.hstack([ring * max(top_radius, 1e-3) / 0.5, np.ones((sections, 1))])
    vertices = np.vstack([bottom, top, [[0, 0, 0], [0, 0, 1]]])
    i = np.arange(sections)
    j = (i + 1) % sections
    cb, ct = 2 * sections, 2 * sections + 1
    faces = np.concatenate(
        [
            np.stack([i, j, sections + j], 1),
            np.stack([i, sections + j, sections + i], 1),
            np.stack([np.full(sections, cb), j, i], 1),
            np.stack([np.full(sections, ct), sections + i, sections + j], 1),
        ]
    )
    return vertices, faces


def _box() -> tuple[np.ndarray, np.ndarray]:
    """A closed, outward-wound unit cube, x and y in [-0.5, 0.5], z in [0, 1]."""
    v = np.array(
        [[x, y, z] for z in (0.0, 1.0) for y in (-0.5, 0.5) for x in (-0.5, 0.5)], dtype=np.float64
    )
    faces = np.array(
        [
            [0, 2, 1], [1, 2, 3], [4, 5, 6], [5, 7, 6],  # bottom, top
            [0, 1, 4], [1, 5, 4], [2, 6, 3], [3, 6, 7],  # y = -0.5, y = +0.5
            [0, 4, 2], [2, 4, 6], [1, 3, 5], [3, 7, 5],  # x = -0.5, x = +0.5
        ]
    )  # fmt: skip
    return v, faces


def _sphere(subdivisions: int = 2) -> tuple[np.ndarray, np.ndarray]:
    """A closed, outward-wound sphere of diameter 1 resting on z = 0."""
    import trimesh

    s = trimesh.creation.icosphere(subdivisions=subdivisions, radius=0.5)
    return np.asarray(s.vertices) + [0, 0, 0.5], np.asarray(s.faces, dtype=np.int64)


def _frozen(mesh: tuple[np.ndarray, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    for a in mesh:
        a.setflags(write=False)  # shared by every caller (cached)
    return mesh


@functools.cache
def distractor_meshes() -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Shape name -> (V, 3) vertices and (F, 3) faces of a unit shape standing on z = 0,
    about 1 across, closed and outward-wound; made once per process, read-only."""
    return {
        "box": _frozen(_box()),
        "cylinder": _frozen(_cylinder(32, 0.5)),
        "sphere": _frozen(_sphere()),
        "cone": _frozen(_cylinder(32, 0.0)),
    }


def place_distractors(
    rng: np.random.Generator,
    count: int,
    avoid: list[np.ndarray],
    outer: float = 0.45,
    clearance: float = 0.02,
    tries: int = 20,
) -> list[tuple[str, np.ndarray]]:
    """Up to ``count`` distractors standing on the table within ``outer`` metres of its
    centre, each at least ``clearance`` from the objects' footprints ``avoid`` and from each
    other: a random shape 3-20 cm across and 3-25 cm tall at a random yaw. A distractor that
    finds no room in ``tries`` draws is left out.

    Args:
        avoid: (P, 2) table-plane points of each object's footprint (e.g. its hull's shadow).

    Returns:
        (shape name, (4, 4) unit-shape-to-world transform with the scale) per distractor.
    """
    taken = [np.asarray(p, dtype=np.float64).reshape(-1, 2) for p in avoid]
    placed = []
    for _ in range(count):
        shape = DISTRACTOR_SHAPES[int(rng.integers(len(DISTRACTOR_SHAPES)))]
        size = rng.uniform(0.03, 0.2, 2)
        height = rng.uniform(0.03, 0.25) if shape != "sphere" else size[0]
        if shape != "box":
            size[1] = size[0]
        radius = float(np.hypot(*size)) / 2
        for _ in range(tries):
            r, phi = outer * np.sqrt(rng.uniform()), rng.uniform(0, 2 * np.pi)
            centre = np.array([r * np.cos(phi), r * np.sin(phi)])
            if all(np.linalg.norm(p - centre, axis=1).min() > radius + clearance for p in taken):
                break
        else:
            continue
        yaw = rng.uniform(0, 2 * np.pi)
        c, s = np.cos(yaw), np.sin(yaw)
        T = np.eye(4)
        T[:3, :3] = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]]) @ np.diag([*size, height])
        T[:2, 3] = centre
        # the footprint's corners (a box's, or the circle's bounding points)
        corners = np.array([[-0.5, -0.5], [0.5, -0.5], [0.5, 0.5], [-0.5, 0.5]])
        taken.append(corners @ T[:2, :2].T + centre)
        placed.append((shape, T))
    return placed


@functools.cache
def wall_mesh(width: float = 3.0, height: float = 2.0, cells: int = 12):
    """(V, 3) vertices and (F, 3) faces of a wall: a ``width`` x ``height`` grid in the x-z
    plane, x centred, z from 0 up, facing -y (its front seen from y < 0); cached, read-only."""
    gx = np.linspace(-width / 2, width / 2, cells + 1)
    gz = np.linspace(0, height, cells + 1)
    xx, zz = np.meshgrid(gx, gz)
    vertices = np.stack([xx.ravel(), np.zeros(xx.size), zz.ravel()], axis=1)
    i = np.arange(cells)
    a = (i[:, None] * (cells + 1) + i[None, :]).ravel()
    faces = np.concatenate(
        [np.stack([a, a + cells + 2, a + 1], 1), np.stack([a, a + cells + 1, a + cells + 2], 1)]
    )
    return _frozen((vertices, faces))


def wall_pose(rng: np.random.Generator, T_cam_world: np.ndarray) -> np.ndarray:
    """(4, 4) wall-to-world transform: a wall standing on the table plane 0.4-1.2 m beyond the
    table centre as seen from the camera, facing it, turned by up to 30 degrees."""
    eye = -T_cam_world[:3, :3].T @ T_cam_world[:3, 3]
    away = -eye[:2] / max(float(np.linalg.norm(eye[:2])), 1e-9)  # camera -> centre, on the table
    angle = np.arctan2(away[1], away[0]) + rng.uniform(-np.pi / 6, np.pi / 6)
    distance = rng.uniform(0.4, 1.2)
    # the wall's -y normal faces the camera: its +y axis points away from it
    y = np.array([np.cos(angle), np.sin(angle), 0.0])
    x = np.array([y[1], -y[0], 0.0])
    T = np.eye(4)
    T[:3, :3] = np.stack([x, y, [0, 0, 1]], axis=1)
    T[:3, 3] = y * distance
    return T
