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
    """``refine_method``, ``refine_sample``, ``refine_iterations``, ``refine_evaluations``,
    ``plane_axis_sample`` and ``plane_axis_iterations`` are what the refinement and the axes
    from planes run with; the axes come from the refined planes."""
    from symmetrynet import predictor as module

    seen = []

    refined = Reflection(np.zeros(3), np.eye(3)[1], 0.5)

    def refine(points, found, sample, evaluations, method, iterations, **kw):
        seen.append(("refine", sample, evaluations, method, iterations))
        return [refined]

    def axes(points, found, centre, support, sample, evaluations, method, iterations, **kw):
        seen.append(("axes", sample, evaluations, method, iterations, found == [refined]))
        return []

    monkeypatch.setattr(module, "refine_symmetries", refine)
    monkeypatch.setattr(module, "axes_from_planes", axes)
    cfg = untrained.config
    changes = {"refine_sample": 123, "refine_evaluations": 7, "plane_axis_sample": 45,
               "refine_method": "nelder-mead", "refine_iterations": 3,
               "plane_axis_iterations": 2}  # fmt: skip
    monkeypatch.setattr(untrained, "config", module.PredictConfig(**{**cfg.__dict__, **changes}))
    monkeypatch.setattr(
        module, "aggregate", lambda *a, **k: [Reflection(np.zeros(3), np.eye(3)[0], 0.5)]
    )
    untrained.predict(frame.rgb, frame.depth, frame.mask(MUG), frame.K)
    assert ("refine", 123, 7, "nelder-mead", 3) in seen
    assert ("axes", 45, 7, "nelder-mead", 2, True) in seen


def test_planes_and_axes_are_refined_at_their_own_caps(untrained, frame, monkeypatch):
    """Planes are refined at ``refine_cap``, rotation axes and the axes from planes at
    ``refine_axis_cap``; each keeps its place in the list."""
    from symmetrynet import predictor as module
    from symmetrynet.geometry import Rotation

    plane = Reflection(np.zeros(3), np.eye(3)[2], 0.5)  # across the axis: not implied by it
    axis = Rotation(np.zeros(3), np.eye(3)[2], 0, 0.6)
    calls = []

    def refine(points, found, cap, **kw):
        calls.append(("refine", [type(f).__name__ for f in found], cap))
        return [type(f)(f.point + 1.0, *([f.normal] if isinstance(f, Reflection)
                                         else [f.axis, f.order]), f.confidence)
                for f in found]  # fmt: skip

    def axes(points, found, centre, support, cap, **kw):
        calls.append(("axes", cap))
        return []

    monkeypatch.setattr(module, "refine_symmetries", refine)
    monkeypatch.setattr(module, "axes_from_planes", axes)
    monkeypatch.setattr(module, "aggregate", lambda *a, **k: [axis, plane])
    cfg = module.PredictConfig(**{**untrained.config.__dict__, "verify": False,
                                  "refine_cap": 0.004, "refine_axis_cap": 0.012})  # fmt: skip
    monkeypatch.setattr(untrained, "config", cfg)
    out = untrained.predict(frame.rgb, frame.depth, frame.mask(MUG), frame.K)
    assert calls == [("refine", ["Reflection"], 0.004), ("refine", ["Rotation"], 0.012),
                     ("axes", 0.012)]  # fmt: skip
    assert [type(s).__name__ for s in out] == ["Rotation", "Reflection"]
    assert all(np.allclose(s.point, 1.0) for s in out)
    assert module.PredictConfig().refine_cap == 0.005
    assert module.PredictConfig().refine_axis_cap == 0.01


def test_only_confident_symmetries_are_refined(untrained, frame, monkeypatch):
    """Aggregated symmetries below ``refine_min_confidence`` are kept as aggregated, in their
    place in the list; the others are refined."""
    from symmetrynet import predictor as module

    weak = Reflection(np.zeros(3), np.eye(3)[0], 0.01)
    strong = Reflection(np.zeros(3), np.eye(3)[1], 0.5)
    moved = Reflection(np.ones(3), np.eye(3)[2], 0.5)
    asked = []

    def refine(points, found, **kw):
        asked.append(list(found))
        return [moved for _ in found]

    monkeypatch.setattr(module, "refine_symmetries", refine)
    monkeypatch.setattr(module, "aggregate", lambda *a, **k: [weak, strong])
    cfg = module.PredictConfig(**{**untrained.config.__dict__, "plane_axes": False,
                                  "verify": False, "refine_min_confidence": 0.05})  # fmt: skip
    monkeypatch.setattr(untrained, "config", cfg)
    out = untrained.predict(frame.rgb, frame.depth, frame.mask(MUG), frame.K)
    assert asked == [[strong]] and out == [weak, moved]


def test_bad_refinement_settings_are_named():
    from symmetrynet.predictor import PredictConfig, predict_config_from_dict

    with pytest.raises(ValueError, match="refine_method must be one of .*'newton'"):
        PredictConfig(refine_method="newton")
    with pytest.raises(ValueError, match="refine_iterations must be >= 1, got 0"):
        predict_config_from_dict({"refine_iterations": 0})
    with pytest.raises(ValueError, match="plane_axis_iterations must be >= 1, got -1"):
        PredictConfig(plane_axis_iterations=-1)
    with pytest.raises(ValueError, match=r"refine_min_confidence must be in \[0, 1\], got 2"):
        PredictConfig(refine_min_confidence=2)
    assert PredictConfig().refine_method == "point-to-plane"


def test_the_depth_gate_drops_the_background_a_mask_edge_holds(untrained, frame, monkeypatch):
    """A real mask's edge holds the background's depth: with ``depth_gate`` the network sees
    only the points near the mask's median depth, without it every valid point."""
    import symmetrynet.predictor as module

    depth = np.asarray(frame.depth, np.float32).copy()
    mask = frame.mask(MUG)
    rows, cols = np.nonzero(mask & (depth > 0))
    depth[rows[::5], cols[::5]] = 2.5  # a fifth of the mask on a far wall
    seen = []
    run = module.SymmetryPredictor._run

    def spy(self, *args, **kwargs):
        obs, *rest = run(self, *args, **kwargs)
        seen.append(obs.points[:, 2].max())
        return (obs, *rest)

    monkeypatch.setattr(module.SymmetryPredictor, "_run", spy)
    for gate in (0.0, 0.1):
        cfg = module.PredictConfig(**{**untrained.config.__dict__, "depth_gate": gate})
        monkeypatch.setattr(untrained, "config", cfg)
        untrained.predict(frame.rgb, depth, mask, frame.K)
    median = float(np.median(frame.depth[mask & (frame.depth > 0)]))
    assert seen[0] > 2.4, seen
    assert seen[1] < median + 0.1, (seen, median)


def test_a_negative_depth_gate_is_named():
    from symmetrynet.predictor import PredictConfig

    with pytest.raises(ValueError, match="depth_gate must be >= 0 metres, got -0.1"):
        PredictConfig(depth_gate=-0.1)
