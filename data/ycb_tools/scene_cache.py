"""What rendering derives from each mesh (its arrays, vertex normals and closedness, stable
poses, footprints, convex hull, model points), computed once and kept in a cache folder: the
start-up of a run otherwise spends seconds loading meshes and estimating stable poses.

A cache entry is keyed by the SHA-256 of the mesh file's bytes (a :class:`MeshSource`) or of
the mesh's vertices and faces (a trimesh), together with the versions of the code computing it
(this module's, trimesh's, scipy's and numpy's): a changed mesh or library computes anew, and
a hit holds exactly the arrays the computation gives (float64, stored losslessly), so the
frames rendered are the same bytes either way. Files are written atomically; an unreadable
or unwritable cache only costs the computation.

Conventions: metres, model frame; the transforms and footprints of
:class:`ycb_tools.scene.SceneObject`.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import io
import logging
import os
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any, Union

import numpy as np

from ycb_tools import registry
from ycb_tools.errors import YCBFormatError
from ycb_tools.files import write_bytes_atomic
from ycb_tools.mesh_files import MeshSource, load_source
from ycb_tools.scene import MeshArrays, SceneObject
from ycb_tools.textures import MAX_TEXTURE_SIZE

if TYPE_CHECKING:
    import trimesh

logger = logging.getLogger(__name__)

GEOMETRY_VERSION = 1
"""Bump when anything cached here is computed differently."""

CACHE_ENV = "YCB_TOOLS_CACHE"
"""Environment variable naming the cache folder; "off" disables the cache."""

Mesh = Union["trimesh.Trimesh", MeshSource]
"""A mesh given as a loaded trimesh or as the file to load."""


def default_cache_dir() -> Path | None:
    """``$YCB_TOOLS_CACHE`` (None when "off"), else ``$XDG_CACHE_HOME`` or ``~/.cache``, then
    ``densefusion-sym/scene``."""
    env = os.environ.get(CACHE_ENV)
    if env:
        return None if env == "off" else Path(env)
    base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(base) / "densefusion-sym" / "scene"


@functools.cache
def _versions() -> str:
    import importlib.metadata as md

    def version(pkg: str) -> str:
        try:
            return md.version(pkg)
        except md.PackageNotFoundError:
            return "-"

    return f"{GEOMETRY_VERSION} trimesh {version('trimesh')} scipy {version('scipy')} " + (
        f"numpy {np.__version__}"
    )


def mesh_key(mesh: Mesh) -> str:
    """Hex SHA-256 of a source's kind, name, model-frame translation and file bytes, or of a
    trimesh's (V, 3) float64 vertices and (F, 3) int64 faces; with the code's versions."""
    h = hashlib.sha256(_versions().encode())
    if isinstance(mesh, MeshSource):
        h.update(f"{mesh.kind} {mesh.name}\n".encode())
        if mesh.kind == "ycb":
            h.update(registry.stl_to_model_translation(mesh.name).astype(np.float64).tobytes())
        # a textured model is also keyed by its texture and the points it is checked against
        extra = [p for p in (mesh.texture, mesh.points) if p is not None]
        for path in (mesh.path, *extra):
            try:
                h.update(path.read_bytes())
            except OSError as e:
                raise YCBFormatError(path, f"cannot read file ({e.strerror or e})") from None
        if mesh.kind == "textured":
            h.update(f"textured {MAX_TEXTURE_SIZE} {mesh.points is not None}\n".encode())
        return h.hexdigest()
    for array, dtype in ((mesh.vertices, np.float64), (mesh.faces, np.int64)):
        a = np.ascontiguousarray(array, dtype=dtype)
        h.update(str(a.shape).encode())
        h.update(a.tobytes())
    return h.hexdigest()


def prepare(name: str, class_id: int, mesh: Mesh) -> SceneObject:
    """The :class:`SceneObject` of a mesh (loaded first when a source), its mesh as
    :class:`MeshArrays` with the renderer's vertex normals and closedness."""
    from ycb_tools.render import is_closed_outward, vertex_normals
    from ycb_tools.scene import scene_object

    if isinstance(mesh, MeshSource) and mesh.kind == "textured":
        return _prepare_textured(name, class_id, mesh)
    loaded = load_source(mesh) if isinstance(mesh, MeshSource) else mesh
    obj = scene_object(name, class_id, loaded)
    v = np.asarray(loaded.vertices, dtype=np.float64)
    f = np.asarray(loaded.faces, dtype=np.int64)
    arrays = MeshArrays(v.copy(), f.copy(), vertex_normals(v, f), is_closed_outward(v, f))
    return dataclasses.replace(obj, mesh=arrays)


def _prepare_textured(name: str, class_id: int, source: MeshSource) -> SceneObject:
    """:func:`prepare` of a textured model: the geometry of its welded mesh, the stored
    (seam-split) vertices with their UVs and texture for drawing, each with the normal of its
    welded vertex (so that seams do not show in the shading)."""
    from ycb_tools.render import is_closed_outward, vertex_normals
    from ycb_tools.scene import scene_object
    from ycb_tools.textures import load_textured

    model = load_textured(source)
    obj = scene_object(name, class_id, model.welded)
    wv = np.asarray(model.welded.vertices, dtype=np.float64)
    wf = np.asarray(model.welded.faces, dtype=np.int64)
    normals = vertex_normals(wv, wf)[model.weld]
    arrays = MeshArrays(
        model.vertices, model.faces, normals, is_closed_outward(wv, wf), model.uvs, model.texture
    )
    return dataclasses.replace(obj, mesh=arrays)


def to_npz(obj: SceneObject) -> bytes:
    """A prepared object (its mesh :class:`MeshArrays` with normals) as ``.npz`` bytes."""
    mesh = obj.mesh
    assert isinstance(mesh, MeshArrays) and mesh.normals is not None and mesh.closed is not None
    buf = io.BytesIO()
    textured: dict[str, Any] = {}
    if mesh.uvs is not None and mesh.texture is not None:
        textured = {"uvs": mesh.uvs, "texture": mesh.texture}
    np.savez(
        buf,
        **textured,
        vertices=mesh.vertices,
        faces=mesh.faces,
        normals=mesh.normals,
        closed=np.array(mesh.closed),
        stable_poses=obj.stable_poses,
        stable_probabilities=obj.stable_probabilities,
        footprint_sizes=np.array([len(f) for f in obj.footprints], dtype=np.int64),
        footprints=np.concatenate(obj.footprints),
        radii=obj.radii,
        hull_vertices=obj.hull_vertices,
    )
    return buf.getvalue()


def from_npz(data, name: str, class_id: int) -> SceneObject:
    """The object of :func:`to_npz`'s bytes, loaded (``data``: a path or file object)."""
    with np.load(data, allow_pickle=False) as d:
        uvs, texture = (d["uvs"], d["texture"]) if "uvs" in d.files else (None, None)
        mesh = MeshArrays(d["vertices"], d["faces"], d["normals"], bool(d["closed"]), uvs, texture)
        ends = np.cumsum(d["footprint_sizes"])[:-1]
        footprints = tuple(np.split(d["footprints"], ends))
        return SceneObject(
            name, class_id, mesh, d["stable_poses"], d["stable_probabilities"], footprints,
            d["radii"], d["hull_vertices"],
        )  # fmt: skip


def _read(path: Path, name: str, class_id: int) -> SceneObject | None:
    if not path.is_file():
        return None
    try:
        return from_npz(path, name, class_id)
    except (OSError, ValueError, KeyError) as e:  # a damaged file: computed anew
        logger.warning("scene cache %s unreadable (%s); computing anew", path, e)
        return None


def _write(path: Path, data: bytes) -> None:
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        write_bytes_atomic(path, data)
    except OSError as e:
        logger.warning("scene cache %s not written (%s)", path.parent, e.strerror or e)


def scene_objects(
    items: Sequence[tuple[str, int, Mesh]],
    cache_dir: Path | None,
    map_fn: Callable = map,
) -> tuple[list[SceneObject], list[str | None], int]:
    """The prepared :class:`SceneObject` of each (name, class id, mesh), from ``cache_dir``
    where it holds them (None: no cache), else computed by :func:`prepare` through ``map_fn``
    (e.g. a process pool's ``map``) and stored there.

    Returns:
        The objects in the order of ``items``, their cache keys (None without a cache), and
        how many came from the cache.
    """
    keys: list[str | None] = [mesh_key(mesh) if cache_dir else None for _, _, mesh in items]
    paths = [cache_dir / f"{k}.npz" if cache_dir and k else None for k in keys]
    found = [
        _read(p, name, cid) if p else None for p, (name, cid, _) in zip(paths, items, strict=True)
    ]
    missing = [i for i, obj in enumerate(found) if obj is None]
    if missing:
        computed = list(map_fn(prepare, *zip(*[items[i] for i in missing], strict=True)))
        for i, obj in zip(missing, computed, strict=True):
            found[i] = obj
            path = paths[i]
            if path is not None:
                _write(path, to_npz(obj))
    objects = [obj for obj in found if obj is not None]
    return objects, keys, len(items) - len(missing)


def model_points(
    obj: SceneObject, count: int, seed: int, cache_dir: Path | None, key: str | None
) -> np.ndarray:
    """(count, 3) points sampled on the object's surface (``trimesh.sample.sample_surface``
    with ``seed``), cached under the mesh's ``key`` when both are given."""
    path = cache_dir / f"{key}.points-{count}-{seed}.npy" if cache_dir and key else None
    if path is not None and path.is_file():
        try:
            return np.load(path, allow_pickle=False)
        except (OSError, ValueError) as e:
            logger.warning("scene cache %s unreadable (%s); sampling anew", path, e)
    import trimesh

    mesh = obj.mesh
    tm = trimesh.Trimesh(mesh.vertices, mesh.faces, process=False)
    points, _ = trimesh.sample.sample_surface(tm, count, seed=seed)
    points = np.asarray(points, dtype=np.float64)
    if path is not None:
        buf = io.BytesIO()
        np.save(buf, points)
        _write(path, buf.getvalue())
    return points
