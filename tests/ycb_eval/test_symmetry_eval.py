"""ycb_eval.symmetry_eval: matching, the summary per type, class and convention."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation as ScipyRotation

from symmetrynet.geometry import Reflection, Rotation
from ycb_eval import dense_symmetry_error, symmetry_records, symmetry_summary
from ycb_eval.symmetry_eval import class_records, conventions_summary, gt_symmetries
from ycb_eval.symmetry_metrics import PAPER_THRESHOLD


def _pose(seed: int) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    R = ScipyRotation.random(random_state=seed).as_matrix()
    return R, rng.uniform(-0.2, 0.2, 3) + np.array([0.0, 0.0, 0.8])


def _box_points(seed: int, size=(0.16, 0.10, 0.04), n: int = 600) -> np.ndarray:
    """Points on the surface of an axis-aligned box centred at the origin (metres)."""
    rng = np.random.default_rng(seed)
    half = np.asarray(size) / 2
    p = rng.uniform(-half, half, (n, 3))
    axis = rng.integers(0, 3, n)
    p[np.arange(n), axis] = half[axis] * rng.choice([-1.0, 1.0], n)
    return p


def _with_conf(sym, c: float):
    if isinstance(sym, Reflection):
        return Reflection(sym.point, sym.normal, c)
    return Rotation(sym.point, sym.axis, sym.order, c)


def test_perfect_predictions_give_ap_and_best_f1_of_one():
    preds, gts, pts = [], [], []
    for k, name in enumerate(("003_cracker_box", "024_bowl", "005_tomato_soup_can", "025_mug")):
        R, t = _pose(k)
        gt = gt_symmetries(name, R, t)
        pts.append(_box_points(k) @ R.T + t)
        gts.append(gt)
        # a prediction with its normal / axis flipped is the same symmetry
        preds.append([_with_conf(g, 1.0) for g in gt[::-1]])
        if k == 0:
            g = preds[-1][0]
            preds[-1][0] = Reflection(g.point, -g.normal, 1.0)
    records = symmetry_records(preds, gts, pts)
    summary = symmetry_summary(records)
    assert set(summary) == {"reflection", "rotation"}
    for kind in ("reflection", "rotation"):
        e = summary[kind]
        assert e["ap"] == pytest.approx(1.0) and e["best_f1"] == pytest.approx(1.0)
        assert e["precision"] == e["recall"] == pytest.approx(1.0)
        assert {"ap", "best_f1", "precision", "recall", "threshold", "curve"} <= set(e)
    # reflections 3 + 0 + 1 + 1, rotation axes 0 + 1 + 1 + 0
    assert summary["reflection"]["num_gt"] == 5 and summary["rotation"]["num_gt"] == 2


def test_a_confident_false_positive_lowers_ap_by_the_expected_amount():
    R, t = _pose(3)
    gt = gt_symmetries("003_cracker_box", R, t)[:2]  # two GT planes
    points = _box_points(3) @ R.T + t
    good0, good1 = gt
    tilt = ScipyRotation.from_rotvec([0.0, 0.0, np.pi / 4]).as_matrix()
    wrong = Reflection(good0.point, R @ tilt @ R.T @ good0.normal, 0.9)
    assert dense_symmetry_error(wrong, good0, points) > PAPER_THRESHOLD
    assert dense_symmetry_error(wrong, good1, points) > PAPER_THRESHOLD
    preds = [[wrong, _with_conf(good0, 0.8), _with_conf(good1, 0.7)]]
    rec = symmetry_records(preds, [gt], [points])["reflection"]
    assert rec.true_positive == [False, True, True] and rec.num_gt == 2
    e = symmetry_summary({"reflection": rec})["reflection"]
    # precision 0, 1/2, 2/3 at recall 0, 1/2, 1: interpolated AP = 2/3; best F1 at conf 0.7
    assert e["ap"] == pytest.approx(2 / 3)
    assert e["best_f1"] == pytest.approx(0.8) and e["threshold"] == pytest.approx(0.7)
    # with the stricter threshold of 0 nothing matches
    with pytest.raises(ValueError, match="threshold"):
        symmetry_records(preds, [gt], [points], threshold=0.0)


def test_symmetry_records_checks_lengths_and_always_has_both_types():
    with pytest.raises(ValueError, match="one entry per object"):
        symmetry_records([[]], [], [np.zeros((5, 3))])
    records = symmetry_records([], [], [])
    assert set(records) == {"reflection", "rotation"}
    summary = symmetry_summary(records)
    assert summary["rotation"]["ap"] == 0.0 and summary["rotation"]["curve"]["recall"] == []


def test_per_class_records_and_both_conventions():
    preds, gts, pts, names = [], [], [], []
    for k, name in enumerate(("003_cracker_box", "003_cracker_box", "024_bowl")):
        R, t = _pose(10 + k)
        gt = gt_symmetries(name, R, t)
        pts.append(_box_points(k) @ R.T + t)
        gts.append(gt)
        names.append(name)
        preds.append([_with_conf(g, 0.9) for g in gt])
    # a second, less confident copy of one cracker-box plane: a paper FP, no released FP
    preds[0].append(_with_conf(gts[0][0], 0.5))
    by_conv = class_records(preds, gts, pts, names)
    assert set(by_conv) == {"paper", "released"}
    objects = {"003_cracker_box": 2, "024_bowl": 1}
    summary = conventions_summary(by_conv, objects)
    paper, released = summary["paper"], summary["released"]
    assert paper["error_threshold"] == PAPER_THRESHOLD
    assert released["error_threshold"] == pytest.approx(np.tan(np.deg2rad(15)))
    assert "rho" in paper["normaliser"] and "T_gt(P) - P" in released["normaliser"]
    assert list(paper["per_class"]) == ["003_cracker_box", "024_bowl"]
    box = paper["per_class"]["003_cracker_box"]
    assert box["objects"] == 2 and box["reflection"]["objects"] == 2
    assert box["reflection"]["num_gt"] == 6 and box["reflection"]["num_predictions"] == 7
    assert box["rotation"]["num_gt"] == 0 and box["rotation"]["ap"] == 0.0
    # paper: 6 TP at 0.9 then the FP at 0.5 -> AP 1, best F1 1; released: no FP at all
    assert box["reflection"]["ap"] == pytest.approx(1.0)
    np.testing.assert_allclose(paper["reflection"]["curve"]["precision"], [1.0, 6 / 7])
    assert released["reflection"]["curve"]["precision"] == pytest.approx([1.0])
    assert "curve" not in box["reflection"] and "curve" in paper["reflection"]
    bowl = released["per_class"]["024_bowl"]
    assert bowl["rotation"]["num_gt"] == 1 and bowl["rotation"]["best_f1"] == pytest.approx(1.0)
    assert bowl["reflection"]["num_gt"] == 0
    # pooled over classes = scoring all objects at once
    for convention in ("paper", "released"):
        pooled = symmetry_summary(symmetry_records(preds, gts, pts, None, convention))
        for kind in ("reflection", "rotation"):
            assert summary[convention][kind] == pooled[kind]
    with pytest.raises(ValueError, match="one entry per object"):
        class_records(preds, gts, pts, names[:2])
