"""Symmetry PR evaluation: matching, the summary, the geometric baseline and the frame loop."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation as ScipyRotation

from symmetrynet.geometry import Reflection, Rotation
from symmetrynet.metrics import PAPER_THRESHOLD
from symmetrynet.predictor import PredictConfig
from ycb_eval import dense_symmetry_error, symmetry_records, symmetry_summary
from ycb_eval.symmetry_eval import (
    baseline_confidence,
    class_records,
    conventions_summary,
    evaluate_symmetries,
    geometric_baseline,
    gt_symmetries,
)
from ycb_tools import registry
from ycb_tools.reader import YCBVideo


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


def test_baseline_confidence():
    assert baseline_confidence(0.0) == 1.0
    assert baseline_confidence(0.025) == pytest.approx(0.5)
    assert baseline_confidence(0.2) == 0.0
    assert baseline_confidence(0.01, max_relative_residual=0.02) == pytest.approx(0.5)


def test_geometric_baseline_finds_the_planes_of_a_box():
    R, t = _pose(5)
    points = _box_points(5, n=1500) @ R.T + t
    found = geometric_baseline(points)
    planes = [s for s in found if isinstance(s, Reflection)]
    assert len(planes) >= 3 and all(0.5 < s.confidence <= 1.0 for s in planes)
    gt = [Reflection(t, R[:, k]) for k in range(3)]
    rec = symmetry_records([found], [gt], [points])["reflection"]
    assert rec.num_gt == 3 and sum(rec.true_positive) == 3


class _Oracle:
    """A predictor returning the GT symmetries of the masked object (it peeks at the frame)."""

    def __init__(self, frames, num_points: int = 120):
        self.config = PredictConfig(num_points=num_points)
        self.frames = frames
        self.calls = []

    def predict(self, rgb, depth, mask, K, seed=0):
        frame = next(f for f in self.frames if f.rgb is rgb)
        class_id = int(np.bincount(frame.label[mask]).argmax())
        self.calls.append((frame.name, class_id, seed))
        name = registry.class_name(class_id)
        return [
            _with_conf(s, 1.0) for s in gt_symmetries(name, frame.R(class_id), frame.t(class_id))
        ]


def test_evaluate_symmetries_on_real_frames_with_an_oracle(ycb_sample_root):
    ds = YCBVideo(ycb_sample_root)
    frames = [ds.frame("0000/000001"), ds.frame("data_syn/000000")]
    oracle = _Oracle(frames)
    ev = evaluate_symmetries(oracle, frames, seed=3)
    # data_syn/000000 holds 005_tomato_soup_can with 35 valid depth pixels (< 50): skipped
    assert ev.objects == 3 + 5 and len(ev.skipped) == 1
    assert ev.skipped[0]["class_id"] == 4 and "fewer than 50" in ev.skipped[0]["reason"]
    assert all(seed == 3 for *_, seed in oracle.calls)
    summary = ev.summary()
    assert summary["skipped"] == 1 and summary["objects"] == 8
    assert summary["reflection"]["ap"] == pytest.approx(1.0)
    assert summary["rotation"]["ap"] == pytest.approx(1.0)  # the tuna can's axis
    assert summary["rotation"]["num_gt"] == 1
    assert ev.baseline_summary() is None

    oracle = _Oracle(frames)
    ev = evaluate_symmetries(oracle, iter(frames), max_objects=2)
    assert ev.objects == 2 and len(oracle.calls) == 2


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


def test_evaluate_symmetries_breaks_down_by_class_for_predictor_and_baseline(ycb_sample_root):
    ds = YCBVideo(ycb_sample_root)
    frames = [ds.frame("0000/000001")]
    ev = evaluate_symmetries(_Oracle(frames), frames, baseline=True, max_objects=2)
    assert ev.objects == 2 and sum(ev.objects_per_class.values()) == 2
    names = [registry.class_name(c) for c in frames[0].class_ids[:2]]
    for s in (ev.summary(), ev.baseline_summary()):
        assert set(s["conventions"]) == {"paper", "released"}
        for c in s["conventions"].values():
            assert sorted(c["per_class"]) == sorted(names)
            for name in names:
                assert c["per_class"][name]["objects"] == 1
                n_ref = len(registry.symmetries(name).reflection_normals)
                assert c["per_class"][name]["reflection"]["num_gt"] == n_ref
    summary = ev.summary()
    for c in summary["conventions"].values():  # the oracle is perfect under both
        if c["reflection"]["num_gt"]:
            assert c["reflection"]["ap"] == pytest.approx(1.0)
    # the headline records (paper, 0.25) are the paper convention pooled
    paper = summary["conventions"]["paper"]
    for kind in ("reflection", "rotation"):
        assert summary[kind] == paper[kind]
    base = ev.baseline_summary()
    assert base["name"] == "geometric"
    assert base["reflection"] == base["conventions"]["paper"]["reflection"]
