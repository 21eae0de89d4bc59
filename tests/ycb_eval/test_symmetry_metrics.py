"""ycb_eval.symmetry_metrics: dense-error matching (both conventions), PR, AP, best F1."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from symmetrynet.geometry import (
    Reflection,
    Rotation,
    dense_symmetry_error,
    reflect_points,
    reflection_error,
    released_reflection_error,
    released_rotation_error,
    released_symmetry_error,
)
from ycb_eval.symmetry_metrics import (
    CONVENTIONS,
    DEFAULT_THRESHOLDS,
    PAPER_THRESHOLD,
    RELEASED_THRESHOLD,
    MatchRecords,
    add_matches,
    match,
    pr_curve,
    resolve_threshold,
    symmetry_errors,
)


def test_matching_and_curve():
    rng = np.random.default_rng(0)
    points = rng.uniform(-0.05, 0.05, (500, 3)) + [0, 0, 0.8]
    gt = [Reflection([0, 0, 0.8], [1, 0, 0]), Reflection([0, 0, 0.8], [0, 1, 0])]
    preds = [
        Reflection([0.001, 0, 0.8], [-1, 0.01, 0], confidence=0.9),  # matches GT 0 (n, -n)
        Reflection([0.001, 0, 0.8], [1, 0, 0], confidence=0.8),  # duplicate: false positive
        Reflection([0, 0, 0.8], [0, 0, 1], confidence=0.7),  # wrong plane
        Rotation([0, 0, 0.8], [0, 0, 1], 0, confidence=0.6),  # no GT rotation
    ]
    records: dict[str, MatchRecords] = {}
    match(preds, gt, points, records)
    ref = records["reflection"]
    assert ref.num_gt == 2 and ref.true_positive == [True, False, False]
    assert records["rotation"].num_gt == 0 and records["rotation"].true_positive == [False]
    curve = pr_curve(ref)
    np.testing.assert_allclose(curve.precision, [1.0, 0.5, 1 / 3])
    np.testing.assert_allclose(curve.recall, [0.5, 0.5, 0.5])
    assert curve.ap == pytest.approx(0.5) and curve.best_f1 == pytest.approx(2 / 3)
    assert curve.best_threshold == pytest.approx(0.9)


def test_perfect_and_empty():
    points = np.random.default_rng(1).normal(size=(200, 3)) * 0.03
    gt = [Rotation([0, 0, 0], [0, 0, 1], 0)]
    records: dict[str, MatchRecords] = {}
    match([Rotation([0, 0, 0], [0, 0, -1], 0, confidence=0.5)], gt, points, records)
    curve = pr_curve(records["rotation"])
    assert curve.ap == pytest.approx(1.0) and curve.best_f1 == pytest.approx(1.0)
    empty = pr_curve(MatchRecords.empty())
    assert empty.ap == 0.0 and empty.best_f1 == 0.0


# ---------------------------------------------------------------------------- released convention

THETA = np.deg2rad(15.0)


def _tilted_plane(theta: float = THETA) -> tuple[Reflection, Reflection]:
    """GT plane x = 0 and the same plane with its normal tilted by theta about z."""
    return Reflection([0, 0, 0], [1, 0, 0]), Reflection(
        [0, 0, 0], [np.cos(theta), np.sin(theta), 0]
    )


def test_released_reflection_error_of_a_tilted_plane_known_answer():
    # points in the x-z plane: ||T_pred(P) - T_gt(P)|| = 2 |x| sin(theta); rho = max |x| = 0.1,
    # max ||T_gt(P) - P|| = 2 max |x| = 0.2; mean |x| = 0.075
    points = np.array([[0.1, 0, 0.8], [-0.1, 0, 0.75], [0.05, 0, 0.7], [-0.05, 0, 0.9]])
    gt, pred = _tilted_plane()
    assert released_symmetry_error(pred, gt, points) == pytest.approx(0.75 * np.sin(THETA))
    assert dense_symmetry_error(pred, gt, points) == pytest.approx(1.5 * np.sin(THETA))
    # all points at |x| = a: the released error is sin(theta) itself; the normal's sign is free
    points = np.array([[0.03, 0, z] for z in (0.1, 0.2)] + [[-0.03, 0, 0.3]])
    flipped = Reflection(pred.point, -pred.normal)
    assert released_symmetry_error(flipped, gt, points) == pytest.approx(np.sin(THETA))
    # sin 15 deg = 0.259: a true positive at tan 15 deg = 0.268, not at the paper's 2 sin = 0.52
    assert np.sin(THETA) <= RELEASED_THRESHOLD < 2 * np.sin(THETA)
    for convention, hit in (("paper", False), ("released", True)):
        records: dict[str, MatchRecords] = {}
        match([Reflection(pred.point, pred.normal, 0.5)], [gt], points, records,
              convention=convention)  # fmt: skip
        assert records["reflection"].true_positive == [hit]


def test_released_reflection_error_is_half_the_paper_error():
    rng = np.random.default_rng(7)
    points = torch.tensor(rng.normal(size=(4, 300, 3)) * 0.05 + [0, 0, 0.8])
    p_gt, n_gt = torch.tensor(rng.normal(size=(4, 3)) * 0.01 + [0, 0, 0.8]), torch.randn(4, 3)
    p_pred = p_gt + torch.tensor(rng.normal(size=(4, 3)) * 0.01)
    n_pred = n_gt + 0.3 * torch.tensor(rng.normal(size=(4, 3)))
    n_gt, n_pred = n_gt.double(), n_pred.double()
    # the released normaliser max ||T_gt(P) - P|| is 2 rho for a reflection
    moved = torch.linalg.vector_norm(reflect_points(points, p_gt, n_gt) - points, dim=-1)
    unit = n_gt / torch.linalg.vector_norm(n_gt, dim=-1, keepdim=True)
    rho = ((points - p_gt[:, None]) * unit[:, None]).sum(-1).abs().amax(-1)
    torch.testing.assert_close(moved.amax(-1), 2 * rho)
    paper = reflection_error(points, p_pred, n_pred, p_gt, n_gt)
    released = released_reflection_error(points, p_pred, n_pred, p_gt, n_gt)
    torch.testing.assert_close(released, paper / 2)
    # the typed version agrees with the batched one
    pred, gt = Reflection(p_pred[0], n_pred[0]), Reflection(p_gt[0], n_gt[0])
    assert released_symmetry_error(pred, gt, points[0].numpy()) == pytest.approx(float(released[0]))


def test_released_rotation_error_known_answers():
    # points (+-r, 0, 0) and (0, +-r, 0); GT axis z. Rotating by pi about an axis tilted by
    # theta in the x-z plane moves (+-r, 0, 0) 2 r sin(theta) from their GT images and leaves
    # (0, +-r, 0) on them; the normaliser max ||T_gt(P) - P|| is 2 r.
    r = 0.1
    points = np.array([[r, 0, 0], [-r, 0, 0], [0, r, 0], [0, -r, 0]]) + [0, 0, 0.8]
    gt = Rotation([0, 0, 0.8], [0, 0, 1])
    tilted = Rotation([0, 0, 0.8], [np.sin(THETA), 0, np.cos(THETA)])
    assert released_symmetry_error(tilted, gt, points) == pytest.approx(np.sin(THETA) / 2)
    flipped = Rotation(tilted.point, -tilted.axis)  # at angle pi the sign is irrelevant
    assert released_symmetry_error(flipped, gt, points) == pytest.approx(np.sin(THETA) / 2)
    # an axis shifted by d: every point lands 2 d from its GT image, error 2 d / 2 r
    shifted = Rotation([0.01, 0, 0.8], [0, 0, 1])
    assert released_symmetry_error(shifted, gt, points) == pytest.approx(0.01 / r)
    # the paper's error (rho = r, angles k pi / 8) is another number
    assert dense_symmetry_error(shifted, gt, points) != pytest.approx(0.01 / r)
    # several angles: the normaliser is the max over the points and all the angles
    pts = torch.tensor(points)
    args = [torch.tensor(v, dtype=torch.float64) for v in
            (shifted.point, shifted.axis, gt.point, gt.axis)]  # fmt: skip
    half_pi = released_rotation_error(pts, *args, angles=(np.pi / 2,))
    # at pi / 2 each point moves by 2 d sin(pi / 4) = sqrt(2) d, normaliser sqrt(2) r
    assert float(half_pi) == pytest.approx(0.01 / r)
    both = released_rotation_error(pts, *args, angles=(np.pi / 2, np.pi))
    assert float(both) == pytest.approx((np.sqrt(2) + 2) / 2 * 0.01 / (2 * r))


def test_released_matching_is_not_one_to_one():
    rng = np.random.default_rng(3)
    points = rng.uniform(-0.05, 0.05, (400, 3)) + [0, 0, 0.8]
    gt = [Reflection([0, 0, 0.8], [1, 0, 0])]
    preds = [
        Reflection([0, 0, 0.8], [1, 0.02, 0], confidence=0.9),  # near the GT
        Reflection([0.001, 0, 0.8], [1, 0, 0.01], confidence=0.6),  # near the same GT
        Reflection([0, 0, 0.8], [0, 0, 1], confidence=0.5),  # near no GT
    ]
    paper: dict[str, MatchRecords] = {}
    match(preds, gt, points, paper)
    assert paper["reflection"].true_positive == [True, False, False]  # the duplicate is an FP
    released: dict[str, MatchRecords] = {}
    match(preds, gt, points, released, convention="released")
    rec = released["reflection"]
    # one true positive for the GT (the most confident prediction near it), one false positive
    # for the far plane; the second prediction near the GT is no false positive
    assert rec.true_positive == [True, False] and rec.confidences == [0.9, 0.5]
    assert rec.num_gt == 1 and rec.prediction_count() == 3
    curve = pr_curve(rec)
    np.testing.assert_allclose(curve.precision, [1.0, 0.5])
    np.testing.assert_allclose(curve.recall, [1.0, 1.0])
    assert curve.ap == pytest.approx(1.0) and curve.best_f1 == pytest.approx(1.0)
    assert pr_curve(paper["reflection"]).best_f1 == pytest.approx(1.0)
    assert pr_curve(paper["reflection"]).ap == pytest.approx(1.0)
    np.testing.assert_allclose(pr_curve(paper["reflection"]).precision, [1.0, 0.5, 1 / 3])

    # one prediction between two close GT planes recalls both under released, one under paper
    gt2 = [Reflection([0, 0, 0.8], [1, 0.05, 0]), Reflection([0, 0, 0.8], [1, -0.05, 0])]
    one = [Reflection([0, 0, 0.8], [1, 0, 0], confidence=0.7)]
    for convention, tps in (("paper", [True]), ("released", [True, True])):
        records: dict[str, MatchRecords] = {}
        match(one, gt2, points, records, convention=convention)
        assert records["reflection"].true_positive == tps
        assert pr_curve(records["reflection"]).recall[-1] == pytest.approx(len(tps) / 2)


def test_released_rotation_miss_is_a_false_positive_and_a_false_negative():
    points = np.random.default_rng(2).normal(size=(200, 3)) * 0.03
    gt = [Rotation([0, 0, 0], [0, 0, 1])]
    records: dict[str, MatchRecords] = {}
    match([Rotation([0, 0, 0], [1, 0, 0], confidence=0.4)], gt, points, records,
          convention="released")  # fmt: skip
    rec = records["rotation"]
    assert rec.true_positive == [False] and rec.num_gt == 1
    assert pr_curve(rec).best_f1 == 0.0


def test_symmetry_errors_add_matches_and_conventions():
    points = np.random.default_rng(4).uniform(-0.05, 0.05, (100, 3))
    gt, pred = _tilted_plane(np.deg2rad(5.0))
    paper = symmetry_errors([pred, gt], [gt], points)
    released = symmetry_errors([pred, gt], [gt], points, "released")
    assert paper.shape == released.shape == (2, 1)
    np.testing.assert_allclose(released, paper / 2, atol=1e-12)
    assert symmetry_errors([], [gt], points).shape == (0, 1)
    rec = MatchRecords.empty()
    add_matches(rec, [None, 0.5], paper, threshold=0.25)
    assert rec.confidences == [0.5, 0.0] and rec.true_positive == [True, False]
    with pytest.raises(ValueError, match="errors must have shape"):
        add_matches(rec, [0.5], paper, threshold=0.25)
    with pytest.raises(ValueError, match="convention"):
        match([pred], [gt], points, {}, convention="toolbox")
    with pytest.raises(ValueError, match="threshold"):
        match([pred], [gt], points, {}, threshold=0.0)
    assert resolve_threshold("paper") == PAPER_THRESHOLD == DEFAULT_THRESHOLDS["paper"]
    assert resolve_threshold("released") == pytest.approx(np.tan(np.deg2rad(15.0)))
    assert set(CONVENTIONS) == set(DEFAULT_THRESHOLDS) == {"paper", "released"}
    merged = MatchRecords([0.1], [True], 1, num_predictions=3)
    merged.extend(rec)
    assert merged.confidences == [0.1, 0.5, 0.0] and merged.num_gt == 2
    assert merged.prediction_count() == 5
