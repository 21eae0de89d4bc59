"""symmetrynet.cli: ``symnet predict`` on real frames, its checkpoint errors, ``symnet export``."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch

from symmetrynet.cli import main
from symmetrynet.engine.checkpoint import load_checkpoint, save_checkpoint
from symmetrynet.predictor import SymmetryPredictor
from symmetrynet.viz import draw_symmetries
from ycb_tools.reader import YCBVideo

FRAMES = {8: "0000/000001", 21: "0000/000002"}
"""class id -> the real sample frame ``symnet predict`` runs on."""


@pytest.fixture(scope="module")
def predicted(symnet_run, ycb_sample_root: Path, tmp_path_factory) -> dict:
    """class id -> (exit code, JSON file, PNG file) of ``symnet predict --out --viz`` with the
    trained run's ``best.pt`` on each of ``FRAMES``."""
    out_dir = tmp_path_factory.mktemp("predict")
    ckpt = str(symnet_run.folder / "best.pt")
    results = {}
    for cid, frame in FRAMES.items():
        out, viz = out_dir / f"{cid}.json", out_dir / f"{cid}.png"
        argv = ["predict", "--checkpoint", ckpt, "--root", str(ycb_sample_root), "--frame", frame]
        code = main([*argv, "--class-id", str(cid), "--out", str(out), "--viz", str(viz)])
        results[cid] = (code, out, viz)
    return results


@pytest.fixture(scope="module")
def expected(symnet_run, ycb_sample_root: Path) -> dict:
    """class id -> (frame, symmetries) the run's predictor finds itself on each of ``FRAMES``."""
    predictor = SymmetryPredictor.load(symnet_run.folder / "best.pt")
    out = {}
    for cid, name in FRAMES.items():
        frame = YCBVideo(ycb_sample_root).frame(name)
        out[cid] = (frame, predictor.predict(frame.rgb, frame.depth, frame.mask(cid), frame.K))
    return out


@pytest.mark.parametrize("cid", list(FRAMES))
def test_predict_exits_0(predicted, cid: int):
    assert predicted[cid][0] == 0


@pytest.mark.parametrize("cid", list(FRAMES))
def test_predict_writes_the_predictors_symmetries(predicted, expected, cid: int):
    data = json.loads(predicted[cid][1].read_text())
    assert list(data) == ["symmetries"]
    for s in data["symmetries"]:
        assert s["type"] in ("reflection", "rotation") and len(s["point"]) == 3
    _, found = expected[cid]
    assert data["symmetries"] == json.loads(json.dumps([s.to_dict() for s in found]))


@pytest.mark.parametrize("cid", list(FRAMES))
def test_predict_draws_the_symmetries_over_the_frame(predicted, expected, cid: int):
    png = predicted[cid][2].read_bytes()
    assert png.startswith(b"\x89PNG")
    frame, found = expected[cid]
    image = cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_COLOR)[..., ::-1]
    assert image.shape == frame.rgb.shape
    drawn = draw_symmetries(frame.rgb, frame.depth, frame.mask(cid), frame.K, found)
    np.testing.assert_array_equal(image, drawn)


def _other_kind(path: Path) -> None:
    save_checkpoint(path, "densefusion", {"model": {}})


BAD_CHECKPOINTS = {
    "missing": (None, "not found"),
    "corrupt": (lambda path: path.write_bytes(b"not a checkpoint"), "not a readable checkpoint"),
    "other_kind": (_other_kind, "holds a 'densefusion' model"),
}


@pytest.mark.parametrize("case", list(BAD_CHECKPOINTS))
def test_predict_with_a_bad_checkpoint_exits_2_naming_it(
    case: str, tmp_path: Path, ycb_sample_root: Path, capsys
):
    make, message = BAD_CHECKPOINTS[case]
    path = tmp_path / f"{case}.pt"
    if make is not None:
        make(path)
    base = ["predict", "--root", str(ycb_sample_root), "--frame", "0000/000001", "--class-id", "8"]
    assert main([*base, "--checkpoint", str(path)]) == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err


def test_predict_depth_gate_reaches_the_predictor(
    symnet_run, ycb_sample_root: Path, tmp_path: Path, loaded_depth_gates
):
    seen = loaded_depth_gates
    base = ["predict", "--checkpoint", str(symnet_run.folder / "best.pt"), "--root",
            str(ycb_sample_root), "--frame", "0000/000001", "--class-id", "8"]  # fmt: skip
    assert main([*base, "--depth-gate", "0.07", "--out", str(tmp_path / "a.json")]) == 0
    assert main([*base, "--out", str(tmp_path / "b.json")]) == 0
    saved = SymmetryPredictor.from_checkpoint(symnet_run.folder / "best.pt").config.depth_gate
    assert seen == [0.07, saved]


def test_predict_refuses_a_negative_depth_gate(ycb_sample_root: Path, capsys):
    base = ["predict", "--root", str(ycb_sample_root), "--frame", "0000/000001", "--class-id", "8"]
    with pytest.raises(SystemExit) as exit_info:
        main([*base, "--depth-gate", "-1"])
    assert exit_info.value.code == 2
    assert "--depth-gate" in capsys.readouterr().err


# ---------------------------------------------------------------------------- symnet export


@pytest.fixture(scope="module")
def exported(symnet_run, tmp_path_factory) -> tuple[int, Path]:
    """(exit code, weights file) of ``symnet export --inference-defaults`` of the run's
    ``last.pt``."""
    out = tmp_path_factory.mktemp("export") / "weights.pt"
    args = ["export", "--checkpoint", str(symnet_run.folder / "last.pt"), "--out", str(out)]
    return main([*args, "--inference-defaults"]), out


def test_export_exits_0(exported):
    assert exported[0] == 0


def test_export_keeps_only_the_inference_entries(exported):
    data = load_checkpoint(exported[1], "symmetrynet")
    assert set(data) == {"kind", "config", "model", "val", "epoch"}  # no optimiser, no RNG
    assert data["epoch"] == 0


def test_export_writes_half_weights(exported):
    data = load_checkpoint(exported[1], "symmetrynet")
    assert all(v.dtype == torch.float16 for v in data["model"].values() if v.is_floating_point())


def test_export_with_inference_defaults_takes_this_versions_verification(exported):
    data = load_checkpoint(exported[1], "symmetrynet")
    assert data["config"]["predict"]["verification"] == {
        "margin": 0.01, "max_fraction": 0.05, "window": 5, "single_thread": True,
    }  # fmt: skip
    assert data["config"]["predict"]["num_points"] == 96  # the sample sizes stay


def test_exported_half_weights_predict_the_same(exported, symnet_run, symnet_batch):
    batch = symnet_batch
    full = SymmetryPredictor.from_checkpoint(symnet_run.folder / "last.pt").model
    half = SymmetryPredictor.from_checkpoint(exported[1]).model
    with torch.no_grad():
        a = full(batch.img, batch.points, batch.choose, matches=False)
        b = half(batch.img, batch.points, batch.choose, matches=False)
    torch.testing.assert_close(b.ref_normal, a.ref_normal, atol=0.02, rtol=0)
    torch.testing.assert_close(b.centre, a.centre, atol=2e-3, rtol=0)


def test_exported_weights_are_smaller_than_the_checkpoint(exported, symnet_run):
    size = (symnet_run.folder / "last.pt").stat().st_size
    assert exported[1].stat().st_size < 0.6 * size
