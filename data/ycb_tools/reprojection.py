"""Does a frame's annotation explain its images? The object's mesh, posed with the GT pose and
projected with the frame's K, is compared with the label mask and the sensor depth.

Conventions: metres; camera frame x right, y down, z forward; pose x_cam = R x_model + t;
the mesh is in the object's model frame.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
import trimesh
from trimesh.ray.ray_triangle import RayMeshIntersector

from ycb_tools.camera import pixel_rays, project
from ycb_tools.frame import Frame

_SUBPIXEL_BITS = 4


@dataclass(frozen=True)
class Agreement:
    """How well a posed mesh explains one object of a frame.

    Attributes:
        mask_pixels: pixels labelled with the class.
        inside_fraction: share of those pixels inside the projected mesh silhouette.
        depth_pixels: labelled pixels with sensor depth that were compared (a sample).
        depth_hits: of those, how many rays hit the posed mesh.
        depth_median_abs: median |sensor depth - mesh depth| over the hits, metres.
    """

    mask_pixels: int
    inside_fraction: float
    depth_pixels: int
    depth_hits: int
    depth_median_abs: float


def silhouette(vertices_cam: np.ndarray, faces: np.ndarray, K: np.ndarray, shape) -> np.ndarray:
    """(H, W) bool: pixels covered by the projected triangles of a camera-frame mesh.

    Args:
        vertices_cam: (V, 3) metres, all in front of the camera.
        faces: (F, 3) vertex indices.
        shape: (H, W) of the image.
    """
    uv = project(vertices_cam, K)
    scale = 1 << _SUBPIXEL_BITS
    # cv2 pixel centres are at integers, as in the module's convention.
    tris = np.round(uv[faces] * scale).astype(np.int32)
    mask = np.zeros(shape, np.uint8)
    # One call per triangle: cv2.fillPoly over many overlapping polygons fills by parity, so
    # front and back faces would cancel.
    for tri in tris:
        cv2.fillConvexPoly(mask, tri, 1, lineType=cv2.LINE_8, shift=_SUBPIXEL_BITS)
    return mask.astype(bool)


def ray_depth(mesh_cam: trimesh.Trimesh, rows: np.ndarray, cols: np.ndarray, K: np.ndarray):
    """Depth (camera z, metres) of the first surface hit by the ray of each pixel.

    Returns:
        (N,) float64, NaN where the ray misses the mesh.
    """
    directions = pixel_rays(rows, cols, K)
    origins = np.zeros_like(directions)
    locations, index_ray, _ = RayMeshIntersector(mesh_cam).intersects_location(
        origins, directions, multiple_hits=False
    )
    z = np.full(len(rows), np.nan)
    z[index_ray] = locations[:, 2]
    return z


def agreement(
    frame: Frame,
    class_id: int,
    mesh_model: trimesh.Trimesh,
    max_depth_pixels: int = 2000,
    seed: int = 0,
) -> Agreement:
    """Compare one object's label mask and depth with its mesh under the frame's GT pose."""
    R, t = frame.R(class_id), frame.t(class_id)
    mesh_cam = trimesh.Trimesh(mesh_model.vertices @ R.T + t, mesh_model.faces, process=False)
    mask = frame.mask(class_id)
    inside = silhouette(mesh_cam.vertices, mesh_cam.faces, frame.K, frame.shape)
    n_mask = int(mask.sum())
    inside_fraction = float((mask & inside).sum() / n_mask) if n_mask else float("nan")

    rows, cols = np.nonzero(mask & (frame.depth > 0))
    if len(rows) > max_depth_pixels:
        keep = np.random.default_rng(seed).choice(len(rows), max_depth_pixels, replace=False)
        rows, cols = rows[keep], cols[keep]
    z = ray_depth(mesh_cam, rows, cols, frame.K)
    hit = np.isfinite(z)
    diff = np.abs(frame.depth[rows, cols][hit].astype(np.float64) - z[hit])
    return Agreement(
        mask_pixels=n_mask,
        inside_fraction=inside_fraction,
        depth_pixels=len(rows),
        depth_hits=int(hit.sum()),
        depth_median_abs=float(np.median(diff)) if hit.any() else float("nan"),
    )
