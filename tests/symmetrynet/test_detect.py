"""Tests of symmetrynet.detect: known answers on synthetic shapes (sign-agnostic directions), the
registry's table recovered from the 21 YCB-Video ``points.xyz``, partial views, the registry
output format and argument checks."""

from __future__ import annotations

import json
import math
from importlib import resources

import numpy as np
import pytest
import torch
import trimesh
from scipy.spatial import cKDTree
from scipy.spatial.distance import pdist
from scipy.spatial.transform import Rotation as ScipyRotation

from symmetrynet.detect import (
    DetectedSymmetry,
    DetectorConfig,
    detect_symmetries,
    to_registry_entry,
)
from symmetrynet.geometry import Reflection, Rotation, symmetries_from_annotation
from ycb_tools import registry
from ycb_tools.reader import read_points_xyz

ANGLE_TOL_DEG = 3.0


def _angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    """Angle between two lines (sign-agnostic), degrees."""
    cos = abs(float(a @ b)) / (np.linalg.norm(a) * np.linalg.norm(b))
    return math.degrees(math.acos(min(1.0, cos)))


def _direction(s: Reflection | Rotation) -> np.ndarray:
    return s.normal if isinstance(s, Reflection) else s.axis


def _sample(mesh: trimesh.Trimesh, n: int, seed: int, pose_seed: int | None = None):
    """n surface points (area-uniform) of the mesh, posed by a random rigid motion; returns
    (points (n, 3), R, t) with x = R x_mesh + t."""
    points, _ = trimesh.sample.sample_surface(mesh, n, seed=seed)
    if pose_seed is None:
        return np.asarray(points), np.eye(3), np.zeros(3)
    rng = np.random.default_rng(pose_seed)
    R = ScipyRotation.random(random_state=rng).as_matrix()
    t = rng.uniform(-0.3, 0.3, 3)
    return np.asarray(points) @ R.T + t, R, t


def _kinds(found: list[DetectedSymmetry]) -> tuple[list[Reflection], list[Rotation]]:
    planes = [d.symmetry for d in found if d.kind == "reflection"]
    axes = [d.symmetry for d in found if d.kind == "rotation"]
    return planes, axes


def _assert_matches(found: list, expected: list[np.ndarray], what: str) -> None:
    """Each expected direction has exactly one found direction within the tolerance, and
    nothing else was found."""
    assert len(found) == len(expected), f"{what}: found {len(found)}, expected {len(expected)}"
    for e in expected:
        close = [s for s in found if _angle_deg(_direction(s), e) < ANGLE_TOL_DEG]
        assert len(close) == 1, f"{what}: {len(close)} found within {ANGLE_TOL_DEG} deg of {e}"


# ---------------------------------------------------------------------------- synthetic


@pytest.fixture(scope="module")
def box_case():
    """A posed 12 x 8 x 5 cm box: points, R, t and the default detections."""
    points, R, t = _sample(trimesh.creation.box(extents=(0.12, 0.08, 0.05)), 2000, 0, 1)
    return points, R, t, detect_symmetries(points)


@pytest.fixture(scope="module")
def cylinder_case():
    """A posed cylinder, radius 4 cm, height 11 cm: points, R, t and the default detections."""
    mesh = trimesh.creation.cylinder(radius=0.04, height=0.11, sections=128)
    points, R, t = _sample(mesh, 2000, 2, 3)
    return points, R, t, detect_symmetries(points)


def test_box_has_three_planes_and_no_reported_rotation(box_case):
    points, R, t, found = box_case
    planes, axes = _kinds(found)
    _assert_matches(planes, list(R.T), "box planes")
    assert axes == []  # the three order-2 axes are implied by pairs of perpendicular planes
    for p in planes:  # each plane passes through the box centre t
        assert abs((t - p.point) @ p.normal) < 1e-3
    assert all(d.relative_residual < 0.02 for d in found)


def test_box_implied_rotations_are_flagged_when_asked_for():
    points, R, _ = _sample(trimesh.creation.box(extents=(0.12, 0.08, 0.05)), 1500, 0, 1)
    found = detect_symmetries(points, DetectorConfig(report_implied=True))
    planes, axes = _kinds(found)
    _assert_matches(planes, list(R.T), "box planes")
    _assert_matches(axes, list(R.T), "box axes")
    assert all(a.order == 2 for a in axes)
    assert all(d.implied == (d.kind == "rotation") for d in found)
    assert to_registry_entry(found)["rotations"] == []


def test_cylinder_has_a_continuous_axis_and_its_perpendicular_plane(cylinder_case):
    points, R, t, found = cylinder_case
    planes, axes = _kinds(found)
    axis = R[:, 2]
    _assert_matches(axes, [axis], "cylinder axes")
    assert axes[0].order == 0
    assert np.linalg.norm(np.cross(t - axes[0].point, axes[0].axis)) < 1e-3  # through t
    _assert_matches(planes, [axis], "cylinder planes")  # the planes through the axis: implied


def test_bowl_like_shape_has_a_continuous_axis_and_no_plane():
    """An open cone (a surface of revolution without a perpendicular mirror plane)."""
    cone = trimesh.creation.cone(radius=0.05, height=0.06, sections=128)
    keep = np.ones(len(cone.faces), dtype=bool)
    keep[np.abs(cone.face_normals[:, 2] + 1) < 1e-6] = False  # drop the base disc
    cone.update_faces(keep)
    points, R, _ = _sample(cone, 2000, 4, 5)
    planes, axes = _kinds(detect_symmetries(points))
    _assert_matches(axes, [R[:, 2]], "cone axes")
    assert axes[0].order == 0
    assert planes == []


def test_hexagonal_prism_has_an_order_6_axis_and_seven_planes():
    prism = trimesh.creation.cylinder(radius=0.05, height=0.1, sections=6)
    points, R, _ = _sample(prism, 2000, 6, 7)
    found = detect_symmetries(points)
    planes, axes = _kinds(found)
    axis = R[:, 2]
    _assert_matches(axes, [axis], "prism axes")
    assert axes[0].order == 6
    # the plane perpendicular to the axis and six through it, 30 degrees apart
    through = [p for p in planes if _angle_deg(p.normal, axis) > 90 - ANGLE_TOL_DEG]
    assert len(planes) == 7 and len(through) == 6
    azimuths = sorted(
        math.degrees(math.atan2(p.normal @ R[:, 1], p.normal @ R[:, 0])) % 180 for p in through
    )
    assert np.allclose(np.diff(azimuths), 30.0, atol=ANGLE_TOL_DEG)


def test_square_prism_has_an_order_4_axis():
    points, R, _ = _sample(trimesh.creation.box(extents=(0.06, 0.06, 0.12)), 1500, 8, 9)
    planes, axes = _kinds(detect_symmetries(points))
    _assert_matches(axes, [R[:, 2]], "square prism axes")
    assert axes[0].order == 4
    assert len(planes) == 5  # two face planes, two diagonal planes, the perpendicular plane


def test_asymmetric_blob_has_nothing():
    rng = np.random.default_rng(10)
    hull = trimesh.convex.convex_hull(rng.normal(size=(12, 3)) * (0.05, 0.04, 0.03))
    points, _, _ = _sample(hull, 2000, 11)
    assert detect_symmetries(points) == []


@pytest.mark.parametrize("case", ["box_case", "cylinder_case"])
def test_residual_is_the_mean_nearest_neighbour_distance(case, request):
    """The residual is that of the registry's table, computed independently here."""
    points, _, _, found = request.getfixturevalue(case)
    tree = cKDTree(points)
    cfg = DetectorConfig()
    assert found
    diameter = pdist(points).max()
    for d in found:
        s = d.symmetry
        if isinstance(s, Reflection):
            expected = tree.query(s.apply(points))[0].mean()
        else:
            k = s.order
            angles = (
                cfg.continuous_angles_deg
                if k == 0
                else [360.0 * j / k for j in range(1, k // 2 + 1)]
            )
            expected = np.mean(
                [tree.query(s.apply(points, math.radians(a)))[0].mean() for a in angles]
            )
        assert d.residual == pytest.approx(expected, rel=1e-9)
        assert d.relative_residual == pytest.approx(d.residual / diameter, rel=1e-9)


# ---------------------------------------------------------------------------- partial views


def test_partial_box_keeps_the_planes_that_stay_symmetric():
    """The upper half of a box (as a camera sees part of it): the two planes containing the
    cut direction stay symmetric, the third does not."""
    points, R, t = _sample(trimesh.creation.box(extents=(0.12, 0.08, 0.05)), 4000, 14, 15)
    height = (points - t) @ R[:, 2]
    partial = points[height > np.median(height)]
    planes, axes = _kinds(detect_symmetries(partial))
    _assert_matches(planes, [R[:, 0], R[:, 1]], "partial box planes")
    assert axes == []  # its order-2 axis is implied by the two planes


def test_partial_cloud_along_a_random_direction_runs():
    points, _, _ = _sample(trimesh.creation.box(extents=(0.12, 0.08, 0.05)), 2000, 16, 17)
    direction = np.random.default_rng(18).normal(size=3)
    height = points @ direction
    found = detect_symmetries(points[height > np.median(height)])
    assert all(isinstance(d, DetectedSymmetry) for d in found)
    assert all(d.relative_residual <= DetectorConfig().max_relative_residual for d in found)


# ---------------------------------------------------------------------------- registry format


def test_to_registry_entry_has_the_table_schema(cylinder_case):
    points = cylinder_case[0][:1000]  # a random half: enough, and report_implied refines more
    found = detect_symmetries(points, DetectorConfig(report_implied=True))
    assert any(d.implied for d in found)  # planes through the axis, left out of the entry
    entry = to_registry_entry(found)
    assert set(entry) == {"reflections", "rotations"}
    assert [set(r) for r in entry["reflections"]] == [{"point", "normal", "residual_mm"}]
    assert [set(r) for r in entry["rotations"]] == [{"point", "axis", "order", "residual_mm"}]
    rotation = entry["rotations"][0]
    assert rotation["order"] == 0 and isinstance(rotation["order"], int)
    axis = next(d for d in found if d.kind == "rotation" and not d.implied)
    assert rotation["residual_mm"] == pytest.approx(1000 * axis.residual, abs=1e-3)
    assert np.allclose(rotation["axis"], axis.symmetry.axis)
    # the fields are those of the registry's table (which has more: the annotation's history)
    can = _table()["002_master_chef_can"]
    assert set(entry["reflections"][0]) <= set(can["reflections"][0])
    assert set(rotation) <= set(can["rotations"][0])
    assert to_registry_entry([]) == {"reflections": [], "rotations": []}


# ---------------------------------------------------------------------------- arguments


def test_tensor_input_and_determinism(box_case):
    points, _, _, a = box_case
    b = detect_symmetries(torch.tensor(points))
    assert len(a) == len(b) == 3
    for x, y in zip(a, b, strict=True):
        assert np.allclose(x.symmetry.normal, y.symmetry.normal)
        assert x.residual == y.residual


def test_large_cloud_is_subsampled_to_max_points():
    points, R, _ = _sample(trimesh.creation.box(extents=(0.12, 0.08, 0.05)), 20000, 21, 22)
    planes, axes = _kinds(detect_symmetries(points, DetectorConfig(max_points=800)))
    _assert_matches(planes, list(R.T), "subsampled box planes")
    assert axes == []


def test_to_dict_is_the_symmetry_json_with_residuals(box_case):
    d = box_case[3][0]
    out = d.to_dict()
    assert out["type"] == "reflection" and out["implied"] is False
    assert out["residual"] == d.residual and out["relative_residual"] == d.relative_residual
    assert np.allclose(Reflection.from_dict(out).normal, d.symmetry.normal)


@pytest.mark.parametrize(
    ("points", "message"),
    [
        (np.zeros((20, 2)), "shape"),
        (np.zeros(30), "shape"),
        (np.zeros((5, 3)), "at least 10"),
        (np.full((20, 3), np.nan), "finite"),
        (np.zeros((20, 3)), "coincide"),
    ],
)
def test_bad_points_are_rejected(points, message):
    with pytest.raises(ValueError, match=message):
        detect_symmetries(points)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"max_relative_residual": 0.0},
        {"orders": (1, 2)},
        {"orders": ()},
        {"continuous_angles_deg": (0.0,)},
        {"fit_ratio": 0.5},
        {"num_directions": 0},
    ],
)
def test_bad_config_is_rejected(kwargs):
    with pytest.raises(ValueError):
        DetectorConfig(**kwargs)


# ---------------------------------------------------------------------------- YCB-Video models

NO_SYMMETRY = ("011_banana", "035_power_drill", "037_scissors")
MIRROR_SYMMETRIC_SHAPES = ("011_banana", "035_power_drill")
"""The registry gives banana, drill and scissors no symmetry, as SymmetryNet treats them. The
shapes of two of them are mirror symmetric all the same, at the resolution of ``points.xyz``:
the drill's two body shells about its mid-plane, the banana about the plane it curves in.
Each yields that one plane, with a residual, tail and displacement ratio inside the range of
the registry's own symmetries of other objects (drill 1.0 spacings, banana 1.2), so no
threshold that keeps the registry's symmetries can drop them. The scissors give nothing: their
blade plane moves the 4 mm thin cloud too little (residual 19% of the displacement) and their
left-right plane fits at 1.8 spacings, worse than any registry symmetry (at most 1.63)."""
SQUARE_SECTION = "036_wood_block"
"""The wood block's section is square: besides the registry's three planes it has the two
diagonal planes and the order-4 axis, as good as the annotated ones. The registry's format
(SymmetryNet's: at most three planes, one axis) has no room for them."""


@pytest.fixture(scope="module")
def ycb_detections(ycb_sample_root):
    """Detections on all 21 models, computed once (about 1.5 s each)."""
    cache: dict[str, tuple[np.ndarray, list[DetectedSymmetry]]] = {}

    def get(name: str):
        if name not in cache:
            points = read_points_xyz(ycb_sample_root / "models" / name / "points.xyz")
            cache[name] = (points, detect_symmetries(points))
        return cache[name]

    return get


def _table() -> dict:
    path = resources.files("ycb_tools").joinpath("tables", "ycbv_symmetries.json")
    return json.loads(path.read_text())["objects"]


def _principal_axes(points: np.ndarray) -> np.ndarray:
    """(3, 3) rows: the PCA axes, smallest variance first."""
    return np.linalg.eigh(np.cov((points - points.mean(0)).T))[1].T


@pytest.mark.slow
@pytest.mark.parametrize("name", registry.CLASS_NAMES)
def test_ycb_model_recovers_the_registry(name, ycb_detections):
    points, found = ycb_detections(name)
    annotated = symmetries_from_annotation(registry.symmetries(name))
    entry = _table()[name]
    table_residuals_mm = [r["residual_mm"] for r in entry["reflections"] + entry["rotations"]]

    matched: set[int] = set()
    for gt, table_mm in zip(annotated, table_residuals_mm, strict=True):
        same = [
            i
            for i, d in enumerate(found)
            if type(d.symmetry) is type(gt)
            and _angle_deg(_direction(d.symmetry), _direction(gt)) < ANGLE_TOL_DEG
            and getattr(d.symmetry, "order", None) == getattr(gt, "order", None)
        ]
        assert len(same) == 1, f"{name}: {gt} found {len(same)} times in {found}"
        matched.add(same[0])
        # the table's residual, on the same points, refined at least as well (the table's
        # directions were kept within 1.9 degrees of a hand annotation)
        assert found[same[0]].residual * 1000 <= table_mm * 1.01

    extras = [d for i, d in enumerate(found) if i not in matched]
    if name in MIRROR_SYMMETRIC_SHAPES:
        assert len(extras) == 1 and extras[0].kind == "reflection"
        thin = _principal_axes(points)[0]  # the mid-plane's normal is the thinnest direction
        assert _angle_deg(extras[0].symmetry.normal, thin) < 15.0
        return
    if name in NO_SYMMETRY:
        assert found == []
        return
    worst = max(found[i].residual for i in matched)
    better = [d for d in extras if d.residual < worst]
    if name == SQUARE_SECTION:
        planes, axes = _kinds(better)
        assert len(planes) <= 2 and [a.order for a in axes] in ([], [4])
        for p in planes:  # diagonal: 45 degrees from the annotated side planes
            sides = [_direction(g) for g in annotated[:3] if abs(_direction(g)[2]) < 0.5]
            assert all(abs(_angle_deg(p.normal, s) - 45.0) < 5.0 for s in sides)
        return
    assert better == [], f"{name}: extra detections better than the annotated ones: {better}"


@pytest.mark.parametrize("method", ["point-to-plane", "nelder-mead"])
def test_refine_symmetries_pulls_proposals_onto_the_symmetry(method):
    """A plane proposal 4 degrees and 3 mm off, and an axis proposal 4 degrees off, on a
    box's surface samples, come back within 1 degree and 1 mm by either method; the rest is
    kept."""
    import trimesh

    from symmetrynet.detect import refine_symmetries

    box = trimesh.creation.box(extents=(0.10, 0.06, 0.04))
    points, _ = trimesh.sample.sample_surface(box, 1000, seed=0)
    a = math.radians(4)
    plane = Reflection([0.003, 0.0, 0.0], [math.cos(a), math.sin(a), 0.0], 0.7)
    axis = Rotation([0.0, 0.0, 0.0], [math.sin(a), 0.0, math.cos(a)], 2, 0.4)
    out = refine_symmetries(points, [plane, axis], method=method)
    assert isinstance(out[0], Reflection) and out[0].confidence == 0.7
    assert math.degrees(math.acos(abs(out[0].normal[0]))) < 1.0
    assert abs(out[0].point @ out[0].normal) < 0.001
    assert isinstance(out[1], Rotation) and out[1].order == 2 and out[1].confidence == 0.4
    assert math.degrees(math.acos(abs(out[1].axis[2]))) < 1.0
    assert refine_symmetries(points, [], method=method) == []
    with pytest.raises(ValueError, match="cap"):
        refine_symmetries(points, [plane], cap=0.0, method=method)


def test_point_to_plane_refinement_is_precise_on_a_partial_box():
    """On the visible half of a box (the points above its mid-height, as a camera over it
    sees them), a plane proposal 9 degrees and 4 mm off and an order-2 axis proposal 9 degrees
    and 3 mm off: point-to-plane brings the plane within 0.2 degree and 0.5 mm and the axis
    within 0.3 degree (measured 0.09 and 0.14 degree), closer than Nelder-Mead's 80
    evaluations (0.45 and 0.53 degree); a proposal already on the symmetry stays on it
    (measured 0.0 and 0.18 degree)."""
    import trimesh

    from symmetrynet.detect import refine_symmetries

    box = trimesh.creation.box(extents=(0.10, 0.06, 0.04))
    points, _ = trimesh.sample.sample_surface(box, 3000, seed=1)
    points = points[points[:, 2] > -0.019][:1000]
    a = math.radians(9)
    plane = Reflection([0.004, 0.0, 0.0], [math.cos(a), math.sin(a), 0.0])
    axis = Rotation([0.003, 0.002, 0.0], [math.sin(a), 0.0, math.cos(a)], 2)

    def errors(out):
        return (math.degrees(math.acos(min(1.0, abs(out[0].normal[0])))),
                abs(out[0].point @ out[0].normal),
                math.degrees(math.acos(min(1.0, abs(out[1].axis[2])))))  # fmt: skip

    p_plane, p_offset, p_axis = errors(refine_symmetries(points, [plane, axis]))
    n_plane, _, n_axis = errors(refine_symmetries(points, [plane, axis], method="nelder-mead"))
    assert p_plane < 0.2 and p_offset < 0.0005 and p_axis < 0.3
    assert p_plane < n_plane and p_axis < n_axis
    exact = [Reflection([0.0, 0.0, 0.0], [1.0, 0.0, 0.0]), Rotation([0, 0, 0], [0, 0, 1.0], 2)]
    e_plane, e_offset, e_axis = errors(refine_symmetries(points, exact))
    assert e_plane < 0.2 and e_offset < 0.0005 and e_axis < 0.3


def test_refine_symmetries_names_bad_settings():
    from symmetrynet.detect import refine_symmetries

    points = np.random.default_rng(0).normal(size=(100, 3))
    plane = Reflection([0.0, 0.0, 0.0], [1.0, 0.0, 0.0])
    with pytest.raises(ValueError, match="method must be one of .*'gauss'"):
        refine_symmetries(points, [plane], method="gauss")
    with pytest.raises(ValueError, match="iterations must be >= 1, got 0"):
        refine_symmetries(points, [plane], iterations=0)


def test_axes_from_planes_finds_the_axis_a_plane_points_at():
    """A bowl (a paraboloid of revolution, the part with y > -3 cm): a plane across its axis,
    tilted 5 degrees, yields a continuous axis that matches the true one (dense error < 0.25)
    with confidence weight x plane confidence x support (counted on a 150-point subsample:
    within 0.05 of the support on all points; measured 0.573 against 0.551); a plane along an
    axis already found is not tried again; the face planes of a box seen from a corner (three
    faces) yield none."""
    import trimesh

    from symmetrynet.detect import axes_from_planes, turn_support
    from symmetrynet.geometry import dense_symmetry_error

    r = np.linspace(0.01, 0.08, 30)
    bowl = trimesh.creation.revolve(np.stack([r, 0.06 * (r / 0.08) ** 2], 1), sections=96)
    points, _ = trimesh.sample.sample_surface(bowl, 3000, seed=0)
    points = points[points[:, 1] > -0.03][:1000]
    a = math.radians(5)
    across = Reflection([0.0, 0.0, 0.03], [math.sin(a), 0.0, math.cos(a)], 0.6)
    found = axes_from_planes(points, [across], [0.003, 0.0, 0.03])
    assert len(found) == 1 and found[0].order == 0
    truth = Rotation([0.0, 0.0, 0.0], [0.0, 0.0, 1.0], 0)
    assert dense_symmetry_error(found[0], truth, points) < 0.25
    support = turn_support(points, found[0])
    assert support > 0.45
    assert found[0].confidence == pytest.approx(0.25 * 0.6 * support, abs=0.25 * 0.6 * 0.05)
    known = Rotation([0.0, 0.0, 0.0], [0.1, 0.0, 1.0] / np.hypot(0.1, 1.0), 0, 0.9)
    assert axes_from_planes(points, [across, known], [0.003, 0.0, 0.03]) == []

    box = trimesh.creation.box(extents=(0.10, 0.06, 0.04))
    samples, faces = trimesh.sample.sample_surface(box, 4000, seed=0)
    view = np.array([0.3, 0.4, -0.87])
    corner = samples[box.face_normals[faces] @ view < -0.1][:1000]
    planes = [Reflection([0.0, 0.0, 0.0], n, 0.8) for n in np.eye(3)]
    assert axes_from_planes(corner, planes, [0.0, 0.0, 0.0]) == []


def test_least_variance_directions_match_eigh():
    """The closed-form surface normals equal numpy's eigh's (up to sign) on flat, elongated
    and nearly isotropic neighbourhoods in any orientation; coinciding points get a unit
    vector rather than NaN."""
    from symmetrynet.detect import _least_variance_directions

    rng = np.random.default_rng(0)
    for spread in ([1.0, 1.0, 1e-4], [1.0, 0.5, 0.05], [1.0, 0.01, 0.001], [1.0, 0.9, 0.8]):
        nb = rng.normal(size=(500, 10, 3)) * spread
        nb = nb @ ScipyRotation.random(500, random_state=1).as_matrix()
        nb -= nb.mean(axis=1, keepdims=True)
        got = _least_variance_directions(nb)
        want = np.linalg.eigh(nb.transpose(0, 2, 1) @ nb)[1][:, :, 0]
        np.testing.assert_allclose(np.linalg.norm(got, axis=1), 1.0, atol=1e-12)
        np.testing.assert_allclose(np.abs((got * want).sum(axis=1)), 1.0, atol=1e-9)
    flat = np.zeros((2, 10, 3))
    flat[1, :, 0] = np.linspace(-1, 1, 10)  # a line: every direction across it is least
    got = _least_variance_directions(flat)
    np.testing.assert_allclose(np.linalg.norm(got, axis=1), 1.0)
    assert abs(got[1, 0]) < 1e-12


def test_motion_jacobians_along_vectors_match_finite_differences():
    """The point-to-plane steps' Jacobians (a plane's and an axis's at several angles), taken
    along given vectors for some of the moved points, equal central differences of the moved
    points along the same vectors."""
    from symmetrynet.detect import _AxisMotion, _PlaneMotion

    rng = np.random.default_rng(3)
    pts = rng.normal(scale=0.04, size=(50, 3))
    x3, x4 = np.array([0.05, -0.03, 0.01]), np.array([0.04, 0.02, -0.01, 0.02])
    plane = _PlaneMotion(np.array([0.01, 0.0, 0.02]), np.array([0.6, 0.0, 0.8]), 0.12)
    axis = _AxisMotion(np.array([0.0, 0.01, 0.0]), np.array([0.0, 0.6, 0.8]),
                       np.radians([10.0, 20.0, 120.0]), 0.12)  # fmt: skip
    for motion, x in ((plane, x3), (axis, x4)):
        flat = motion.move(x, pts).reshape(-1, 3)
        rows = rng.choice(len(flat), 40, replace=False)
        v = rng.normal(size=(40, 3))
        want = np.empty((40, motion.dim))
        for j in range(motion.dim):
            h = np.zeros(motion.dim)
            h[j] = 1e-6
            diff = motion.move(x + h, pts).reshape(-1, 3) - motion.move(x - h, pts).reshape(-1, 3)
            want[:, j] = np.einsum("ij,ij->i", diff[rows], v) / 2e-6
        got = motion.along(x, pts, rows, v)
        np.testing.assert_allclose(got, want, rtol=1e-5, atol=1e-8)
