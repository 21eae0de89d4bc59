"""symmetrynet.predictor: a trained predictor on a real frame; the inputs and files it refuses."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from symmetrynet.engine.checkpoint import CheckpointError
from symmetrynet.geometry import Reflection
from symmetrynet.model import ModelConfig, SymmetryNet
from symmetrynet.predictor import SymmetryPredictor
from ycb_tools.reader import YCBVideo

SMALL = ModelConfig(color_channels=16, global_dim=64, embed_dim=8)
MUG = 14  # 025_mug, one of the objects of frame 0000/000001 (8, 14, 21)


@pytest.fixture(scope="module")
def frame(ycb_sample_root: Path):
    """The real frame 0000/000001 of the YCB-Video sample."""
    return YCBVideo(ycb_sample_root).frame("0000/000001")


def test_a_checkpoint_gives_back_the_model_it_trained(each_symnet_run):
    predictor = SymmetryPredictor.from_checkpoint(each_symnet_run.folder / "best.pt")
    assert predictor.model.config == each_symnet_run.cfg.model
    assert predictor.model.config.use_rgb == each_symnet_run.cfg.model.use_rgb
    assert predictor.config.num_points == 96


def test_confidences_on_a_real_frame_are_probabilities(each_symnet_run, frame):
    predictor = SymmetryPredictor.from_checkpoint(each_symnet_run.folder / "best.pt")
    found = predictor.predict(frame.rgb, frame.depth, frame.mask(14), frame.K)
    assert all(0.0 <= s.confidence <= 1.0 for s in found)


def _too_few_points(rgb, depth, mask, K):
    tiny = np.zeros_like(mask)
    rows, cols = np.nonzero(mask & (depth > 0))
    tiny[rows[:10], cols[:10]] = True
    return rgb, depth, tiny, K


BAD_INPUTS = {
    "empty_mask": (lambda rgb, d, m, K: (rgb, d, np.zeros_like(m), K), "mask is empty"),
    "nan_depth": (lambda rgb, d, m, K: (rgb, np.where(m, np.nan, d), m, K), "NaN"),
    "no_depth": (lambda rgb, d, m, K: (rgb, np.zeros_like(d), m, K), "0 everywhere inside"),
    "millimetres": (lambda rgb, d, m, K: (rgb, d * 1000, m, K), "millimetres"),
    "cut_rgb": (lambda rgb, d, m, K: (rgb[:100], d, m, K), "depth must be"),
    "zero_K": (lambda rgb, d, m, K: (rgb, d, m, np.zeros((3, 3))), "K"),
    "few_points": (_too_few_points, "fewer than 50"),
}


@pytest.fixture(scope="module")
def untrained() -> SymmetryPredictor:
    """A predictor of the small network's initial weights."""
    return SymmetryPredictor(SymmetryNet(SMALL))


@pytest.mark.parametrize("case", list(BAD_INPUTS))
def test_bad_inputs_are_refused_by_name(case: str, frame, untrained):
    change, message = BAD_INPUTS[case]
    args = change(frame.rgb, frame.depth, frame.mask(8), frame.K)
    with pytest.raises(ValueError, match=message):
        untrained.predict(*args)


def test_a_corrupt_checkpoint_raises_checkpoint_error(tmp_path: Path, refused):
    path = tmp_path / "bad.pt"
    path.write_bytes(b"not a checkpoint")
    refused(
        CheckpointError,
        lambda: SymmetryPredictor.from_checkpoint(path),
        str(path),
        "not a readable checkpoint",
    )


@pytest.mark.parametrize(
    "case", ["other model", "truncated", "missing file", "weights of another config", "no config"]
)
def test_unusable_checkpoints_are_refused_naming_the_file(tiny_checkpoints, refused, case):
    path, expected = tiny_checkpoints.bad["symnet", case]
    call = SymmetryPredictor.from_checkpoint
    message = refused(CheckpointError, lambda: call(path), str(path), expected)
    if case == "other model":  # names both kinds
        assert "holds a 'densefusion_sym' model, expected 'symmetrynet'" in message


# --------------------------------------------------------------------------------------------
# The bad arrays users pass (tests/conftest.py ``bad_arrays``), each refused in one line


def _predict(predictor, bad_arrays, rgb=None, depth=None, mask=None, K=None):
    """``predictor.predict`` of the mug of the frame, with the arrays given replacing its own."""
    f = bad_arrays.frame
    return predictor.predict(
        f.rgb if rgb is None else rgb,
        f.depth if depth is None else depth,
        f.mask(MUG) if mask is None else mask,
        f.K if K is None else K,
    )


@pytest.mark.parametrize(
    "case", ["NaN outside the mask", "raw uint16 values", "metres / 10000", "inf", "negative"]
)
def test_bad_depth_arrays(untrained, bad_arrays, refused, case):
    depth, problem = bad_arrays.depth[case]
    message = refused(ValueError, lambda: _predict(untrained, bad_arrays, depth=depth), problem)
    assert "depth" in message


@pytest.mark.parametrize("case", ["RGBA array", "grayscale array", "2-channel array", "float RGB"])
def test_colour_arrays_must_be_rgb_uint8(untrained, bad_arrays, refused, case):
    rgb = bad_arrays.rgb[case]
    refused(ValueError, lambda: _predict(untrained, bad_arrays, rgb=rgb), "rgb must be (H, W, 3)")


@pytest.mark.parametrize("case", ["NaN cx", "fx = 0", "tiny f", "2x3"])
def test_bad_intrinsics_arrays(untrained, bad_arrays, refused, case):
    K, problem = bad_arrays.K[case]
    refused(ValueError, lambda: _predict(untrained, bad_arrays, K=K), "K ", problem)


def test_a_one_pixel_mask_is_too_few_points(untrained, bad_arrays, refused):
    one = bad_arrays.one
    refused(ValueError, lambda: _predict(untrained, bad_arrays, mask=one), "fewer than 50")


def test_the_refinement_settings_reach_the_refinement(untrained, frame, monkeypatch):
    """``refine_sample``, ``refine_evaluations`` and ``plane_axis_sample`` are what the
    refinement and the axes from planes run with."""
    from symmetrynet import predictor as module

    seen = []

    def refine(points, found, sample, evaluations, **kw):
        seen.append(("refine", sample, evaluations))
        return list(found)

    def axes(points, found, centre, support, sample, evaluations, **kw):
        seen.append(("axes", sample, evaluations))
        return []

    monkeypatch.setattr(module, "refine_symmetries", refine)
    monkeypatch.setattr(module, "axes_from_planes", axes)
    cfg = untrained.config
    monkeypatch.setattr(untrained, "config", module.PredictConfig(
        **{**cfg.__dict__, "refine_sample": 123, "refine_evaluations": 7, "plane_axis_sample": 45}
    ))  # fmt: skip
    monkeypatch.setattr(
        module, "aggregate", lambda *a, **k: [Reflection(np.zeros(3), np.eye(3)[0], 0.5)]
    )
    untrained.predict(frame.rgb, frame.depth, frame.mask(MUG), frame.K)
    assert ("refine", 123, 7) in seen and ("axes", 45, 7) in seen
