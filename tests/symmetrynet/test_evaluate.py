"""symmetrynet.evaluate: the predictor and the geometric baseline over the GT objects of
frames."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import trimesh
from scipy.spatial.transform import Rotation as ScipyRotation

from symmetrynet.evaluate import baseline_confidence, evaluate_symmetries, geometric_baseline
from symmetrynet.geometry import Reflection
from symmetrynet.predictor import PredictConfig
from ycb_eval import symmetry_records
from ycb_eval.symmetry_eval import gt_symmetries
from ycb_tools import registry
from ycb_tools.reader import YCBVideo


def test_baseline_confidence():
    assert baseline_confidence(0.0) == 1.0
    assert baseline_confidence(0.025) == pytest.approx(0.5)
    assert baseline_confidence(0.2) == 0.0
    assert baseline_confidence(0.01, max_relative_residual=0.02) == pytest.approx(0.5)


def test_geometric_baseline_finds_the_planes_of_a_box():
    R = ScipyRotation.random(random_state=5).as_matrix()
    t = np.array([0.05, -0.03, 0.8])
    box = trimesh.creation.box(extents=(0.16, 0.10, 0.04))
    points = trimesh.sample.sample_surface(box, 1500, seed=5)[0] @ R.T + t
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
            replace(s, confidence=1.0)
            for s in gt_symmetries(name, frame.R(class_id), frame.t(class_id))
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
