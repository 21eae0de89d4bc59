"""ycb_tools.registry: class ids, cameras, symmetric lists, STL translations, symmetries."""

from __future__ import annotations

import json
from importlib import resources

import numpy as np
import pytest
from scipy.spatial import cKDTree
from scipy.spatial.distance import pdist
from scipy.spatial.transform import Rotation

from ycb_tools import registry

# The symmetry checks implement reflection and rotation here with plain numpy / scipy so that
# they do not depend on the project's geometry code.
NO_SYMMETRY = ("011_banana", "035_power_drill", "037_scissors")
CONTINUOUS_ANGLES_DEG = (37.0, 60.0, 120.0, 180.0)
TILT_DEG = 10.0


# ---------------------------------------------------------------- ids, cameras, lists


def test_class_ids_round_trip():
    assert registry.NUM_CLASSES == len(registry.CLASS_NAMES) == 21
    for i in range(1, 22):
        assert registry.class_id(registry.class_name(i)) == i
    for name in registry.CLASS_NAMES:
        assert registry.class_name(registry.class_id(name)) == name
    assert registry.class_name(1) == "002_master_chef_can"
    assert registry.class_name(13) == "024_bowl"
    assert registry.class_name(21) == "061_foam_brick"


@pytest.mark.parametrize("bad", [0, -1, 22, 100])
def test_bad_class_ids_raise(bad):
    with pytest.raises(ValueError, match="outside 1..21"):
        registry.class_name(bad)


@pytest.mark.parametrize("bad", ["001_chips_can", "bowl", "", "024_Bowl"])
def test_bad_class_names_raise(bad):
    with pytest.raises(ValueError, match="unknown"):
        registry.class_id(bad)
    with pytest.raises(ValueError, match="unknown"):
        registry.symmetries(bad)


def test_asus_uw_intrinsics():
    K = registry.CAMERAS["asus-uw"].K
    np.testing.assert_array_equal(
        K, [[1066.778, 0.0, 312.9869], [0.0, 1067.487, 241.3109], [0.0, 0.0, 1.0]]
    )


def test_asus_cmu_intrinsics():
    K = registry.CAMERAS["asus-cmu"].K
    np.testing.assert_array_equal(
        K, [[1077.836, 0.0, 323.7872], [0.0, 1078.189, 279.6921], [0.0, 0.0, 1.0]]
    )


def test_default_camera_is_asus_uw():
    assert registry.DEFAULT_CAMERA is registry.CAMERAS["asus-uw"]


@pytest.mark.parametrize(
    ("video", "camera"), [(0, "asus-uw"), (59, "asus-uw"), (60, "asus-cmu"), (91, "asus-cmu")]
)
def test_camera_for_video(video: int, camera: str):
    assert registry.camera_for_video(video).name == camera


@pytest.mark.parametrize("bad", [-1, 92])
def test_camera_for_unknown_video_raises(bad: int):
    with pytest.raises(ValueError):
        registry.camera_for_video(bad)


def test_camera_intrinsics_match_dataset_files(ycb_sample_root):
    for name, camera in registry.CAMERAS.items():
        rig = json.loads((ycb_sample_root / "cameras" / f"{name}.json").read_text())
        model = rig["rig"]["camera"][0]["camera_model"]  # camera 1: the colour camera
        fu, fv, u0, v0 = model["params"][:4]
        assert (camera.fx, camera.fy, camera.cx, camera.cy) == (fu, fv, u0, v0)
        assert (camera.width, camera.height) == (model["width"], model["height"])


def test_posecnn_symmetric_list():
    posecnn = registry.symmetric_class_list("posecnn")
    assert posecnn.class_ids == (13, 16, 19, 20, 21)
    assert posecnn.names == (
        "024_bowl",
        "036_wood_block",
        "051_large_clamp",
        "052_extra_large_clamp",
        "061_foam_brick",
    )


def test_bop_symmetric_list():
    bop = registry.symmetric_class_list("bop")
    assert bop.class_ids == (1, 13, 14, 16, 18, 19, 20, 21)
    assert "025_mug" in bop.names and "040_large_marker" in bop.names


def test_symmetric_list_membership_and_index_base():
    posecnn, bop = registry.symmetric_class_list("posecnn"), registry.symmetric_class_list("bop")
    assert 13 in posecnn and 12 not in posecnn
    assert posecnn.index_base == bop.index_base == 1


def test_default_symmetric_list_is_posecnn():
    assert registry.symmetric_class_list() is registry.symmetric_class_list("posecnn")


def test_unknown_symmetric_list_raises():
    with pytest.raises(ValueError, match="unknown symmetric-class list"):
        registry.symmetric_class_list("densefusion")


# ---------------------------------------------------------------- STL translations


def test_registry_translations_match_reference(shared_data):
    path = shared_data / "mesh_alignment" / "stl_to_ycbv_translation.json"
    if not path.exists():
        pytest.skip(f"{path} not found")
    reference = json.loads(path.read_text())["objects"]
    for i, name in enumerate(registry.CLASS_NAMES, start=1):
        t = registry.stl_to_model_translation(name)
        np.testing.assert_array_equal(registry.stl_to_model_translation(i), t)
        ref = np.asarray(reference[name]["t_stl_to_ycbv_m"])
        assert np.linalg.norm(t - ref) < 1e-3, f"{name}: {np.linalg.norm(t - ref) * 1e3} mm"


def test_translation_of_an_object_outside_ycb_video_raises():
    with pytest.raises(ValueError, match="no STL translation for '012_strawberry'"):
        registry.stl_to_model_translation("012_strawberry")


def test_translation_of_class_id_22_raises():
    with pytest.raises(ValueError):
        registry.stl_to_model_translation(22)


def test_translation_is_a_copy():
    t = registry.stl_to_model_translation("024_bowl")
    t[:] = 0.0
    assert np.abs(registry.stl_to_model_translation("024_bowl")).max() > 0


def test_packaged_translation_table_is_complete():
    path = resources.files("ycb_tools") / "tables" / "stl_to_ycbv_translation.json"
    table = json.loads(path.read_text())
    assert set(table["objects"]) == set(registry.CLASS_NAMES)
    for entry in table["objects"].values():
        assert len(entry["t_m"]) == 3
        assert 0.0 <= entry["median_mm"] <= entry["p95_mm"] < 1.0


# ---------------------------------------------------------------- the symmetry table


@pytest.mark.parametrize(("class_id", "name"), list(enumerate(registry.CLASS_NAMES, start=1)))
def test_symmetry_table_entry_is_well_formed(class_id: int, name: str):
    s = registry.symmetries(name)
    assert registry.symmetries(class_id) is s
    assert s.reflection_points.shape == s.reflection_normals.shape == (s.num_reflections, 3)
    assert s.rotation_points.shape == s.rotation_axes.shape == (s.num_rotations, 3)
    assert s.rotation_orders.shape == (s.num_rotations,)
    assert s.num_reflections <= registry.MAX_REFLECTIONS
    assert s.num_rotations <= registry.MAX_ROTATIONS
    for v in (*s.reflection_normals, *s.rotation_axes):
        assert np.linalg.norm(v) == pytest.approx(1.0, abs=1e-12)
    for order in s.rotation_orders:
        assert order == 0 or order >= 2


@pytest.mark.parametrize("name", registry.CLASS_NAMES)
def test_symmetry_table_has_symmetries_unless_none_expected(name: str):
    s = registry.symmetries(name)
    if name in NO_SYMMETRY:
        assert s.num_reflections == s.num_rotations == 0
    else:
        assert s.num_reflections + s.num_rotations > 0


def test_rotation_symmetries_are_the_continuous_axes():
    with_axis = {n for n in registry.CLASS_NAMES if registry.symmetries(n).num_rotations}
    assert with_axis == {
        "002_master_chef_can",
        "005_tomato_soup_can",
        "007_tuna_fish_can",
        "024_bowl",
        "040_large_marker",
    }
    for name in with_axis:
        assert registry.symmetries(name).rotation_orders.tolist() == [0]


def _reference(shared_data) -> dict[str, tuple[np.ndarray, list, list]]:
    """symmetries.txt: per class (in id order) centre, 3 reflection normals, 1 axis."""
    path = shared_data / "symmetry_reference" / "symmetries.txt"
    if not path.exists():
        pytest.skip(f"symmetry reference not found at {path}")
    rows = [[float(x) for x in line.split()] for line in path.read_text().splitlines()]
    rows = [r for r in rows if r]
    assert len(rows) == 5 * registry.NUM_CLASSES
    out = {}
    for i, name in enumerate(registry.CLASS_NAMES):
        block = np.asarray(rows[5 * i : 5 * i + 5])
        normals = [v / np.linalg.norm(v) for v in block[1:4] if np.linalg.norm(v) > 0]
        axes = [v / np.linalg.norm(v) for v in block[4:] if np.linalg.norm(v) > 0]
        out[name] = (block[0], normals, axes)
    return out


def _angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    """Angle between two lines (sign-agnostic: n and -n are the same plane)."""
    return float(np.degrees(np.arccos(np.clip(abs(a @ b), 0.0, 1.0))))


@pytest.mark.parametrize("name", registry.CLASS_NAMES)
def test_symmetry_table_agrees_with_reference(shared_data, name):
    centre, ref_normals, ref_axes = _reference(shared_data)[name]
    s = registry.symmetries(name)
    if name in NO_SYMMETRY:
        # the file lists one plane for each; SymmetryNet (and the registry) leave them out
        assert len(ref_normals) == 1 and not ref_axes
        assert s.num_reflections == s.num_rotations == 0
        return
    assert s.num_reflections == len(ref_normals)
    assert s.num_rotations == len(ref_axes)
    for ours, ref in zip(s.reflection_normals, ref_normals, strict=True):
        assert _angle_deg(ours, ref) <= 2.0
    for ours, ref in zip(s.rotation_axes, ref_axes, strict=True):
        assert _angle_deg(ours, ref) <= 2.0
    # refined planes and axes stay close to the annotated centre
    for p, n in zip(s.reflection_points, s.reflection_normals, strict=True):
        assert abs((centre - p) @ n) < 0.02
    for p, a in zip(s.rotation_points, s.rotation_axes, strict=True):
        assert np.linalg.norm(np.cross(centre - p, a)) < 0.005


def _reflect(points, point, normal):
    return points - 2.0 * ((points - point) @ normal)[:, None] * normal


def _rotate(points, point, axis, deg):
    return Rotation.from_rotvec(np.radians(deg) * axis).apply(points - point) + point


def _tilted(v: np.ndarray, about: np.ndarray, deg: float = TILT_DEG) -> np.ndarray:
    return Rotation.from_rotvec(np.radians(deg) * about).apply(v)


def _perpendiculars(v: np.ndarray, points: np.ndarray, count: int = 6) -> list[np.ndarray]:
    """Unit directions perpendicular to v: first the one about which a tilt of v moves the
    points most (perpendicular to the points' longest extent across v), then ``count``
    evenly spread ones."""
    x = points - points.mean(axis=0)
    x = x - np.outer(x @ v, v)
    _, vecs = np.linalg.eigh(x.T @ x)  # ascending: ~v, shortest, longest extent across v
    e1 = vecs[:, 1] - (vecs[:, 1] @ v) * v
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(v, e1)
    spread = [np.cos(a) * e1 + np.sin(a) * e2 for a in np.linspace(0, np.pi, count, False)]
    return [e1, *spread]


@pytest.fixture(scope="module")
def model_points(ycb_sample_root):
    def load(name):
        path = ycb_sample_root / "models" / name / "points.xyz"
        if not path.exists():
            pytest.skip(f"{path} not found")
        return np.loadtxt(path, dtype=np.float64)

    return load


@pytest.mark.parametrize("name", [n for n in registry.CLASS_NAMES if n not in NO_SYMMETRY])
def test_symmetries_map_points_onto_themselves(model_points, name):
    """Each symmetry maps points.xyz onto itself (mean NN residual <= 5% of the diameter);
    the same plane/axis tilted by 10 degrees through its point is clearly worse: at least
    1.75x tilted about the most sensitive perpendicular, and 1.25x about every one."""
    table = json.loads(
        (resources.files("ycb_tools") / "tables" / "ycbv_symmetries.json").read_text()
    )["objects"][name]
    points = model_points(name)
    tree = cKDTree(points)
    diameter = pdist(points).max()

    def residual(moved):
        return tree.query(moved)[0].mean()

    s = registry.symmetries(name)
    for i, (p, n) in enumerate(zip(s.reflection_points, s.reflection_normals, strict=True)):
        res = residual(_reflect(points, p, n))
        assert res <= 0.05 * diameter, f"{name} plane {i}: {res * 1e3:.2f} mm"
        assert res * 1e3 == pytest.approx(table["reflections"][i]["residual_mm"], abs=0.01)
        worst, *others = [
            residual(_reflect(points, p, _tilted(n, u))) for u in _perpendiculars(n, points)
        ]
        assert worst >= 1.75 * res, f"{name} plane {i}: tilted {worst / res:.2f}x"
        assert min(others) >= 1.25 * res, f"{name} plane {i}: tilted {min(others) / res:.2f}x"

    for i, (p, a, order) in enumerate(
        zip(s.rotation_points, s.rotation_axes, s.rotation_orders, strict=True)
    ):
        if order == 0:  # the table's residual: the mean over 30, 60, ..., 180 degrees
            recorded = np.mean([residual(_rotate(points, p, a, d)) for d in range(30, 181, 30)])
            assert recorded * 1e3 == pytest.approx(table["rotations"][i]["residual_mm"], abs=0.01)
        angles = (
            CONTINUOUS_ANGLES_DEG if order == 0 else [360.0 * k / order for k in range(1, order)]
        )
        for deg in angles:
            res = residual(_rotate(points, p, a, deg))
            assert res <= 0.05 * diameter, f"{name} axis {i} at {deg} deg: {res * 1e3:.2f} mm"
            if deg < 60.0:  # small angles hardly move the points whatever the axis
                continue
            worst, *others = [
                residual(_rotate(points, p, _tilted(a, u), deg)) for u in _perpendiculars(a, points)
            ]
            assert worst >= 1.75 * res, f"{name} axis {i} at {deg} deg: {worst / res:.2f}x"
            assert min(others) >= 1.25 * res, f"{name} axis {i} at {deg}: {min(others) / res:.2f}x"


def test_symmetry_to_camera_maps_consistently():
    """Applying a symmetry in the model frame and then the pose equals applying the pose and
    then the symmetry carried into the camera frame by ``to_camera``."""
    rng = np.random.default_rng(0)
    for name in registry.CLASS_NAMES:
        s = registry.symmetries(name)
        R = Rotation.random(random_state=rng).as_matrix()
        t = rng.normal(scale=0.5, size=3)
        c = s.to_camera(R, t)
        assert c.num_reflections == s.num_reflections and c.num_rotations == s.num_rotations
        np.testing.assert_array_equal(c.rotation_orders, s.rotation_orders)
        x = rng.normal(scale=0.1, size=(50, 3))
        x_cam = x @ R.T + t
        for k in range(s.num_reflections):
            model_then_pose = _reflect(x, s.reflection_points[k], s.reflection_normals[k]) @ R.T + t
            cam = _reflect(x_cam, c.reflection_points[k], c.reflection_normals[k])
            np.testing.assert_allclose(cam, model_then_pose, atol=1e-12)
            assert np.linalg.norm(c.reflection_normals[k]) == pytest.approx(1.0)
        for k in range(s.num_rotations):
            for deg in (45.0, 180.0):
                model_then_pose = (
                    _rotate(x, s.rotation_points[k], s.rotation_axes[k], deg) @ R.T + t
                )
                cam = _rotate(x_cam, c.rotation_points[k], c.rotation_axes[k], deg)
                np.testing.assert_allclose(cam, model_then_pose, atol=1e-12)
