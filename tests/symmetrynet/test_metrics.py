"""Symmetry PR: matching by dense error, precision/recall over confidence, AP and best F1."""

from __future__ import annotations

import numpy as np
import pytest

from symmetrynet.geometry import Reflection, Rotation
from symmetrynet.metrics import MatchRecords, match, pr_curve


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
