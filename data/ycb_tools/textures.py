"""The textured object models of a YCB-Video ``models/`` folder: ``NAME/textured_simple.obj``
(or ``textured.obj``) with its per-vertex UVs, and ``NAME/texture_map.png``, read and checked
before anything is rendered.

What a textured model gives the renderer (:class:`TexturedModel`): the OBJ's vertices as
stored (split at UV seams, so one position may appear several times), faces, UVs and the
texture image, plus the mesh with the seams welded (one vertex per position), which the
geometry (stable poses, hull, closedness, vertex normals) is computed on.

Checks, each a one-line :class:`ycb_tools.errors.YCBFormatError` naming the file: a missing,
empty or unreadable mesh or texture, a mesh without UVs or with UVs outside [0, 1], and a mesh
that does not lie on the object's ``points.xyz`` (offset from them by more than
:data:`MAX_POINT_OFFSET`, or farther than :data:`MAX_POINT_DISTANCE`; the message says by how
much).

Conventions: metres, the YCB-Video model frame (as stored); UV origin at the texture's
bottom-left (OBJ); images RGB uint8, row 0 at the top.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ycb_tools.errors import YCBFormatError
from ycb_tools.mesh_files import MeshSource, check_mesh

if TYPE_CHECKING:
    import trimesh

logger = logging.getLogger(__name__)

__all__ = [
    "MAX_POINT_DISTANCE",
    "MAX_POINT_OFFSET",
    "MAX_TEXTURE_SIZE",
    "MESH_NAMES",
    "TEXTURE_NAME",
    "TexturedModel",
    "check_points",
    "load_textured",
    "read_texture",
    "textured_sources",
]

MESH_NAMES = ("textured_simple.obj", "textured.obj")
"""The mesh files of a YCB-Video model folder, in the order they are preferred (the simplified
mesh draws several times faster and looks the same at 640 x 480)."""

TEXTURE_NAME = "texture_map.png"

MAX_TEXTURE_SIZE = 1024
"""Textures are shrunk (area-averaged) to at most this many pixels a side: an object covers at
most a few hundred pixels of a 640 x 480 frame, and YCB-Video's own 4096 px atlases would cost
64 MB each on the GPU."""

MAX_POINT_DISTANCE = 0.005
"""Largest median distance (metres) from ``points.xyz`` to the nearest mesh vertex; YCB-Video's
meshes lie 0.4-1.4 mm from their points (the vertex spacing)."""

MAX_POINT_OFFSET = 0.002
"""Largest translation (metres) between a mesh and its ``points.xyz``; YCB-Video's meshes are
0.01-0.16 mm from theirs (a shift along a surface hides in the median distance, not here)."""


@dataclass(frozen=True, eq=False)
class TexturedModel:
    """One textured model, as read.

    Attributes:
        vertices: (V, 3) float64 metres, model frame, as stored (split at UV seams).
        faces: (F, 3) int64 indices into ``vertices``.
        uvs: (V, 2) float64 in [0, 1].
        texture: (H, W, 3) uint8 RGB, at most :data:`MAX_TEXTURE_SIZE` a side.
        welded: the mesh with one vertex per position (``vertices[i] == welded.vertices[
            weld[i]]``), for the geometry.
        weld: (V,) int64 index of each stored vertex in ``welded``.
    """

    vertices: np.ndarray
    faces: np.ndarray
    uvs: np.ndarray
    texture: np.ndarray
    welded: trimesh.Trimesh
    weld: np.ndarray


def _nonempty(path: Path, what: str) -> None:
    if not path.is_file():
        raise YCBFormatError(path, f"{what} is missing")
    if path.stat().st_size == 0:
        raise YCBFormatError(path, f"{what} is empty")


def textured_sources(
    models: str | Path, names: Sequence[str] | None = None, points: str | Path | None = None
) -> list[MeshSource]:
    """The textured models of a YCB-Video ``models/`` folder, checked to exist (not loaded).

    Args:
        models: the folder of ``NAME/`` model folders.
        names: the objects wanted; default every folder holding a mesh of :data:`MESH_NAMES`.
            A wanted object without a model folder is left out (it is drawn untextured); a
            model folder without a mesh, or a mesh without its texture, is an error.
        points: the folder of ``NAME/points.xyz`` the meshes are checked against; default
            ``models`` itself. An object without a points file there is not checked.

    Raises:
        YCBFormatError: a missing folder, a model folder without a mesh, a missing or empty
            mesh or texture (named).
    """
    models = Path(models)
    if not models.is_dir():
        raise YCBFormatError(models, "textured models folder not found")
    points_dir = Path(points) if points is not None else models
    if points is not None and not points_dir.is_dir():
        raise YCBFormatError(points_dir, "points folder not found")
    if names is None:
        folders = sorted(
            p for p in models.iterdir() if p.is_dir() and any((p / m).exists() for m in MESH_NAMES)
        )
        if not folders:
            raise YCBFormatError(models, f"no model folder holds {' or '.join(MESH_NAMES)}")
    else:
        folders = [models / name for name in names if (models / name).is_dir()]
    sources = []
    for folder in folders:
        mesh = next((folder / m for m in MESH_NAMES if (folder / m).exists()), None)
        if mesh is None:
            raise YCBFormatError(folder, f"no textured mesh ({' or '.join(MESH_NAMES)})")
        _nonempty(mesh, "mesh file")
        _nonempty(folder / TEXTURE_NAME, "texture")
        point_file = points_dir / folder.name / "points.xyz"
        sources.append(
            MeshSource(
                folder.name,
                mesh,
                "textured",
                texture=folder / TEXTURE_NAME,
                points=point_file if point_file.is_file() else None,
            )
        )
    return sources


def read_texture(path: str | Path, max_size: int = MAX_TEXTURE_SIZE) -> np.ndarray:
    """(H, W, 3) uint8 RGB of a texture image, shrunk by area averaging to at most ``max_size``
    pixels a side (aspect kept).

    Raises:
        YCBFormatError: unreadable or not an image (named).
    """
    import cv2

    path = Path(path)
    image = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if image is None or image.size == 0:
        raise YCBFormatError(path, "texture is not a readable image")
    h, w = image.shape[:2]
    scale = max_size / max(h, w)
    if scale < 1:
        size = (max(1, round(w * scale)), max(1, round(h * scale)))
        image = cv2.resize(image, size, interpolation=cv2.INTER_AREA)
    return np.ascontiguousarray(image[:, :, ::-1])


def check_points(vertices: np.ndarray, points: np.ndarray, path: Path, points_path: Path) -> float:
    """Check that ``points`` (P, 3) lie on the mesh of ``vertices`` (V, 3): the translation
    that best moves the points onto their nearest vertices (iterated closest points) must be
    under :data:`MAX_POINT_OFFSET` and the median distance left under :data:`MAX_POINT_DISTANCE`.
    Returns that median distance (metres); YCBFormatError naming the mesh ``path`` otherwise,
    with both figures."""
    from scipy.spatial import cKDTree

    tree = cKDTree(vertices)
    offset = np.zeros(3)
    for _ in range(10):
        nearest = vertices[tree.query(points + offset)[1]]
        offset += (nearest - (points + offset)).mean(0)
    before = float(np.median(tree.query(points)[0]))
    after = float(np.median(tree.query(points + offset)[0]))
    shift = float(np.linalg.norm(offset))
    if after > MAX_POINT_DISTANCE or shift > MAX_POINT_OFFSET:
        xyz = ", ".join(f"{v * 1e3:+.1f}" for v in offset)
        raise YCBFormatError(
            path,
            f"mesh does not match {points_path}: its points lie {before * 1e3:.1f} mm (median) "
            f"from the mesh's vertices, the mesh is offset by {shift * 1e3:.1f} mm ({xyz}) from "
            f"them and {after * 1e3:.1f} mm away after that offset; at most "
            f"{MAX_POINT_OFFSET * 1e3:.0f} and {MAX_POINT_DISTANCE * 1e3:.0f} mm expected "
            "(another object, another model frame or other units?)",
        )
    return before


def load_textured(source: MeshSource) -> TexturedModel:
    """Read and check a textured model of :func:`textured_sources`.

    Raises:
        YCBFormatError: the mesh does not load, has no UVs, UVs outside [0, 1], no volume, is
            not metres, or does not match its points; the texture is unreadable (each named).
    """
    import trimesh

    from ycb_tools.reader import read_points_xyz

    if source.kind != "textured" or source.texture is None:
        raise ValueError(f"not a textured model source: {source!r}")
    path = source.path
    try:
        loaded = trimesh.load(path, process=False, force="mesh")
    except Exception as e:
        raise YCBFormatError(path, f"cannot load mesh ({type(e).__name__}: {e})") from None
    mesh = check_mesh(loaded, path)
    uvs = getattr(mesh.visual, "uv", None)
    if uvs is None or len(uvs) != len(mesh.vertices):
        raise YCBFormatError(path, "mesh has no texture coordinates (vt) for its vertices")
    uvs = np.asarray(uvs, dtype=np.float64)
    if not np.isfinite(uvs).all():
        raise YCBFormatError(path, "mesh has non-finite texture coordinates")
    lo, hi = float(uvs.min()), float(uvs.max())
    if lo < 0 or hi > 1:
        raise YCBFormatError(path, f"texture coordinates out of range [0, 1]: {lo:.3f}..{hi:.3f}")
    texture = read_texture(source.texture)
    vertices = np.asarray(mesh.vertices, dtype=np.float64)
    faces = np.asarray(mesh.faces, dtype=np.int64)
    if source.points is not None:
        check_points(vertices, read_points_xyz(source.points), path, source.points)
    unique, weld = np.unique(vertices, axis=0, return_inverse=True)
    weld = weld.reshape(-1).astype(np.int64)
    welded = trimesh.Trimesh(unique, weld[faces], process=False)
    return TexturedModel(vertices, faces, uvs, texture, welded, weld)
