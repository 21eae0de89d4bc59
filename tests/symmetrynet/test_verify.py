"""Tests of symmetrynet.verify on a synthetic depth image of a sphere in front of a wall: true
symmetries pass, planes and axes that carry the visible surface into seen-empty space are
rejected, and points off the image, on missing depth, behind the camera or occluded are not
counted as free."""

from __future__ import annotations

import math

import numpy as np
import pytest

from symmetrynet.geometry import Reflection, Rotation
from symmetrynet.verify import (
    FreeSpace,
    VerificationConfig,
    free_mask,
    free_space_fraction,
    symmetry_angles,
    transformed_points,
    verify,
)

K = np.array([[500.0, 0.0, 160.0], [0.0, 500.0, 120.0], [0.0, 0.0, 1.0]])
HEIGHT, WIDTH = 240, 320
CENTRE = np.array([0.03, -0.02, 0.6])  # sphere centre, off the optical axis
RADIUS = 0.05
WALL = 0.9  # background plane z = WALL


@pytest.fixture(scope="module")
def scene() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Ray-cast depth (H, W) of the sphere before the wall, the sphere mask, and 1000 observed
    points (the visible cap, back-projected from pixel centres)."""
    v, u = np.mgrid[0:HEIGHT, 0:WIDTH].astype(np.float64)
    rays = np.stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones_like(u)], -1)
    b, a = rays @ CENTRE, (rays * rays).sum(-1)
    disc = b * b - a * (CENTRE @ CENTRE - RADIUS**2)
    mask = disc > 0
    depth = np.where(mask, (b - np.sqrt(np.clip(disc, 0, None))) / a, WALL)  # rays have z = 1
    visible = rays[mask] * depth[mask][:, None]
    rng = np.random.default_rng(0)
    return depth, mask, visible[rng.choice(len(visible), 1000, replace=False)]


# ---------------------------------------------------------------------------- reflections


@pytest.mark.parametrize(
    "normal", [[1, 0, 0], [0, 1, 0], [math.cos(0.5), 0, math.sin(0.5)], [0, 0, 1]]
)
def test_true_planes_pass(scene, normal):
    """Every plane through the centre is a symmetry of the sphere: no reflected point lands in
    front of the surface (those carried to the hidden side are occluded, not free)."""
    depth, _, points = scene
    assert free_space_fraction(Reflection(CENTRE, normal), points, depth, K) == 0.0


def test_nearest_pixel_only_trips_on_silhouettes(scene):
    """window = 0 judges a point that rounds across the silhouette against the wall behind it:
    a true plane tilted 30 degrees from the view direction then exceeds 5%."""
    depth, _, points = scene
    plane = Reflection(CENTRE, [math.cos(0.5), 0, math.sin(0.5)])
    fraction = free_space_fraction(plane, points, depth, K, VerificationConfig(window=0))
    assert 0.0 < fraction < 0.1
    assert free_space_fraction(plane, points, depth, K, VerificationConfig(window=1)) == 0.0


def test_plane_reflecting_towards_the_camera_is_rejected(scene):
    """A plane perpendicular to the view, in front of the object: the surface is mirrored
    towards the camera, in front of what the camera sees."""
    depth, _, points = scene
    plane = Reflection(CENTRE - [0, 0, 0.1], [0, 0, 1])
    assert free_space_fraction(plane, points, depth, K) == 1.0
    assert verify([plane], points, depth, K) == []


def test_plane_reflecting_onto_seen_background_is_rejected(scene):
    """A plane beside the object mirrors it to where the camera sees the wall far behind."""
    depth, _, points = scene
    plane = Reflection(CENTRE + [0.08, 0, 0], [-1, 0, 0])
    assert free_space_fraction(plane, points, depth, K) > 0.25


def test_off_image_missing_depth_and_behind_camera_are_not_counted(scene):
    depth, mask, points = scene
    beside = Reflection(CENTRE + [0.08, 0, 0], [1, 0, 0])
    no_background = np.where(mask, depth, 0.0)  # only the sphere has depth
    assert free_space_fraction(beside, points, no_background, K) == 0.0
    no_background[~mask] = np.nan  # non-finite depth is missing too
    assert free_space_fraction(beside, points, no_background, K) == 0.0
    off_image = Reflection(CENTRE + [1.0, 0, 0], [1, 0, 0])  # x ~ 2 m at z 0.6 m
    assert free_space_fraction(off_image, points, depth, K) == 0.0
    behind_camera = Reflection([0, 0, 0.2], [0, 0, 1])  # z -> 0.4 - z < 0
    assert np.all(transformed_points(behind_camera, points)[:, 2] < 0)
    assert free_space_fraction(behind_camera, points, depth, K) == 0.0


def test_margin_rounding_and_counting():
    """Hand-made points on a 4 x 4 image of depth 1 m (one pixel missing): the nearest pixel is
    looked up by rounding, free means z < D - margin, and the fraction is over all points."""
    K4 = np.array([[2.0, 0.0, 1.5], [0.0, 2.0, 1.5], [0.0, 0.0, 1.0]])
    depth = np.ones((4, 4))
    depth[0, 0] = 0.0
    z = 0.5
    # (u, v) -> x = (u - 1.5) z / 2, y = (v - 1.5) z / 2
    uvz = [
        (1.4, 2.4, z),  # pixel (1, 2): free
        (1.0, 2.0, 0.995),  # in front by 5 mm < margin: not free
        (1.0, 2.0, 0.985),  # in front by 15 mm: free
        (0.2, 0.2, z),  # rounds to the missing pixel (0, 0): unknown
        (3.6, 1.0, z),  # rounds to u = 4, off the image: unknown
        (-0.6, 1.0, z),  # rounds to u = -1: unknown
        (2.0, 2.0, 1.5),  # behind the surface: occluded
        (2.0, 2.0, -0.5),  # behind the camera
    ]
    pts = np.array([[(u - 1.5) * zz / 2.0, (v - 1.5) * zz / 2.0, zz] for u, v, zz in uvz])
    expected = [True, False, True, False, False, False, False, False]
    np.testing.assert_array_equal(free_mask(pts, depth, K4, margin=0.01, window=0), expected)
    # window 1: the missing pixel is skipped as a neighbour, the valid ones still agree
    np.testing.assert_array_equal(free_mask(pts, depth, K4, margin=0.01, window=1), expected)
    near = depth.copy()
    near[1, 2] = 0.3  # a nearer surface beside pixel (1, 2): the first point is ambiguous now
    assert not free_mask(pts[:1], near, K4, window=1)[0]
    assert free_mask(pts[:1], near, K4, window=0)[0]


def _free_by_definition(pts, depth, K, margin, window):
    """The module docstring's definition of a free point, one point at a time."""
    height, width = depth.shape
    out = []
    for x, y, z in pts:
        if not z > 0:
            out.append(False)
            continue
        u, v = round(K[0, 0] * x / z + K[0, 2]), round(K[1, 1] * y / z + K[1, 2])
        if not (0 <= u < width and 0 <= v < height and depth[v, u] > 0):
            out.append(False)
            continue
        patch = depth[max(v - window, 0) : v + window + 1, max(u - window, 0) : u + window + 1]
        out.append(bool(z < patch[patch > 0].min() - margin))
    return np.array(out)


@pytest.mark.parametrize("window", [0, 1, 3])
def test_free_space_matches_its_definition(window):
    """FreeSpace (one erosion of the image, then O(N) per query) against the definition
    applied point by point, on a random depth image with holes and NaNs."""
    rng = np.random.default_rng(window)
    depth = rng.uniform(0.5, 1.0, (30, 40))
    depth[rng.random(depth.shape) < 0.1] = 0.0
    depth[rng.random(depth.shape) < 0.05] = np.nan
    K30 = np.array([[40.0, 0.0, 20.0], [0.0, 40.0, 15.0], [0.0, 0.0, 1.0]])
    u, v = rng.uniform(-3, 43, 2000), rng.uniform(-3, 33, 2000)
    z = rng.uniform(-0.1, 1.1, 2000)
    pts = np.stack([(u - 20) * z / 40, (v - 15) * z / 40, z], -1)
    clean = np.nan_to_num(depth, nan=0.0)
    expected = _free_by_definition(pts, clean, K30, 0.01, window)
    assert 100 < expected.sum() < 1900
    space = FreeSpace(depth, K30, 0.01, window)
    np.testing.assert_array_equal(space(pts), expected)
    np.testing.assert_array_equal(free_mask(pts, depth, K30, 0.01, window), expected)
    with pytest.raises(ValueError, match="window"):
        FreeSpace(depth, K30, 0.01, -1)


# ---------------------------------------------------------------------------- rotations


@pytest.mark.parametrize(
    ("axis", "order"), [([0, 0, 1], 0), ([0, 0, 1], 4), ([1, 0, 0], 2), ([1, 0, 0], 0)]
)
def test_true_axes_pass(scene, axis, order):
    depth, _, points = scene
    rotation = Rotation(CENTRE, axis, order)
    assert free_space_fraction(rotation, points, depth, K) <= 0.01


def test_axis_beside_the_object_is_rejected(scene):
    """An axis parallel to the view 6 cm beside the centre swings the sphere onto the wall."""
    depth, _, points = scene
    for order in (0, 2, 5):
        rotation = Rotation(CENTRE + [0.06, 0, 0], [0, 0, 1], order)
        assert free_space_fraction(rotation, points, depth, K) > 0.3


def test_rotation_angles():
    assert len(symmetry_angles(Rotation(CENTRE, [0, 0, 1], 0))) == 15  # Gamma without 2 pi
    np.testing.assert_allclose(
        symmetry_angles(Rotation(CENTRE, [0, 0, 1], 4)), [math.pi / 2, math.pi, 3 * math.pi / 2]
    )
    points = np.random.default_rng(1).normal(size=(7, 3))
    moved = transformed_points(Rotation(CENTRE, [0, 1, 0], 3), points)
    assert moved.shape == (14, 3)
    np.testing.assert_allclose(moved[:7], Rotation(CENTRE, [0, 1, 0], 3).apply(points))


# ---------------------------------------------------------------------------- verify


def test_verify_keeps_the_true_symmetries_in_order(scene):
    depth, _, points = scene
    good = [
        Reflection(CENTRE, [1, 0, 0], 0.9),
        Rotation(CENTRE, [0, 0, 1], 0, 0.8),
        Reflection(CENTRE, [0, 1, 0], 0.5),
    ]
    bad = [
        Reflection(CENTRE - [0, 0, 0.1], [0, 0, 1], 0.7),
        Rotation(CENTRE + [0.06, 0, 0], [0, 0, 1], 0, 0.6),
    ]
    candidates = [good[0], bad[0], good[1], bad[1], good[2]]
    kept = verify(candidates, points, depth, K)
    assert [id(s) for s in kept] == [id(s) for s in good]
    assert verify([], points, depth, K) == []


def test_checks():
    with pytest.raises(ValueError, match="depth"):
        verify([], np.zeros((3, 3)), np.zeros((4, 4, 1)), K)
    with pytest.raises(ValueError, match="points"):
        verify([], np.zeros((3, 2)), np.zeros((4, 4)), K)
    with pytest.raises(ValueError, match="max_fraction"):
        VerificationConfig(max_fraction=2.0)
    with pytest.raises(TypeError, match="Reflection or a Rotation"):
        free_space_fraction("plane", np.zeros((3, 3)), np.zeros((4, 4)), K)


# ---------------------------------------------------------------------------- rendered frames


@pytest.fixture(scope="module")
def rendered_cases(render_dataset, tmp_path_factory):
    """(points, depth, K, GT symmetry) of every object of 12 rendered frames of all 21 YCB
    objects (no sensor noise), 1000 points each."""
    from symmetrynet.geometry import symmetries_from_annotation
    from ycb_tools import registry
    from ycb_tools.observation import observe_object
    from ycb_tools.reader import YCBVideo

    root = render_dataset(tmp_path_factory.mktemp("verify") / "data", registry.CLASS_NAMES, 12, 7)
    dataset, rng = YCBVideo(root), np.random.default_rng(0)
    cases = []
    for name in dataset.frame_names():
        frame = dataset.frame(name)
        for cid in frame.class_ids:
            try:
                obs = observe_object(frame.rgb, frame.depth, frame.K, frame.label == cid, 1000,
                                     160, rng)  # fmt: skip
            except ValueError:
                continue
            annotation = registry.symmetries(cid).to_camera(frame.R(cid), frame.t(cid))
            for s in symmetries_from_annotation(annotation):
                cases.append((obs.points, frame.depth, frame.K, s))
    return cases


def _wrong(s, rng: np.random.Generator, kind: str):
    """The symmetry tilted 30 degrees about a random perpendicular axis through its point, or
    moved 20 mm (along the normal for a plane, across the axis for a rotation)."""
    d = s.normal if isinstance(s, Reflection) else s.axis
    side = rng.normal(size=3)
    side -= (side @ d) * d
    side /= np.linalg.norm(side)
    if kind == "tilt":
        a = math.radians(30)
        d, p = d * math.cos(a) + side * math.sin(a), s.point
    else:
        p = s.point + 0.02 * (d if isinstance(s, Reflection) else side)
    return Reflection(p, d) if isinstance(s, Reflection) else Rotation(p, d, s.order)


def test_rendered_gt_symmetries_pass(rendered_cases):
    assert len(rendered_cases) >= 100
    kept = sum(len(verify([s], p, d, K)) for p, d, K, s in rendered_cases)
    assert kept >= 0.99 * len(rendered_cases), f"{kept} of {len(rendered_cases)} kept"


@pytest.mark.parametrize(("kind", "least"), [("tilt", 0.8), ("shift", 0.65)])
def test_rendered_wrong_symmetries_fail(rendered_cases, kind, least):
    """Measured on 464 GT symmetries of 60 rendered frames: 87% of 30-degree tilts and 75% of
    20 mm shifts rejected. A shift is invisible when it carries the points behind the
    observed surface (a plane facing the camera moved away from it): occluded, not free."""
    rng = np.random.default_rng(1)
    wrong = [(p, d, K, _wrong(s, rng, kind)) for p, d, K, s in rendered_cases]
    rejected = sum(1 - len(verify([s], p, d, K)) for p, d, K, s in wrong)
    assert rejected >= least * len(wrong), f"{rejected} of {len(wrong)} rejected"


def _nudged(s: Reflection, rng: np.random.Generator) -> Reflection:
    """The plane tilted 5 degrees about a random perpendicular axis and moved 3 mm."""
    side = rng.normal(size=3)
    side -= (side @ s.normal) * s.normal
    side /= np.linalg.norm(side)
    a = math.radians(5)
    n = s.normal * math.cos(a) + side * math.sin(a)
    return Reflection(s.point + 0.003 * rng.choice([-1, 1]) * n, n)


def test_refinement_with_free_space_keeps_planes_of_partial_views(rendered_cases):
    """GT planes of rendered views nudged by 5 degrees / 3 mm (a network's typical error) and
    refined: with the free-space cost (points carried out of sight cost at most 0.3 of those
    carried into seen-empty space) the refined plane is the GT one (dense error < 0.25) more
    often than with the plain truncated residual, which drifts to planes that map more of
    the visible surface onto itself. Measured (Nelder-Mead): 76 of 93 planes with the
    free-space cost, 59 with the plain residual; the default point-to-plane refinement (whose
    fit the free-space cost only vets) 66."""
    from symmetrynet.detect import refine_symmetries
    from symmetrynet.geometry import dense_symmetry_error

    rng = np.random.default_rng(2)
    cases = [c for c in rendered_cases if isinstance(c[3], Reflection)]
    assert len(cases) >= 80
    plain = with_free = point_to_plane = 0
    for points, depth, K, gt in cases:
        start = [_nudged(gt, rng)]
        free = FreeSpace(depth, K, 0.01, 5)
        a = refine_symmetries(points, start, cap=0.01, method="nelder-mead")[0]
        b = refine_symmetries(points, start, cap=0.01, occluded=0.3, free_space=free,
                              method="nelder-mead")[0]  # fmt: skip
        c = refine_symmetries(points, start, cap=0.01, occluded=0.3, free_space=free)[0]
        plain += dense_symmetry_error(a, gt, points) < 0.25
        with_free += dense_symmetry_error(b, gt, points) < 0.25
        point_to_plane += dense_symmetry_error(c, gt, points) < 0.25
    assert with_free >= 0.7 * len(cases), f"{with_free} of {len(cases)}"
    assert with_free >= plain + 0.05 * len(cases), f"{with_free} vs {plain} of {len(cases)}"
    assert point_to_plane >= 0.65 * len(cases), f"{point_to_plane} of {len(cases)}"
