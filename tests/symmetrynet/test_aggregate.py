"""Tests of symmetrynet.aggregate: synthetic point-wise predictions around known planes / axes
(noise, sign flips, low-confidence outliers) give those symmetries back; the embedding is the
exact RMS transformed-point distance and tracks the paper's dense error."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from scipy.stats import spearmanr

from symmetrynet.aggregate import (
    AggregationConfig,
    aggregate_reflections,
    aggregate_rotations,
    aggregate_slot_reflections,
    aggregate_slot_rotations,
    reflection_embedding,
    rotation_embedding,
)
from symmetrynet.geometry import (
    COMPARISON_ANGLES,
    Reflection,
    Rotation,
    dense_symmetry_error,
    reflect_points,
    reflection_error,
    rotate_points,
    rotation_error,
)

N = 1000
CENTRE = np.array([0.02, -0.01, 0.6])
HALF = np.array([0.05, 0.03, 0.02])


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(0)


def _rotation(rng: np.random.Generator) -> np.ndarray:
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q = q * np.sign(np.diag(r))
    return q if np.linalg.det(q) > 0 else -q


@pytest.fixture
def box(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """N points in a 10 x 6 x 4 cm box at CENTRE, axes the columns of a random rotation R."""
    R = _rotation(rng)
    return CENTRE + rng.uniform(-1, 1, size=(N, 3)) * HALF @ R.T, R


def _tilt(rng: np.random.Generator, v: np.ndarray, sigma_deg: float, count: int) -> np.ndarray:
    noisy = v + math.radians(sigma_deg) * rng.normal(size=(count, 3))
    return noisy / np.linalg.norm(noisy, axis=1, keepdims=True)


def _flip_and_scale(rng: np.random.Generator, v: np.ndarray) -> np.ndarray:
    """Random signs and lengths: the predictions are neither unit nor sign-consistent."""
    return v * rng.choice([-1.0, 1.0], size=(len(v), 1)) * rng.uniform(0.5, 2.0, (len(v), 1))


def _plane_candidates(rng, points, normal, outliers=0.2, sigma_deg=1.0, sigma_m=0.001):
    """One per point: the foot of the point on the plane through CENTRE (plus noise) and a
    noisy normal; a fraction of outliers with random planes and confidence < 0.3."""
    count = len(points)
    feet = points - ((points - CENTRE) @ normal)[:, None] * normal
    plane_points = feet + sigma_m * rng.normal(size=(count, 3))
    normals = _tilt(rng, normal, sigma_deg, count)
    confidence = rng.uniform(0.6, 1.0, count)
    bad = rng.random(count) < outliers
    normals[bad] = rng.normal(size=(bad.sum(), 3))
    plane_points[bad] = CENTRE + rng.normal(scale=0.03, size=(bad.sum(), 3))
    confidence[bad] = rng.uniform(0.0, 0.3, bad.sum())
    return plane_points, _flip_and_scale(rng, normals), confidence, ~bad


def _angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    return math.degrees(math.acos(min(1.0, abs(float(a @ b)))))


def _offset(plane_point: np.ndarray, normal: np.ndarray, point: np.ndarray) -> float:
    """Distance of ``point`` from the plane."""
    return abs(float((point - plane_point) @ normal))


# ---------------------------------------------------------------------------- reflections


def test_known_plane_is_recovered(rng, box):
    points, R = box
    normal = R[:, 0]
    p, n, w, good = _plane_candidates(rng, points, normal)
    out = aggregate_reflections(points, p, n, w)
    assert len(out) == 1
    plane = out[0]
    assert _angle_deg(plane.normal, normal) < 2.0
    assert _offset(plane.point, plane.normal, CENTRE) < 0.005
    assert plane.confidence == pytest.approx(w[good].sum() / N, rel=0.05)


@pytest.mark.parametrize("planes", [2, 3])
def test_distinct_planes_give_one_cluster_each(rng, box, planes):
    """Slots concatenated (P = planes x N): DBSCAN separates the planes by itself."""
    points, R = box
    cands = [_plane_candidates(rng, points, R[:, k]) for k in range(planes)]
    p, n, w = (np.concatenate([c[i] for c in cands]) for i in range(3))
    out = aggregate_reflections(points, p, n, w)
    assert len(out) == planes
    for k in range(planes):
        match = [s for s in out if _angle_deg(s.normal, R[:, k]) < 2.0]
        assert len(match) == 1
        assert _offset(match[0].point, match[0].normal, CENTRE) < 0.005
    confidences = [s.confidence for s in out]
    assert confidences == sorted(confidences, reverse=True)
    assert all(0 < c <= 1 for c in confidences)


def test_confidence_is_clipped_to_one(rng, box):
    points, R = box
    cands = [_plane_candidates(rng, points, R[:, 0], outliers=0.0) for _ in range(3)]
    p, n, w = (np.concatenate([c[i] for c in cands]) for i in range(3))
    out = aggregate_reflections(points, p, n, np.ones(len(w)))
    assert len(out) == 1 and out[0].confidence == 1.0


def test_low_confidence_only_gives_nothing(rng, box):
    points, R = box
    p, n, _, _ = _plane_candidates(rng, points, R[:, 0], outliers=0.0)
    paper = AggregationConfig(method="dbscan", min_confidence=0.2)
    assert aggregate_reflections(points, p, n, np.full(N, 0.19), config=paper) == []
    assert len(aggregate_reflections(points, p, n, np.full(N, 0.21), config=paper)) == 1
    assert aggregate_reflections(points, p[:0], n[:0], np.zeros(0)) == []


def test_too_few_supporters_give_nothing(rng, box):
    """Under min_fraction * num_points supporting candidates (a count): no cluster."""
    points, R = box
    p, n, w, _ = _plane_candidates(rng, points, R[:, 0], outliers=0.0)
    keep = slice(0, 200)  # 200 candidates, min_samples 0.25 * 1000 = 250
    assert aggregate_reflections(points, p[keep], n[keep], w[keep], num_points=N) == []
    assert len(aggregate_reflections(points, p[keep], n[keep], w[keep], num_points=400)) == 1
    # low confidences do not stop a cluster: they only lower its confidence
    low = aggregate_reflections(points, p, n, np.full(N, 0.3), num_points=N)
    assert len(low) == 1 and low[0].confidence == pytest.approx(0.3, rel=0.05)


def test_sign_flips_of_normals_do_not_matter(rng, box):
    points, R = box
    p, n, w, _ = _plane_candidates(rng, points, R[:, 1])
    flipped = n * rng.choice([-1.0, 1.0], size=(N, 1))
    a = aggregate_reflections(points, p, n, w)
    b = aggregate_reflections(points, p, flipped, w)
    assert len(a) == len(b) == 1
    assert _angle_deg(a[0].normal, b[0].normal) < 1e-6
    assert _offset(a[0].point, a[0].normal, b[0].point) < 1e-9
    assert a[0].confidence == pytest.approx(b[0].confidence)


def test_subsampled_clustering_agrees_with_full(rng, box):
    """The default seeded subsample (max_candidates) gives the plane that DBSCAN on every
    candidate gives."""
    points, R = box
    cands = [_plane_candidates(rng, points, R[:, k]) for k in range(3)]
    p, n, w = (np.concatenate([c[i] for c in cands]) for i in range(3))
    full = aggregate_reflections(points, p, n, w, config=AggregationConfig(max_candidates=10**6))
    sub = aggregate_reflections(points, p, n, w)
    assert len(full) == len(sub) == 3
    for s in sub:
        f = min(full, key=lambda f: _angle_deg(f.normal, s.normal))
        assert _angle_deg(f.normal, s.normal) < 0.2
        assert _offset(f.point, f.normal, s.point) < 1e-3
        assert f.confidence == pytest.approx(s.confidence, abs=0.02)


def test_bad_candidates_are_ignored_and_shapes_checked(rng, box):
    points, R = box
    p, n, w, _ = _plane_candidates(rng, points, R[:, 0], outliers=0.0)
    n[:10] = 0.0
    p[10:20] = np.nan
    out = aggregate_reflections(points, torch.from_numpy(p), n, w)
    assert len(out) == 1 and _angle_deg(out[0].normal, R[:, 0]) < 2.0
    with pytest.raises(ValueError, match="normals"):
        aggregate_reflections(points, p, n[:-1], w)
    with pytest.raises(ValueError, match="confidence"):
        aggregate_reflections(points, p, n, w[:, None])
    with pytest.raises(ValueError, match="points"):
        aggregate_reflections(points[:, :2], p, n, w)
    with pytest.raises(ValueError, match="eps"):
        AggregationConfig(eps=0.0)


# ---------------------------------------------------------------------------- rotations


def _axis_candidates(rng, points, axis, outliers=0.2, sigma_deg=1.0, sigma_m=0.001):
    """One per point: the foot of the point on the axis through CENTRE (plus noise), a noisy
    sign-flipped axis; outliers random with confidence < 0.3."""
    count = len(points)
    feet = CENTRE + ((points - CENTRE) @ axis)[:, None] * axis
    axis_points = feet + sigma_m * rng.normal(size=(count, 3))
    axes = _tilt(rng, axis, sigma_deg, count)
    confidence = rng.uniform(0.6, 1.0, count)
    bad = rng.random(count) < outliers
    axes[bad] = rng.normal(size=(bad.sum(), 3))
    axis_points[bad] = CENTRE + rng.normal(scale=0.03, size=(bad.sum(), 3))
    confidence[bad] = rng.uniform(0.0, 0.3, bad.sum())
    return axis_points, _flip_and_scale(rng, axes), confidence, ~bad


def _axis_distance(point: np.ndarray, axis: np.ndarray, x: np.ndarray) -> float:
    v = x - point
    return float(np.linalg.norm(v - (v @ axis) * axis))


@pytest.mark.parametrize(("favoured", "order"), [(0, 0), (3, 4), (None, 0)])
def test_axis_is_recovered_with_its_order(rng, box, favoured, order):
    points, R = box
    axis = R[:, 2]
    p, a, w, good = _axis_candidates(rng, points, axis)
    probs = None
    if favoured is not None:  # classes [continuous, 2, 3, 4]: noisy, favoured on average
        alpha = np.ones(4)
        alpha[favoured] = 4.0
        probs = rng.dirichlet(alpha, size=N)
    out = aggregate_rotations(points, p, a, w, order_probs=probs)
    assert len(out) == 1
    rot = out[0]
    assert _angle_deg(rot.axis, axis) < 2.0
    assert _axis_distance(rot.point, rot.axis, CENTRE) < 0.005
    assert rot.order == order
    assert rot.confidence == pytest.approx(w[good].sum() / N, rel=0.05)


def test_rotation_low_confidence_and_shapes(rng, box):
    points, R = box
    p, a, w, _ = _axis_candidates(rng, points, R[:, 0])
    paper = AggregationConfig(method="dbscan", min_confidence=0.2)
    assert aggregate_rotations(points, p, a, np.full(N, 0.1), config=paper) == []
    with pytest.raises(ValueError, match="order_probs"):
        aggregate_rotations(points, p, a, w, order_probs=np.ones((N - 1, 3)))


# ---------------------------------------------------------------------------- embeddings


def _perturbed(rng, point, direction, count, max_deg=15.0, max_shift=0.01):
    """count perturbations of (point, direction): tilts up to max_deg, shifts up to max_shift m."""
    tilt = np.radians(rng.uniform(0.5, max_deg, count))
    side = np.cross(direction, rng.normal(size=(count, 3)))
    side /= np.linalg.norm(side, axis=1, keepdims=True)
    dirs = np.cos(tilt)[:, None] * direction + np.sin(tilt)[:, None] * side
    shift = rng.normal(size=(count, 3))
    shift *= rng.uniform(0, max_shift, (count, 1)) / np.linalg.norm(shift, axis=1, keepdims=True)
    return point + shift, dirs


def test_reflection_embedding_is_exact_rms(rng, box):
    points, _ = box
    p = CENTRE + 0.02 * rng.normal(size=(20, 3))
    n = _flip_and_scale(rng, rng.normal(size=(20, 3)))
    e = reflection_embedding(points, p, n)
    assert e.shape == (20, 12)
    t = reflect_points(torch.from_numpy(points)[None], torch.from_numpy(p), torch.from_numpy(n))
    diff = (t[:, None] - t[None]).norm(dim=-1)  # (20, 20, N)
    rms = diff.square().mean(-1).sqrt().numpy()
    dist = np.linalg.norm(e[:, None] - e[None], axis=-1)
    np.testing.assert_allclose(dist, rms, rtol=1e-9, atol=1e-12)


def test_rotation_embedding_is_exact_rms_over_gamma(rng, box):
    points, _ = box
    p = CENTRE + 0.02 * rng.normal(size=(12, 3))
    a = rng.normal(size=(12, 3)) * rng.uniform(0.5, 2.0, (12, 1))
    e = rotation_embedding(points, p, a)
    assert e.shape == (12, 24)
    gamma = torch.tensor(COMPARISON_ANGLES, dtype=torch.float64)
    pts = torch.from_numpy(points)[None, None]  # (1, 1, N, 3)
    at, pt = torch.from_numpy(a)[:, None], torch.from_numpy(p)[:, None]
    t = rotate_points(pts, pt, at, gamma)  # (12, G, N, 3)
    rms = (t[:, None] - t[None]).norm(dim=-1).square().mean((-1, -2)).sqrt().numpy()
    dist = np.linalg.norm(e[:, None] - e[None], axis=-1)
    np.testing.assert_allclose(dist, rms, rtol=1e-9, atol=1e-12)


def test_reflection_embedding_tracks_dense_error(rng, box):
    """Embedding distance / rho (the module's scale) vs geometry.reflection_error: the RMS is at
    least the mean, and within a factor 1.5 of it for moderate errors; same ranking."""
    points, R = box
    gt_p, gt_n = CENTRE, R[:, 0]
    p, n = _perturbed(rng, gt_p, gt_n, 200)
    e = reflection_embedding(points, np.vstack([gt_p, p]), np.vstack([gt_n, n]))
    rho = np.abs((points - gt_p) @ gt_n).max()
    ours = np.linalg.norm(e[1:] - e[0], axis=1) / rho
    t = torch.from_numpy
    dense = reflection_error(t(points), t(p), t(n), t(gt_p), t(gt_n)).numpy()
    assert np.all(ours >= dense * (1 - 1e-9))
    assert np.all(ours <= 1.5 * dense)
    assert spearmanr(ours, dense).statistic > 0.95


def test_rotation_embedding_tracks_dense_error(rng, box):
    points, R = box
    gt_p, gt_a = CENTRE, R[:, 2]
    p, a = _perturbed(rng, gt_p, gt_a, 200)
    e = rotation_embedding(points, np.vstack([gt_p, p]), np.vstack([gt_a, a]))
    v = points - gt_p
    rho = np.linalg.norm(v - (v @ gt_a)[:, None] * gt_a, axis=1).max()
    ours = np.linalg.norm(e[1:] - e[0], axis=1) / rho
    t = torch.from_numpy
    dense = rotation_error(t(points), t(p), t(a), t(gt_p), t(gt_a)).numpy()
    assert np.all(ours >= dense * (1 - 1e-9))
    assert np.all(ours <= 1.5 * dense)
    assert spearmanr(ours, dense).statistic > 0.95


# ---------------------------------------------------------------------------- per slot


def _slot_case(rng, deg: float, mm: float, outliers: float = 0.2):
    """A box cloud, its GT plane (through CENTRE, normal the long side), a predicted centre
    ``mm`` millimetres off and per-point normals tilted by ``deg`` degrees (sigma), with a
    share of outliers (random normals, confidence < 0.3)."""
    R = _rotation(rng)
    points = CENTRE + rng.uniform(-1, 1, size=(N, 3)) * HALF @ R.T
    offset = rng.normal(size=3)
    centre = CENTRE + mm / 1000 * offset / np.linalg.norm(offset)
    normals = _tilt(rng, R[:, 0], deg, N)
    conf = rng.uniform(0.3, 0.9, N)
    bad = rng.random(N) < outliers
    normals[bad] = rng.normal(size=(bad.sum(), 3))
    conf[bad] = rng.uniform(0.0, 0.3, bad.sum())
    return points, R, centre, _flip_and_scale(rng, normals), conf


@pytest.mark.parametrize(
    ("deg", "mm", "least"),
    [(5, 3, 40), (10, 3, 40), (20, 3, 40), (10, 10, 24)],  # measured: 40, 40, 40, 28 of 40
)
def test_slot_aggregation_recovers_noisy_planes(deg, mm, least):
    rng = np.random.default_rng(1)
    hits = 0
    for _ in range(40):
        points, R, centre, normals, conf = _slot_case(rng, deg, mm)
        found = aggregate_slot_reflections(points, centre, normals[:, None], conf[:, None])
        gt = Reflection(CENTRE, R[:, 0])
        hits += len(found) == 1 and dense_symmetry_error(found[0], gt, points) < 0.25
    assert hits >= least


def test_slot_beats_the_papers_dbscan_on_tilted_predictions():
    """At 20 degrees of per-point tilt the paper's DBSCAN (eps 0.2, each plane through its
    point's foot) finds nothing; one candidate per slot through the centre finds the plane."""
    rng = np.random.default_rng(2)
    slot = dbscan = 0
    for _ in range(20):
        points, R, centre, normals, conf = _slot_case(rng, 20, 3)
        gt = Reflection(CENTRE, R[:, 0])
        feet = points - ((points - CENTRE) @ R[:, 0])[:, None] * R[:, 0]
        feet = feet + 0.003 * rng.normal(size=feet.shape)
        paper = AggregationConfig(method="dbscan", anchor="foot", min_fraction=0.5)
        found = aggregate_reflections(points, feet, normals, conf, config=paper)
        dbscan += bool(found) and dense_symmetry_error(found[0], gt, points) < 0.25
        found = aggregate_slot_reflections(points, centre, normals[:, None], conf[:, None])
        slot += bool(found) and dense_symmetry_error(found[0], gt, points) < 0.25
    assert slot == 20 and dbscan == 0


def test_slot_confidence_is_mean_confidence_times_inlier_share():
    rng = np.random.default_rng(3)
    points, R, centre, normals, conf = _slot_case(rng, 1.0, 0.0, outliers=0.0)
    normals[:250] = R[:, 1]  # a quarter of the points at 90 degrees: not inliers
    found = aggregate_slot_reflections(points, centre, normals[:, None], conf[:, None])
    share = conf[250:].sum() / conf.sum()
    assert len(found) == 1 and _angle_deg(found[0].normal, R[:, 0]) < 0.5
    assert found[0].confidence == pytest.approx(conf.mean() * share, rel=1e-9)
    np.testing.assert_allclose(found[0].point, centre)


def test_slot_duplicates_merge_and_distinct_planes_stay():
    rng = np.random.default_rng(4)
    points, R, centre, normals, conf = _slot_case(rng, 3.0, 1.0, outliers=0.0)
    other = _tilt(rng, R[:, 1], 3.0, N)
    slots = np.stack([normals, _tilt(rng, R[:, 0], 3.0, N), other], axis=1)  # (N, 3, 3)
    w = np.stack([conf, 0.5 * conf, conf], axis=1)
    found = aggregate_slot_reflections(points, centre, slots, w)
    assert len(found) == 2  # slots 0 and 1 are one plane; the more confident one is kept
    assert _angle_deg(found[0].normal, R[:, 0]) < 1 and _angle_deg(found[1].normal, R[:, 1]) < 1
    assert found[0].confidence > 0.5 * conf.mean()


def test_slot_noise_gives_no_symmetry():
    rng = np.random.default_rng(5)
    hits = 0
    for _ in range(20):
        points = CENTRE + rng.uniform(-1, 1, size=(N, 3)) * HALF
        noise = rng.normal(size=(N, 3, 3))
        found = aggregate_slot_reflections(points, CENTRE, noise, rng.uniform(0, 1, (N, 3)))
        found += aggregate_slot_rotations(points, CENTRE, noise[:, :1], rng.uniform(0, 1, (N, 1)))
        hits += len(found)
    assert hits == 0


@pytest.mark.parametrize(("deg", "mm"), [(5, 3), (10, 3), (20, 3)])
def test_slot_aggregation_recovers_noisy_axes(deg, mm):
    rng = np.random.default_rng(6)
    hits = 0
    for _ in range(20):
        points, R, centre, axes, conf = _slot_case(rng, deg, mm)
        probs = np.tile([0.7, 0.2, 0.1], (N, 1, 1))
        found = aggregate_slot_rotations(points, centre, axes[:, None], conf[:, None], probs)
        gt = Rotation(CENTRE, R[:, 0])
        ok = len(found) == 1 and found[0].order == 0
        hits += ok and dense_symmetry_error(found[0], gt, points) < 0.25
    assert hits == 20


def test_slot_inputs_are_checked():
    points = CENTRE + np.zeros((10, 3))
    with pytest.raises(ValueError, match="confidence"):
        aggregate_slot_reflections(points, CENTRE, np.ones((10, 2, 3)), np.ones((10, 3)))
    with pytest.raises(ValueError, match="centre"):
        aggregate_slot_reflections(points, [np.nan, 0, 0], np.ones((10, 1, 3)), np.ones((10, 1)))
    with pytest.raises(ValueError, match="method"):
        AggregationConfig(method="mean")


def test_planes_implied_by_a_continuous_axis_are_dropped():
    from symmetrynet.aggregate import drop_implied_planes

    axis = Rotation(CENTRE, [0.0, 0.0, 1.0], 0, 0.3)
    containing = Reflection(CENTRE, [1.0, 0.0, 0.0], 0.6)  # contains the axis: implied
    across = Reflection(CENTRE, [0.0, 0.0, 1.0], 0.6)  # perpendicular to the axis: kept
    sure = Reflection(CENTRE, [0.0, 1.0, 0.0], 0.95)  # over 3x as confident as the axis: kept
    off = Reflection(CENTRE + [0.05, 0.0, 0.0], [1.0, 0.0, 0.0], 0.6)  # misses the axis: kept
    found = drop_implied_planes([containing, across, axis, sure, off])
    assert found == [across, axis, sure, off]
    discrete = Rotation(CENTRE, [0.0, 0.0, 1.0], 4, 0.9)
    assert drop_implied_planes([containing, discrete]) == [containing, discrete]
