"""symmetrynet.predictor: a trained predictor on a real frame; the inputs and files it refuses."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from symmetrynet.engine.checkpoint import CheckpointError
from symmetrynet.model import ModelConfig, SymmetryNet
from symmetrynet.predictor import SymmetryPredictor
from ycb_tools.reader import YCBVideo

SMALL = ModelConfig(color_channels=16, global_dim=64, embed_dim=8)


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


def test_a_corrupt_checkpoint_raises_checkpoint_error(tmp_path: Path):
    (tmp_path / "bad.pt").write_bytes(b"not a checkpoint")
    with pytest.raises(CheckpointError, match="not a readable checkpoint"):
        SymmetryPredictor.from_checkpoint(tmp_path / "bad.pt")
