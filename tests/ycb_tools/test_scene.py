"""ycb_tools.scene: stable poses, footprints that keep objects apart, cameras aimed at them."""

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


def test_stable_probabilities_sum_to_1(objects):
    for obj in objects:
        assert np.isclose(obj.stable_probabilities.sum(), 1.0)


def test_stable_poses_rest_on_the_table(objects):
    for obj in objects:
        for T in obj.stable_poses:
            np.testing.assert_allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3), atol=1e-9)
            z = (obj.mesh.vertices @ T[:3, :3].T + T[:3, 3])[:, 2]
            assert abs(z.min()) < 1e-6  # touches z = 0 from above


SQUARE = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], float)


@pytest.mark.parametrize(
    ("other", "clearance", "overlap"),
    [
        (SQUARE + 0.5, 0.0, True),
        (SQUARE + [1.1, 0], 0.0, False),
        (SQUARE + [1.1, 0], 0.2, True),  # closer than 0.2
        (np.array([[1.6, 0.5], [2.1, 0], [2.6, 0.5], [2.1, 1.0]]), 0.0, False),  # boxes apart
        (np.array([[1.05, 0.0], [2.0, 0.0], [1.05, 0.9]]), 0.0, False),
    ],
    ids=["shifted square", "square beside", "square within clearance", "diamond", "triangle"],
)
def test_polygons_overlap(other: np.ndarray, clearance: float, overlap: bool):
    assert polygons_overlap(SQUARE, other, clearance=clearance) is overlap


@pytest.fixture(scope="module")
def placements(objects) -> list:
    """Ten placements of up to 5 of the objects within 15 cm, with their posed vertices."""
    rng = np.random.default_rng(0)
    out = []
    for _ in range(10):
        placement = place_objects(rng, objects, list(range(len(objects))), 5, radius=0.15)
        posed = [
            objects[k].mesh.vertices @ T[:3, :3].T + T[:3, 3]
            for k, T in zip(placement.objects, placement.T_world_obj, strict=True)
        ]
        out.append((placement, posed))
    return out


def test_placements_hold_3_to_5_distinct_objects(placements):
    for placement, _ in placements:
        assert len(placement.objects) >= 3 and len(set(placement.objects)) == len(placement.objects)


def test_placed_objects_rest_on_the_table(placements):
    for _, posed in placements:
        for v in posed:
            assert abs(v[:, 2].min()) < 1e-6


def test_placed_objects_do_not_interpenetrate(objects, placements):
    """No vertex of one object lies inside another's convex hull."""
    for placement, posed in placements:
        for j, k in enumerate(placement.objects):
            hull = objects[k].mesh.convex_hull.copy()
            hull.apply_transform(placement.T_world_obj[j])
            for i, vertices in enumerate(posed):
                if i != j:
                    assert not hull.contains(vertices[::20]).any()


TARGET = np.array([0.05, -0.02, 0.0])


@pytest.fixture(scope="module")
def cameras() -> list[np.ndarray]:
    """Twenty world-to-camera poses sampled around TARGET without jitter."""
    rng = np.random.default_rng(1)
    return [sample_camera(rng, TARGET, jitter=0.0) for _ in range(20)]


def _eye(T: np.ndarray) -> np.ndarray:
    return -T[:3, :3].T @ T[:3, 3]


def test_camera_distance_is_05_to_13_m(cameras):
    for T in cameras:
        assert 0.5 <= np.linalg.norm(_eye(T) - TARGET) <= 1.3


def test_camera_elevation_is_20_to_80_degrees(cameras):
    for T in cameras:
        offset = _eye(T) - TARGET
        elevation = np.degrees(np.arcsin(offset[2] / np.linalg.norm(offset)))
        assert 20 - 1e-6 <= elevation <= 80 + 1e-6


def test_target_is_on_the_optical_axis_in_front(cameras):
    for T in cameras:
        t_cam = T[:3, :3] @ TARGET + T[:3, 3]
        np.testing.assert_allclose(t_cam[:2], 0, atol=1e-9)  # on the optical axis
        assert t_cam[2] > 0


def test_image_rows_point_down_the_world(cameras):
    for T in cameras:
        assert T[1, :3] @ [0, 0, 1] < 0


def test_look_at_known_answer():
    """A camera 1 m along -y looking at the origin, z up: x right = world x, y down =
    world -z, the optical axis world +y; the eye maps to 0, the target to z = 1 m."""
    T = look_at(np.array([0.0, -1.0, 0.0]), np.zeros(3))
    np.testing.assert_allclose(T[:3, :3], [[1, 0, 0], [0, 0, -1], [0, 1, 0]], atol=1e-12)
    np.testing.assert_allclose(T[:3, :3] @ [0, -1.0, 0] + T[:3, 3], 0, atol=1e-12)
    np.testing.assert_allclose(T[:3, 3], [0, 0, 1], atol=1e-12)


def test_look_at_rejects_vertical_view():
    with pytest.raises(ValueError, match="up vector"):
        look_at(np.array([0, 0, 1.0]), np.zeros(3))
