"""Scene geometry: stable poses, footprints that keep objects apart, cameras that look at them."""

from __future__ import annotations

import numpy as np
import pytest

from ycb_tools.meshes import load_model_mesh
from ycb_tools.scene import (
    look_at,
    place_objects,
    polygons_overlap,
    sample_camera,
    scene_object,
)

NAMES = ("003_cracker_box", "006_mustard_bottle", "024_bowl", "040_large_marker", "061_foam_brick")


@pytest.fixture(scope="module")
def objects():
    return [scene_object(n, k + 1, load_model_mesh(n)) for k, n in enumerate(NAMES)]


def test_stable_poses_rest_on_the_table(objects):
    for obj in objects:
        assert np.isclose(obj.stable_probabilities.sum(), 1.0)
        for T in obj.stable_poses:
            np.testing.assert_allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3), atol=1e-9)
            z = (obj.mesh.vertices @ T[:3, :3].T + T[:3, 3])[:, 2]
            assert abs(z.min()) < 1e-6  # touches z = 0 from above


def test_polygons_overlap():
    square = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], float)
    assert polygons_overlap(square, square + 0.5)
    assert not polygons_overlap(square, square + [1.1, 0])
    assert polygons_overlap(square, square + [1.1, 0], clearance=0.2)  # closer than 0.2
    diamond = np.array([[1.6, 0.5], [2.1, 0], [2.6, 0.5], [2.1, 1.0]])
    assert not polygons_overlap(square, diamond)  # bounding boxes apart too
    triangle = np.array([[1.05, 0.0], [2.0, 0.0], [1.05, 0.9]])
    assert not polygons_overlap(square, triangle)


def test_placed_objects_do_not_interpenetrate(objects):
    rng = np.random.default_rng(0)
    for _ in range(10):
        placement = place_objects(rng, objects, list(range(len(objects))), 5, radius=0.15)
        assert len(placement.objects) >= 3 and len(set(placement.objects)) == len(placement.objects)
        posed = [
            objects[k].mesh.vertices @ T[:3, :3].T + T[:3, 3]
            for k, T in zip(placement.objects, placement.T_world_obj, strict=True)
        ]
        for v in posed:
            assert abs(v[:, 2].min()) < 1e-6
        # no vertex of one object lies inside another's convex hull
        for j, k in enumerate(placement.objects):
            hull = objects[k].mesh.convex_hull.copy()
            hull.apply_transform(placement.T_world_obj[j])
            for i, vertices in enumerate(posed):
                if i != j:
                    assert not hull.contains(vertices[::20]).any()


def test_camera_looks_at_target():
    rng = np.random.default_rng(1)
    target = np.array([0.05, -0.02, 0.0])
    for _ in range(20):
        T = sample_camera(rng, target, jitter=0.0)
        eye = -T[:3, :3].T @ T[:3, 3]
        d = np.linalg.norm(eye - target)
        assert 0.5 <= d <= 1.3
        elevation = np.degrees(np.arcsin((eye - target)[2] / d))
        assert 20 - 1e-6 <= elevation <= 80 + 1e-6
        t_cam = T[:3, :3] @ target + T[:3, 3]
        np.testing.assert_allclose(t_cam[:2], 0, atol=1e-9)  # on the optical axis
        assert t_cam[2] > 0
        assert T[1, :3] @ [0, 0, 1] < 0  # image rows point down the world


def test_look_at_rejects_vertical_view():
    with pytest.raises(ValueError, match="up vector"):
        look_at(np.array([0, 0, 1.0]), np.zeros(3))
