"""Tests of the shipped SymmetryNet weights (symmetrynet/weights/symmetrynet_ycb.pt): they load
with weights_only, predict on a real YCB-Video frame and on rendered frames, and find the GT
planes of a fixed rendered box; ``symnet predict`` uses them when no checkpoint is given."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from symmetrynet.engine.checkpoint import load_checkpoint
from symmetrynet.geometry import Reflection, dense_symmetry_error
from symmetrynet.predictor import CHECKPOINT_KIND, PRETRAINED, SymmetryPredictor
from ycb_eval.symmetry_eval import gt_symmetries
from ycb_tools import registry
from ycb_tools.observation import observe_object
from ycb_tools.reader import YCBVideo


@pytest.fixture(scope="module")
def predictor() -> SymmetryPredictor:
    return SymmetryPredictor.pretrained()


def _errors(found, gt, points) -> list[float]:
    """Per prediction, its dense error to the nearest GT symmetry of its type (inf: none)."""
    out = []
    for s in found:
        same = [dense_symmetry_error(s, g, points) for g in gt if type(g) is type(s)]
        out.append(min(same, default=float("inf")))
    return out


def test_shipped_weights_are_small_and_load_weights_only(predictor):
    """float16 in the file (2.4 MB; against float32, best F1 reflection / rotation 0.790 /
    0.895 both on the real development frames, 0.585 / 0.784 against 0.583 / 0.784 on the
    realistic renders, 0.683 / 0.886 against 0.687 / 0.886 on the random-look renders), run
    in float32, with the planes refined at 5 mm and the axes at 1 cm."""
    assert PRETRAINED.stat().st_size <= 20e6
    data = load_checkpoint(PRETRAINED, CHECKPOINT_KIND)  # torch.load(weights_only=True)
    assert "optimizer" not in data and "rng" not in data
    floats = [v for v in data["model"].values() if v.is_floating_point()]
    assert floats and all(v.dtype == torch.float16 for v in floats)
    assert all(p.dtype == torch.float32 for p in predictor.model.parameters())
    cfg = predictor.config
    assert cfg.verify and cfg.refine and cfg.aggregation.method == "slot"
    assert cfg.num_points == 1000
    assert (cfg.refine_cap, cfg.refine_axis_cap) == (0.005, 0.01)


def test_real_frame(predictor, ycb_sample_root):
    """Real YCB-Video frame 0000/000001: the gelatin box's most confident plane is one of
    its GT planes."""
    frame = YCBVideo(ycb_sample_root).frame("0000/000001")
    cid = 8  # 009_gelatin_box
    found = predictor.predict(frame.rgb, frame.depth, frame.mask(cid), frame.K)
    assert found and all(0.0 <= s.confidence <= 1.0 for s in found)
    obs = observe_object(frame.rgb, frame.depth, frame.K, frame.mask(cid), 1000, 160,
                         np.random.default_rng(0))  # fmt: skip
    gt = gt_symmetries(registry.CLASS_NAMES[cid - 1], frame.R(cid), frame.t(cid))
    best = max(found, key=lambda s: s.confidence)
    assert isinstance(best, Reflection)
    assert _errors([best], gt, obs.points)[0] < 0.25


@pytest.fixture(scope="module")
def rendered(render_dataset, tmp_path_factory) -> Path:
    names = ("003_cracker_box", "008_pudding_box", "061_foam_brick", "005_tomato_soup_can")
    return render_dataset(tmp_path_factory.mktemp("pretrained") / "data", names, 4, 21)


def _box_planes(predictor, dataset: YCBVideo, name: str) -> list[float]:
    """The dense errors of the planes predicted for the cracker box of a frame."""
    frame = dataset.frame(name)
    cid = dataset.class_names.index("003_cracker_box") + 1
    mask = frame.label == cid
    found = predictor.predict(frame.rgb, frame.depth, mask, frame.K)
    obs = observe_object(frame.rgb, frame.depth, frame.K, mask, 1000, 160,
                         np.random.default_rng(0))  # fmt: skip
    gt = gt_symmetries("003_cracker_box", frame.R(cid), frame.t(cid))
    return _errors([s for s in found if isinstance(s, Reflection)], gt, obs.points)


def test_rendered_box_gets_its_gt_planes(predictor, rendered):
    """A fixed seeded frame: every plane predicted for the cracker box is one of its three GT
    planes; in each of the four frames at least two of its planes are found."""
    dataset = YCBVideo(rendered)
    errors = _box_planes(predictor, dataset, "data_syn/000000")
    assert len(errors) == 3 and max(errors) < 0.25, errors
    for name in dataset.frame_names():
        errors = _box_planes(predictor, dataset, name)
        assert sum(e < 0.25 for e in errors) >= 2, (name, errors)


def test_rendered_frames_predict(predictor, rendered):
    dataset = YCBVideo(rendered)
    hits = total = 0
    for name in dataset.frame_names():
        frame = dataset.frame(name)
        for cid in frame.class_ids:
            mask = frame.label == cid
            found = predictor.predict(frame.rgb, frame.depth, mask, frame.K)
            obs = observe_object(frame.rgb, frame.depth, frame.K, mask, 1000, 160,
                                 np.random.default_rng(0))  # fmt: skip
            gt = gt_symmetries(dataset.class_names[cid - 1], frame.R(cid), frame.t(cid))
            hits += sum(e < 0.25 for e in _errors(found, gt, obs.points))
            total += len(gt)
    assert total >= 20 and hits >= 0.5 * total, (hits, total)


def test_symnet_predict_without_checkpoint(ycb_sample_root, tmp_path: Path):
    from symmetrynet.cli import main

    out = tmp_path / "sym.json"
    argv = ["predict", "--root", str(ycb_sample_root), "--frame", "0000/000001", "--class-id"]
    assert main([*argv, "21", "--out", str(out)]) == 0
    found = json.loads(out.read_text())["symmetries"]
    assert found and {s["type"] for s in found} <= {"reflection", "rotation"}
