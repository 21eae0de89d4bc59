"""The bad inputs users really produce, swept through every command line and public entry point.

Each case must fail cleanly. A command exits with status 2 and one stderr line ``PROG COMMAND:
error: MESSAGE`` naming the problem and the file or flag, without a traceback (``ycb-tools
check`` reports problems on stdout and exits 1, as documented); a library entry point raises a
ValueError subclass (YCBFormatError, CheckpointError) naming the file or argument. Nothing is
left behind: the output a command names does not exist afterwards and its folder lists the same
files as before (no temporary files).

Chosen behaviours tested here: RGBA colour files are read with the alpha channel dropped;
grayscale files (with or without alpha) are refused; a --label or mask too small to sample is
reported as "not estimated" by ``dfsym predict`` (exit 0), as the README documents.

Training commands must refuse their input before training starts: iterating a DataLoader raises
:class:`TrainingStarted` in this module.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import cv2
import numpy as np
import pytest
import scipy.io
import torch
from PIL import Image

from densefusion_sym.build import CHECKPOINT_KIND as DFSYM_KIND
from densefusion_sym.build import build_model
from densefusion_sym.cli import main as dfsym_main
from densefusion_sym.config import TrainConfig as PoseTrainConfig
from densefusion_sym.estimator import PoseEstimator
from symmetrynet.cli import main as symnet_main
from symmetrynet.config import TrainConfig as SymTrainConfig
from symmetrynet.engine.checkpoint import CheckpointError, load_checkpoint, save_checkpoint
from symmetrynet.model import ModelConfig, SymmetryNet
from symmetrynet.predictor import CHECKPOINT_KIND as SYMNET_KIND
from symmetrynet.predictor import SymmetryPredictor
from ycb_eval.cli import main as eval_main
from ycb_tools import YCBFormatError
from ycb_tools.cli import main as tools_main
from ycb_tools.dataset import PoseDataset, SampleConfig
from ycb_tools.files import write_bytes_atomic
from ycb_tools.reader import YCBVideo, read_color, read_depth, read_intrinsics, read_mask
from ycb_tools.synth import SynthConfig

MAINS = {"symnet": symnet_main, "dfsym": dfsym_main, "ycb-eval": eval_main, "ycb-tools": tools_main}
FRAME = "0000/000001"
SMALL = ModelConfig(color_channels=16, global_dim=32, embed_dim=4)
MUG = 14  # 025_mug, one of the objects of frame 0000/000001 (8, 14, 21)
IS_ROOT = hasattr(os, "geteuid") and os.geteuid() == 0


class TrainingStarted(Exception):
    """A training command iterated a DataLoader: it did not refuse its bad input first."""


@pytest.fixture(autouse=True)
def no_training(monkeypatch):
    def refuse(self):
        raise TrainingStarted("training started although the input is bad")

    monkeypatch.setattr(torch.utils.data.DataLoader, "__iter__", refuse)


# --------------------------------------------------------------------------------------------
# What the cases use: files written once per module


def _truncate(path: Path, to: Path | None = None) -> Path:
    """The first half of ``path``'s bytes, in ``to`` (default: in place)."""
    data = path.read_bytes()
    (to or path).write_bytes(data[: len(data) // 2])
    return to or path


def _png(path: Path, image: np.ndarray) -> Path:
    assert cv2.imwrite(str(path), image), path
    return path


INTRINSICS = {
    "fx = 0": ('{"fx": 0, "fy": 1067.5, "cx": 313.0, "cy": 241.3}', "positive focal lengths"),
    "negative fy": ('{"fx": 1066.8, "fy": -5, "cx": 313.0, "cy": 241.3}', "positive focal"),
    "NaN fx": ('{"fx": NaN, "fy": 1067.5, "cx": 313.0, "cy": 241.3}', "non-finite"),
    "null fx": ('{"fx": null, "fy": 1067.5, "cx": 313.0, "cy": 241.3}', "must be numbers"),
    "text fx": ('{"fx": "f", "fy": 1067.5, "cx": 313.0, "cy": 241.3}', "must be numbers"),
    "singular K": ('{"K": [[1066.8, 0, 313], [0, 1067.5, 241.3], [0, 0, 0]]}', "last row"),
    "tiny focal lengths": ('{"fx": 1e-6, "fy": 1e-6, "cx": 313.0, "cy": 241.3}', "not invertible"),
    "K 2x3": ('{"K": [[1066.8, 0, 313], [0, 1067.5, 241.3]]}', "3x3"),
    "ragged K": ('{"K": [[1066.8, 0, 313], [0, 1067.5], [0, 0, 1]]}', "3x3 array of numbers"),
    "missing cy": ('{"fx": 1066.8, "fy": 1067.5, "cx": 313.0}', "missing cy"),
    "not JSON": ("fx=1066.8 fy=1067.5", "not a JSON file"),
    "JSON list": ("[1066.8, 1067.5, 313.0, 241.3]", "must be an object"),
}


@pytest.fixture(scope="module")
def kit(tmp_path_factory, ycb_sample_root):
    """Tiny checkpoints (good and broken), image files of the real frame 0000/000001 (good
    and bad), intrinsics files and list files."""
    base = tmp_path_factory.mktemp("bad_input")
    k = SimpleNamespace(base=base, root=ycb_sample_root)
    frame = YCBVideo(ycb_sample_root).frame(FRAME)
    k.frame = frame

    # checkpoints
    torch.manual_seed(0)
    sym_cfg = SymTrainConfig(model=SMALL)
    sym_cfg.predict.num_points, sym_cfg.predict.crop_size = 128, 64
    k.symnet = save_checkpoint(
        base / "symnet.pt",
        SYMNET_KIND,
        {"config": sym_cfg.to_dict(), "model": SymmetryNet(SMALL).state_dict()},
    )
    pose_cfg = PoseTrainConfig(
        data="unused", train_list="unused", sym="none", num_points=64, crop_size=64, device="cpu"
    )
    k.dfsym = save_checkpoint(
        base / "dfsym.pt",
        DFSYM_KIND,
        {"config": pose_cfg.to_dict(), "model": build_model(pose_cfg).state_dict()},
    )
    other = ModelConfig(color_channels=16, global_dim=64, embed_dim=4)
    k.bad_ckpt = {
        ("symnet", "truncated"): _truncate(k.symnet, base / "symnet_half.pt"),
        ("dfsym", "truncated"): _truncate(k.dfsym, base / "dfsym_half.pt"),
        ("symnet", "weights of another config"): save_checkpoint(
            base / "symnet_misfit.pt",
            SYMNET_KIND,
            {"config": sym_cfg.to_dict(), "model": SymmetryNet(other).state_dict()},
        ),
        ("dfsym", "weights of another config"): save_checkpoint(
            base / "dfsym_misfit.pt", DFSYM_KIND, {"config": pose_cfg.to_dict(), "model": {}}
        ),
        ("symnet", "no config"): save_checkpoint(
            base / "symnet_noconfig.pt", SYMNET_KIND, {"model": SymmetryNet(SMALL).state_dict()}
        ),
        ("dfsym", "no config"): save_checkpoint(
            base / "dfsym_noconfig.pt", DFSYM_KIND, {"model": {}}
        ),
    }
    k.junk = base / "random.pt"
    k.junk.write_bytes(np.random.default_rng(0).integers(0, 256, 4096, np.uint8).tobytes())

    # colour
    bgr = np.ascontiguousarray(frame.rgb[..., ::-1])
    gray = cv2.cvtColor(bgr, cv2.COLOR_BGR2GRAY)
    k.rgb = _png(base / "rgb.png", bgr)
    k.rgba = _png(base / "rgba.png", cv2.cvtColor(bgr, cv2.COLOR_BGR2BGRA))
    k.colour = {
        "grayscale": (_png(base / "gray.png", gray), "1 channel (grayscale)"),
        "grayscale + alpha": (base / "gray_alpha.png", "2 channels (grayscale + alpha)"),
        "16-bit RGB": (_png(base / "rgb16.png", bgr.astype(np.uint16) * 257), "of uint16"),
    }
    Image.fromarray(np.stack([gray, np.full_like(gray, 255)], axis=-1), "LA").save(
        k.colour["grayscale + alpha"][0]
    )
    # depth: millimetres, as most cameras write it (the frame stores 0.1 mm)
    depth_mm = np.round(frame.depth * 1000).astype(np.uint16)
    k.depth = _png(base / "depth.png", depth_mm)
    k.depth8 = _png(base / "depth8.png", (depth_mm // 8).astype(np.uint8))
    k.depth_rgb = _png(base / "depth_rgb.png", np.repeat(depth_mm[..., None], 3, axis=2))
    k.depth_float = base / "depth_float.tiff"
    assert cv2.imwrite(str(k.depth_float), frame.depth)
    k.depth_zero = _png(base / "depth_zero.png", np.zeros_like(depth_mm))
    # masks and labels
    mug = frame.mask(MUG)
    rows, cols = np.nonzero(mug & (frame.depth > 0))
    one = np.zeros_like(mug)
    one[rows[0], cols[0]] = True
    k.mask = _png(base / "mask.png", mug.astype(np.uint8) * 255)
    k.mask_empty = _png(base / "mask_empty.png", np.zeros_like(frame.label))
    k.mask_one = _png(base / "mask_one.png", one.astype(np.uint8) * 255)
    k.mask_small = _png(base / "mask_small.png", mug[::2, ::2].astype(np.uint8) * 255)
    k.label = _png(base / "label.png", frame.label)
    label_30 = frame.label.copy()
    label_30[:10, :10] = 30
    k.label_30 = _png(base / "label_30.png", label_30)
    k.label_binary = _png(base / "label_binary.png", (frame.label > 0).astype(np.uint8) * 255)
    k.label_one = _png(base / "label_one.png", one.astype(np.uint8) * MUG)
    k.truncated = {
        name: _truncate(getattr(k, name), base / f"{name}_half.png")
        for name in ("rgb", "depth", "mask", "label")
    }
    # intrinsics
    k.K = base / "K.json"
    k.K.write_text(json.dumps({"K": frame.K.tolist()}))
    k.bad_K = {}
    for i, (name, (text, _)) in enumerate(INTRINSICS.items()):
        k.bad_K[name] = base / f"K_{i}.json"
        k.bad_K[name].write_text(text)
    # list files of the sample root
    k.lists = {"one": base / "one.txt", "absent frames": base / "absent.txt"}
    k.lists["one"].write_text(f"{FRAME}\n")
    k.lists["absent frames"].write_text(f"{FRAME}\n0048/000001\n")
    k.lists["empty list"] = base / "empty.txt"
    k.lists["empty list"].write_text("# no frames yet\n\n")
    k.lists["missing list"] = base / "nowhere.txt"
    k.results = base / "results"  # dfsym predict JSONs of the frames: nothing found
    (k.results / "data" / "0000").mkdir(parents=True)
    (k.results / "data" / "0000" / "000001.json").write_text('{"objects": []}\n')
    k.points = base / "points.xyz"
    k.points.write_text("0.01 0.02 0.03\n0.02 0.01 0.00\n0.00 0.00 0.01\n")
    return k


# --------------------------------------------------------------------------------------------
# Running a command and checking how it failed


def _listing(path: Path) -> tuple[Path, list[str]]:
    """The nearest existing folder above ``path`` and its entries."""
    folder = path.parent
    while not folder.is_dir():
        folder = folder.parent
    return folder, sorted(os.listdir(folder))


def _run(prog: str, argv: list[str], capsys) -> tuple[int, str, str]:
    try:
        code = MAINS[prog](argv)
    except SystemExit as e:  # argparse
        code = e.code
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def fails(capsys, prog: str, argv: list[str], *expected: str, outputs=()) -> str:
    """Run ``PROG ARGV`` in-process and check the failure: exit status 2, exactly one stderr
    line ``PROG COMMAND: error: ...`` with every ``expected`` piece, no traceback, and every
    path of ``outputs`` absent afterwards with its folder's listing unchanged. Returns the
    line."""
    outputs = [Path(p) for p in outputs]
    before = [_listing(p) for p in outputs]
    code, out, err = _run(prog, [str(a) for a in argv], capsys)
    lines = err.strip().splitlines()
    assert code == 2, (code, err, out[-500:])
    assert len(lines) == 1, lines
    assert lines[0].startswith(f"{prog} {argv[0]}: error: "), lines[0]
    for piece in expected:
        assert piece in lines[0], (piece, lines[0])
    assert "Traceback" not in err + out
    for path, (folder, listing) in zip(outputs, before, strict=True):
        assert not path.exists(), path
        assert _listing(path) == (folder, listing), f"{folder} changed"
    return lines[0]


def raises(exc_type, call, *expected: str) -> str:
    """``call()`` raises ``exc_type`` (a ValueError subclass) with every expected piece, on one
    line; returns the message."""
    assert issubclass(exc_type, ValueError)
    with pytest.raises(exc_type) as info:
        call()
    message = str(info.value)
    assert "\n" not in message.strip(), message
    for piece in expected:
        assert piece in message, (piece, message)
    return message


def symnet_predict(kit, **flags) -> list:
    """``symnet predict`` of the mug of the good files, with ``flags`` (``rgb=...``)
    replacing or adding flags (None drops one)."""
    values = {
        "checkpoint": kit.symnet,
        "rgb": kit.rgb,
        "depth": kit.depth,
        "mask": kit.mask,
        "intrinsics": kit.K,
    }
    return ["predict", *_flags({**values, **flags})]


def dfsym_predict(kit, **flags) -> list:
    """``dfsym predict`` of the good files (all three objects), with ``flags`` as above."""
    values = {
        "checkpoint": kit.dfsym,
        "rgb": kit.rgb,
        "depth": kit.depth,
        "label": kit.label,
        "intrinsics": kit.K,
    }
    return ["predict", *_flags({**values, **flags})]


def _flags(values: dict) -> list:
    out = []
    for name, value in values.items():
        if value is not None:
            out += [f"--{name.replace('_', '-')}", str(value)]
    return out


PREDICT = {"symnet predict": ("symnet", symnet_predict), "dfsym predict": ("dfsym", dfsym_predict)}


# --------------------------------------------------------------------------------------------
# Missing and truncated PNG files


@pytest.mark.parametrize("damage", ["missing", "truncated"])
@pytest.mark.parametrize(
    ("command", "flag"),
    [
        ("symnet predict", "rgb"),
        ("symnet predict", "depth"),
        ("symnet predict", "mask"),
        ("dfsym predict", "rgb"),
        ("dfsym predict", "depth"),
        ("dfsym predict", "label"),
    ],
)
def test_missing_or_truncated_png_in_predict(kit, tmp_path, capsys, command, flag, damage):
    path = tmp_path / f"{flag}.png" if damage == "missing" else kit.truncated[flag]
    out = tmp_path / "out.json"
    prog, argv = PREDICT[command]
    problem = "file is missing" if damage == "missing" else "truncated PNG"
    fails(capsys, prog, argv(kit, **{flag: path, "out": out}), str(path), problem, outputs=[out])


@pytest.mark.parametrize("damage", ["missing", "truncated"])
@pytest.mark.parametrize("reader", ["read_color", "read_depth", "read_mask"])
def test_missing_or_truncated_png_in_readers(kit, tmp_path, reader, damage):
    name = {"read_color": "rgb", "read_depth": "depth", "read_mask": "mask"}[reader]
    path = tmp_path / "none.png" if damage == "missing" else kit.truncated[name]
    call = {
        "read_color": lambda: read_color(path),
        "read_depth": lambda: read_depth(path, 1000.0),
        "read_mask": lambda: read_mask(path),
    }[reader]
    problem = "file is missing" if damage == "missing" else "truncated PNG (no IEND chunk)"
    raises(YCBFormatError, call, str(path), problem)


# --------------------------------------------------------------------------------------------
# Depth: wrong dtype, wrong units, all zero, NaN


DEPTH_FILES = {
    "8-bit PNG": ("depth8", {}, "depth must be 16-bit, got uint8"),
    "float TIFF": ("depth_float", {}, "not a PNG file"),
    "3-channel PNG": ("depth_rgb", {}, "single-channel"),
    "millimetres at --depth-scale 1": ("depth", {"depth_scale": 1}, "at depth scale 1 "),
    "millimetres at --depth-scale 1e6": ("depth", {"depth_scale": 1e6}, "at depth scale 1e+06"),
    "--depth-scale 0": ("depth", {"depth_scale": 0}, "depth scale must be > 0"),
    "--depth-scale -1000": ("depth", {"depth_scale": -1000}, "depth scale must be > 0"),
    "--depth-scale nan": ("depth", {"depth_scale": "nan"}, "depth scale must be > 0"),
    "all-zero PNG": ("depth_zero", {}, "depth is 0 everywhere"),
}


@pytest.mark.parametrize("case", list(DEPTH_FILES))
@pytest.mark.parametrize("command", list(PREDICT))
def test_bad_depth_files_in_predict(kit, tmp_path, capsys, command, case):
    attr, flags, problem = DEPTH_FILES[case]
    out = tmp_path / "out.json"
    prog, argv = PREDICT[command]
    line = fails(
        capsys, prog, argv(kit, depth=getattr(kit, attr), out=out, **flags), problem, outputs=[out]
    )
    if "at depth scale" in problem:  # says what is wrong and what to check
        assert "is implausible" in line and "is the depth scale right?" in line
        assert "1000 for millimetres" in line and str(kit.depth) in line


@pytest.mark.parametrize(
    ("case", "scale", "problem"),
    [
        ("8-bit PNG", 1000.0, "depth must be 16-bit"),
        ("all-zero PNG", 1000.0, "depth is 0 everywhere"),
        ("millimetres at scale 1", 1.0, "m is implausible (expected 0.05 to 20 m)"),
        ("millimetres at scale 1e6", 1e6, "m is implausible (expected 0.05 to 20 m)"),
    ],
)
def test_bad_depth_files_in_read_depth(kit, case, scale, problem):
    path = {"8-bit PNG": kit.depth8, "all-zero PNG": kit.depth_zero}.get(case, kit.depth)
    message = raises(YCBFormatError, lambda: read_depth(path, scale), str(path), problem)
    if "median" in problem:
        assert f"at depth scale {scale:g}" in message and "is the depth scale right?" in message


def test_depth_scale_must_be_a_positive_number(kit):
    for scale in (0.0, -1.0, float("nan"), float("inf")):
        raises(ValueError, lambda s=scale: read_depth(kit.depth, s), "depth scale must be > 0")


def _depth_arrays(frame) -> dict:
    nan = frame.depth.copy()
    nan[frame.label != MUG] = np.nan  # outside the object's mask
    inf = frame.depth.copy()
    inf[0, 0] = np.inf
    negative = frame.depth.copy()
    negative[frame.label == MUG] *= -1
    return {
        "raw uint16 values": ((frame.depth * 10000).astype(np.uint16), "depth must be float"),
        "millimetres as float": (frame.depth * 1000, "millimetres"),
        "metres / 10000": (frame.depth / 10000, "too small"),
        "NaN outside the mask": (nan, "NaN"),
        "inf": (inf, "inf"),
        "negative": (negative, "negative values"),
        "all zero": (np.zeros_like(frame.depth), "depth is 0 everywhere"),
    }


# predictor NaN in the mask, zero and millimetres, estimator NaN and millimetres: unit tests
DEPTH_ARRAY_CASES = [
    ("SymmetryPredictor.predict", "NaN outside the mask"),
    ("SymmetryPredictor.predict", "raw uint16 values"),
    ("SymmetryPredictor.predict", "metres / 10000"),
    ("SymmetryPredictor.predict", "inf"),
    ("SymmetryPredictor.predict", "negative"),
    ("PoseEstimator.estimate", "raw uint16 values"),
    ("PoseEstimator.estimate", "metres / 10000"),
    ("PoseEstimator.estimate", "inf"),
    ("PoseEstimator.estimate", "negative"),
    ("PoseEstimator.estimate", "all zero"),
]


@pytest.fixture(scope="module")
def models(kit):
    """The tiny predictor and estimator, loaded once."""
    return SymmetryPredictor.from_checkpoint(kit.symnet), PoseEstimator.from_checkpoint(kit.dfsym)


def _call(models, entry: str, frame, rgb=None, depth=None, mask=None, K=None, label=None):
    rgb = frame.rgb if rgb is None else rgb
    depth = frame.depth if depth is None else depth
    K = frame.K if K is None else K
    if entry == "SymmetryPredictor.predict":
        mask = frame.mask(MUG) if mask is None else mask
        return models[0].predict(rgb, depth, mask, K)
    label = frame.label if label is None else label
    return models[1].estimate(rgb, depth, label, K)


@pytest.mark.parametrize(("entry", "case"), DEPTH_ARRAY_CASES)
def test_bad_depth_arrays(kit, models, entry, case):
    depth, problem = _depth_arrays(kit.frame)[case]
    message = raises(ValueError, lambda: _call(models, entry, kit.frame, depth=depth), problem)
    assert "depth" in message


# --------------------------------------------------------------------------------------------
# RGBA and grayscale colour


@pytest.mark.parametrize("case", ["grayscale", "grayscale + alpha", "16-bit RGB"])
@pytest.mark.parametrize("command", list(PREDICT))
def test_unusable_colour_files_in_predict(kit, tmp_path, capsys, command, case):
    path, problem = kit.colour[case]
    out = tmp_path / "out.json"
    prog, argv = PREDICT[command]
    fails(capsys, prog, argv(kit, rgb=path, out=out), str(path), problem, outputs=[out])


@pytest.mark.parametrize("case", ["grayscale", "grayscale + alpha", "16-bit RGB"])
def test_unusable_colour_files_in_read_color(kit, case):
    path, problem = kit.colour[case]
    raises(
        YCBFormatError, lambda: read_color(path), str(path), "must be 8-bit RGB or RGBA", problem
    )


@pytest.mark.parametrize("command", list(PREDICT))
def test_rgba_colour_is_read_without_its_alpha(kit, tmp_path, capsys, command):
    np.testing.assert_array_equal(read_color(kit.rgba), read_color(kit.rgb))
    out = tmp_path / "out.json"
    prog, argv = PREDICT[command]
    code, _, err = _run(prog, [str(a) for a in argv(kit, rgb=kit.rgba, out=out)], capsys)
    assert code == 0 and err == "", err
    assert set(json.loads(out.read_text())) <= {"symmetries", "objects"}


@pytest.mark.parametrize("case", ["RGBA array", "grayscale array", "2-channel array", "float RGB"])
@pytest.mark.parametrize("entry", ["SymmetryPredictor.predict", "PoseEstimator.estimate"])
def test_colour_arrays_must_be_rgb_uint8(kit, models, entry, case):
    rgb = kit.frame.rgb
    bad = {
        "RGBA array": np.dstack([rgb, np.full(rgb.shape[:2], 255, np.uint8)]),
        "grayscale array": rgb[..., 0],
        "2-channel array": rgb[..., :2],
        "float RGB": rgb / 255.0,
    }[case]
    raises(ValueError, lambda: _call(models, entry, kit.frame, rgb=bad), "rgb must be (H, W, 3)")


# --------------------------------------------------------------------------------------------
# Label images with unknown class ids, empty and one-pixel masks


@pytest.mark.parametrize(
    ("case", "problem"),
    [
        ("label_30", "class ids [30] are outside 1..21 of the checkpoint"),
        ("label_binary", "class ids [255] are outside 1..21"),
        ("label_empty", "label image has no object"),
    ],
)
def test_bad_label_files_in_dfsym_predict(kit, tmp_path, capsys, case, problem):
    path = kit.mask_empty if case == "label_empty" else getattr(kit, case)
    out = tmp_path / "out.json"
    fails(
        capsys, "dfsym", dfsym_predict(kit, label=path, out=out), str(path), problem, outputs=[out]
    )


def test_unknown_label_id_in_estimate(kit, models):
    label = kit.frame.label.copy()
    label[:10, :10] = 30
    raises(
        ValueError, lambda: _call(models, "PoseEstimator.estimate", kit.frame, label=label), "30"
    )


@pytest.mark.parametrize(
    ("case", "problem"),
    [
        ("mask_empty", "mask is empty"),
        ("mask_one", "1 valid depth points in the mask, fewer than 50"),
        ("mask_small", "mask must be (H, W) = (480, 640)"),
    ],
)
def test_bad_masks_in_symnet_predict(kit, tmp_path, capsys, case, problem):
    path = getattr(kit, case)
    out = tmp_path / "out.json"
    line = fails(capsys, "symnet", symnet_predict(kit, mask=path, out=out), problem, outputs=[out])
    if case == "mask_empty":
        assert str(path) in line


def test_one_pixel_label_is_reported_not_estimated(kit, tmp_path, capsys):
    """The documented behaviour: an object too small to sample is in the output with
    ``estimated: false`` and the reason, not an error."""
    out = tmp_path / "out.json"
    argv = [str(a) for a in dfsym_predict(kit, label=kit.label_one, out=out)]
    code, _, err = _run("dfsym", argv, capsys)
    assert code == 0 and err == ""
    (obj,) = json.loads(out.read_text())["objects"]
    assert obj["class_id"] == MUG and obj["estimated"] is False
    assert "1 valid depth points in the mask, fewer than 50" in obj["reason"]


def test_empty_and_one_pixel_masks_in_the_library(kit, models):
    frame = kit.frame
    one = read_mask(kit.mask_one) > 0
    predict = models[0].predict
    raises(ValueError, lambda: predict(frame.rgb, frame.depth, one, frame.K), "fewer than 50")
    masks = [(MUG, np.zeros_like(one)), (MUG, one)]
    found = models[1].estimate(frame.rgb, frame.depth, None, frame.K, masks=masks)
    assert [o.estimated for o in found] == [False, False]
    assert "0 valid depth points" in found[0].reason and "1 valid" in found[1].reason


# --------------------------------------------------------------------------------------------
# Intrinsics that are not an invertible camera matrix


@pytest.mark.parametrize("case", list(INTRINSICS))
@pytest.mark.parametrize("command", list(PREDICT))
def test_bad_intrinsics_files_in_predict(kit, tmp_path, capsys, command, case):
    path, problem = kit.bad_K[case], INTRINSICS[case][1]
    out = tmp_path / "out.json"
    prog, argv = PREDICT[command]
    fails(capsys, prog, argv(kit, intrinsics=path, out=out), str(path), problem, outputs=[out])


@pytest.mark.parametrize("case", [*INTRINSICS, "missing file"])
def test_bad_intrinsics_files_in_read_intrinsics(kit, case):
    if case == "missing file":
        path, problem = kit.base / "no_K.json", "file is missing"
    else:
        path, problem = kit.bad_K[case], INTRINSICS[case][1]
    raises(YCBFormatError, lambda: read_intrinsics(path), str(path), problem)


@pytest.mark.parametrize(
    ("case", "problem"),
    [("NaN cx", "non-finite"), ("fx = 0", "positive focal"), ("tiny f", "not invertible"),
     ("2x3", "3x3")],
)  # fmt: skip
@pytest.mark.parametrize("entry", ["SymmetryPredictor.predict", "PoseEstimator.estimate"])
def test_bad_intrinsics_arrays(kit, models, entry, case, problem):
    K = kit.frame.K.copy()
    if case == "NaN cx":
        K[0, 2] = np.nan
    elif case == "fx = 0":
        K[0, 0] = 0.0
    elif case == "tiny f":
        K[0, 0] = K[1, 1] = 1e-6
    else:
        K = K[:2]
    raises(ValueError, lambda: _call(models, entry, kit.frame, K=K), "K ", problem)


# --------------------------------------------------------------------------------------------
# Dataset frames: damaged files, meta files missing keys, unknown ids, implausible depth


def _edit_meta(path: Path, **changes) -> None:
    meta = {k: v for k, v in scipy.io.loadmat(str(path)).items() if not k.startswith("__")}
    for key, value in changes.items():
        if value is None:
            meta.pop(key)
        else:
            meta[key] = value
    scipy.io.savemat(str(path), meta)


def _gray_alpha(path: Path) -> None:
    gray = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
    Image.fromarray(np.stack([gray, np.full_like(gray, 255)], axis=-1), "LA").save(path)


def _recolour_label(path: Path) -> None:
    label = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    label[:10, :10] = 30
    _png(path, label)


def _zero_depth(path: Path) -> None:
    _png(path, np.zeros_like(cv2.imread(str(path), cv2.IMREAD_UNCHANGED)))


DAMAGES = {
    "truncated colour PNG": ("-color.png", _truncate, "000001-color.png: truncated PNG"),
    "missing depth PNG": ("-depth.png", Path.unlink, "000001-depth.png: file is missing"),
    "grayscale + alpha colour": ("-color.png", _gray_alpha, "2 channels (grayscale + alpha)"),
    "label id 30": ("-label.png", _recolour_label, "class ids [30] outside 1..21"),
    "classes.txt of 3 classes": (None, None, "are outside 1..3"),
    "all-zero depth": ("-depth.png", _zero_depth, "depth is 0 everywhere"),
    "factor_depth 1": (
        "-meta.mat",
        lambda p: _edit_meta(p, factor_depth=np.array([[1.0]])),
        "at factor_depth 1 of the meta",
    ),
    **{
        f"meta without {key}": (
            "-meta.mat",
            lambda p, key=key: _edit_meta(p, **{key: None}),
            f"000001-meta.mat: meta has no '{key}'",
        )
        for key in ("cls_indexes", "poses", "intrinsic_matrix", "factor_depth")
    },
}


@pytest.fixture(scope="module")
def damaged_roots(tmp_path_factory, ycb_sample_root) -> dict[str, Path]:
    """For each damage, a root with a copy of the real frame 0000/000001 damaged so."""
    roots = {}
    for name, (suffix, damage, _) in DAMAGES.items():
        root = tmp_path_factory.mktemp("damaged")
        (root / "data" / "0000").mkdir(parents=True)
        for f in (ycb_sample_root / "data" / "0000").glob("000001-*"):
            shutil.copy(f, root / "data" / "0000" / f.name)
        if suffix is None:
            (root / "image_sets").mkdir()
            (root / "image_sets" / "classes.txt").write_text("a\nb\nc\n")
        else:
            damage(root / "data" / "0000" / f"000001{suffix}")
        roots[name] = root
    return roots


ROOT_ENTRIES = [
    "YCBVideo.frame",
    "PoseDataset",
    "symnet predict --root",
    "dfsym predict --root",
    "ycb-eval pose",
    "ycb-eval symmetry",
    "symnet train",
    "dfsym train",
    "ycb-tools check",
]


def _train(prog: str, root: Path, list_file: Path, out: Path) -> list:
    """``PROG train`` on ``list_file`` of ``root`` into ``out``, small and on the CPU."""
    argv = ["train", "--data", root, "--train-list", list_file, "--out", out, "--points", "64"]
    argv += ["--device", "cpu", "--epochs", "1"]
    return argv + (["--sym", "none"] if prog == "dfsym" else [])


def _on_root(
    kit, entry: str, root: Path, list_file: Path, out: Path, results: bool = False
) -> tuple[str, list]:
    """(prog, argv) of a command reading ``root``'s frames of ``list_file``, writing ``out``;
    ``ycb-eval pose`` runs the dfsym checkpoint, or with ``results`` scores a results folder
    (it reads the frames the same way, without loading a model)."""
    if entry == "symnet predict --root":
        argv = ["predict", "--checkpoint", kit.symnet, "--root", root, "--frame", FRAME]
        return "symnet", argv + ["--class-id", MUG, "--out", out]
    if entry == "dfsym predict --root":
        argv = ["predict", "--checkpoint", kit.dfsym, "--root", root, "--frame", FRAME]
        return "dfsym", argv + ["--out", out]
    if entry == "ycb-eval pose":
        argv = ["pose", "--root", root, "--list", list_file, "--out", out]
        return "ycb-eval", argv + (
            ["--results", kit.results] if results else ["--checkpoint", kit.dfsym]
        )
    if entry == "ycb-eval symmetry":
        argv = ["symmetry", "--root", root, "--list", list_file, "--out", out]
        return "ycb-eval", argv + ["--checkpoint", kit.symnet]
    prog = entry.split()[0]
    return prog, _train(prog, root, list_file, out)


def _check_root(kit, entry, root, list_file, tmp_path, capsys, expected: str, checked: str):
    """Run ``entry`` on ``root`` and check that it fails naming ``expected``; ``checked``
    is what ``ycb-tools check`` must report."""
    if entry == "YCBVideo.frame":
        raises(YCBFormatError, lambda: YCBVideo(root).frame(FRAME), expected)
    elif entry == "PoseDataset":
        sample = SampleConfig(num_points=64, num_model_points=16, crop_size=64)
        raises(YCBFormatError, lambda: PoseDataset([(root, list_file)], sample), expected)
    elif entry == "ycb-tools check":
        code, out, err = _run("ycb-tools", ["check", str(root), "--list", str(list_file)], capsys)
        assert code == 1 and err == "" and "Traceback" not in out
        assert any(line.startswith("problem: ") and checked in line for line in out.splitlines())
    else:
        out = tmp_path / ("out.json" if "predict" in entry else "out")
        prog, argv = _on_root(kit, entry, root, list_file, out, results=True)
        fails(capsys, prog, argv, expected, outputs=[out])


@pytest.mark.parametrize("entry", ROOT_ENTRIES)
@pytest.mark.parametrize("damage", list(DAMAGES))
def test_damaged_frames(kit, damaged_roots, tmp_path, capsys, damage, entry):
    root, expected = damaged_roots[damage], DAMAGES[damage][2]
    _check_root(kit, entry, root, kit.lists["one"], tmp_path, capsys, expected, expected)


def test_class_without_labelled_pixels_in_symnet_predict(kit, tmp_path, capsys):
    root = tmp_path / "root"
    (root / "data" / "0000").mkdir(parents=True)
    for f in (kit.root / "data" / "0000").glob("000001-*"):
        shutil.copy(f, root / "data" / "0000" / f.name)
    label_path = root / "data" / "0000" / "000001-label.png"
    label = read_mask(label_path).copy()
    label[label == MUG] = 0
    _png(label_path, label)
    out = tmp_path / "out.json"
    argv = ["predict", "--checkpoint", kit.symnet, "--root", root, "--frame", FRAME]
    fails(
        capsys,
        "symnet",
        [*argv, "--class-id", MUG, "--out", out],
        f"class {MUG} has no labelled pixel in frame data/{FRAME}",
        outputs=[out],
    )


# --------------------------------------------------------------------------------------------
# List files naming frames that do not exist (or no frames, or missing)

LIST_ENTRIES = [
    "PoseDataset",
    "symnet train",
    "dfsym train",
    "ycb-eval pose",
    "ycb-eval symmetry",
    "ycb-tools check",
]
LIST_PROBLEMS = {
    "absent frames": "0048/000001",
    "empty list": "list file names no frames",
    "missing list": "cannot read list file",
}


@pytest.mark.parametrize("entry", LIST_ENTRIES)
@pytest.mark.parametrize("case", list(LIST_PROBLEMS))
def test_bad_list_files(kit, tmp_path, capsys, case, entry):
    list_file, expected = kit.lists[case], LIST_PROBLEMS[case]
    if entry == "ycb-tools check" and case != "absent frames":  # the list cannot be read: 2
        fails(
            capsys, "ycb-tools", ["check", kit.root, "--list", list_file], str(list_file), expected
        )
        return
    checked = f"data/0048/000001: frame (listed in {list_file}) does not exist"
    _check_root(kit, entry, kit.root, list_file, tmp_path, capsys, expected, checked)


# --------------------------------------------------------------------------------------------
# Checkpoints: of the other model, not a checkpoint, truncated, missing, not fitting

BAD_CHECKPOINTS = [
    "other model",
    "random bytes",
    "truncated",
    "missing file",
    "weights of another config",
    "no config",
]
CHECKPOINT_ENTRIES = {
    # entry: the kind of checkpoint it wants
    "symnet predict": "symnet",
    "dfsym predict": "dfsym",
    "ycb-eval pose": "dfsym",
    "ycb-eval symmetry": "symnet",
    "dfsym train --symnet": "symnet",
    "symnet train --resume": "symnet",
    "dfsym train --resume": "dfsym",
    "SymmetryPredictor.from_checkpoint": "symnet",
    "PoseEstimator.from_checkpoint": "dfsym",
}
EXPECTED_CHECKPOINT_PROBLEM = {
    "other model": "model, expected",
    "random bytes": "not a readable checkpoint",
    "truncated": "not a readable checkpoint",
    "missing file": "checkpoint file not found",
    "weights of another config": "the weights do not fit the model configuration",
    "no config": "incomplete checkpoint (no 'config' entry)",
}
# covered by the unit tests (tests/densefusion_sym/test_estimator.py, tests/symmetrynet/...)
CHECKPOINT_COVERED = {
    ("PoseEstimator.from_checkpoint", "other model"),
    ("PoseEstimator.from_checkpoint", "truncated"),
    ("SymmetryPredictor.from_checkpoint", "random bytes"),
}


def _checkpoint_cases():
    for entry in CHECKPOINT_ENTRIES:
        for bad in BAD_CHECKPOINTS:
            if (entry, bad) in CHECKPOINT_COVERED:
                continue
            yield pytest.param(entry, bad, id=f"{entry}-{bad}")


def _bad_checkpoint(kit, wanted: str, bad: str, tmp_path: Path) -> Path:
    if bad == "other model":
        return kit.dfsym if wanted == "symnet" else kit.symnet
    if bad == "random bytes":
        return kit.junk
    if bad == "missing file":
        return tmp_path / "none.pt"
    return kit.bad_ckpt[wanted, bad]


def _resume_folder(kit, prog: str, path: Path, tmp_path: Path, bad: str) -> Path:
    """A run folder whose last.pt is ``path``, or for the cases that pass the kind check a
    checkpoint of the right kind: without a config, or with this dataset's config and no
    weights."""
    run = tmp_path / "run"
    run.mkdir()
    kind = SYMNET_KIND if prog == "symnet" else DFSYM_KIND
    if bad == "no config":
        save_checkpoint(run / "last.pt", kind, {"model": {}})
    elif bad == "weights of another config":
        data = {"data": str(kit.root), "train_list": str(kit.lists["one"]), "out": str(run)}
        if prog == "symnet":
            cfg = SymTrainConfig(**data, model=SMALL, epochs=2, device="cpu")
            cfg.predict.num_points = 64
        else:
            cfg = PoseTrainConfig(**data, sym="none", num_points=64, epochs=2, device="cpu")
        save_checkpoint(run / "last.pt", kind, {"config": cfg.to_dict(), "model": {}, "epoch": 0})
    elif path.exists():
        shutil.copy(path, run / "last.pt")
    return run


@pytest.mark.parametrize(("entry", "bad"), list(_checkpoint_cases()))
def test_bad_checkpoints(kit, tmp_path, capsys, entry, bad):
    wanted = CHECKPOINT_ENTRIES[entry]
    path = _bad_checkpoint(kit, wanted, bad, tmp_path)
    expected = EXPECTED_CHECKPOINT_PROBLEM[bad]
    if entry.endswith("from_checkpoint"):
        cls = SymmetryPredictor if wanted == "symnet" else PoseEstimator
        raises(CheckpointError, lambda: cls.from_checkpoint(path), str(path), expected)
        return
    out = tmp_path / ("out.json" if "predict" in entry else "out")
    if entry == "symnet predict":
        prog, argv = "symnet", symnet_predict(kit, checkpoint=path, out=out)
    elif entry == "dfsym predict":
        prog, argv = "dfsym", dfsym_predict(kit, checkpoint=path, out=out)
    elif entry.startswith("ycb-eval"):
        prog, argv = _on_root(kit, entry, kit.root, kit.lists["one"], out)
        argv[-1] = path
    elif entry == "dfsym train --symnet":
        prog, argv = "dfsym", _train("dfsym", kit.root, kit.lists["one"], out)
        argv[-1] = "frozen"
        argv += ["--symnet", path]
    else:
        prog = entry.split()[0]
        run = _resume_folder(kit, prog, path, tmp_path, bad)
        before = sorted(os.listdir(run))
        fails(capsys, prog, ["train", "--resume", run], expected)
        assert sorted(os.listdir(run)) == before
        return
    fails(capsys, prog, argv, expected, outputs=[out])


def test_load_checkpoint_of_another_kind_names_both(kit):
    raises(
        CheckpointError,
        lambda: load_checkpoint(kit.dfsym, SYMNET_KIND),
        str(kit.dfsym),
        "holds a 'densefusion_sym' model, expected 'symmetrynet'",
    )


# --------------------------------------------------------------------------------------------
# Config values out of range, through the flags and the config dataclasses

TRAIN_FLAGS = {
    "--epochs 0": (["--epochs", "0"], "epochs must be >= 1"),
    "--epochs -1": (["--epochs", "-1"], "epochs must be >= 1"),
    "--epochs abc": (["--epochs", "abc"], "argument --epochs: invalid int value"),
    "--batch-size 0": (["--batch-size", "0"], "batch_size must be >= 1"),
    "--lr -1": (["--lr", "-1"], "lr must be > 0"),
    "--lr 0": (["--lr", "0"], "lr must be > 0"),
    "--lr nan": (["--lr", "nan"], "lr must be > 0"),
    "--lr inf": (["--lr", "inf"], "lr must be > 0 and finite"),
    "--points 0": (["--points", "0"], "num_points must be >= 1"),
    "--workers -1": (["--workers", "-1"], "workers must be >= 0"),
    "--max-val -1": (["--max-val", "-1"], "max_val_samples must be >= 0"),
    "--seed -1": (["--seed", "-1"], "seed must be >= 0"),
    "--device gpu": (["--device", "gpu"], "argument --device: invalid choice: 'gpu'"),
}
SYMNET_FLAGS = {
    "--distance-unit 0": (["--distance-unit", "0"], "distance_unit must be > 0"),
}
DFSYM_FLAGS = {
    "--model-points 0": (["--model-points", "0"], "num_model_points must be >= 1"),
    "--refine-iterations -1": (["--refine-iterations", "-1"], "refine_iterations must be"),
    "--sym-weight -1": (["--sym-weight", "-1"], "sym_weight must be >= 0"),
    "--sym frozen without --symnet": (["--sym", "frozen"], "needs symnet_checkpoint"),
    "--sym bogus": (["--sym", "bogus"], "argument --sym: invalid choice"),
}


def _train_flag_cases():
    for prog, extra in (("symnet", SYMNET_FLAGS), ("dfsym", DFSYM_FLAGS)):
        for name, (flags, expected) in {**TRAIN_FLAGS, **extra}.items():
            yield pytest.param(prog, flags, expected, id=f"{prog} train {name}")


@pytest.mark.parametrize(("prog", "flags", "expected"), list(_train_flag_cases()))
def test_train_flags_out_of_range(kit, tmp_path, capsys, prog, flags, expected):
    out = tmp_path / "run"
    argv = _train(prog, kit.root, kit.lists["one"], out)
    fails(capsys, prog, [*argv, *flags], expected, outputs=[out])


SYNTH_FLAGS = {
    "--frames 0": (["--frames", "0"], "frames must be at least 1, got 0"),
    "--frames -3": (["--frames", "-3"], "frames must be at least 1, got -3"),
    "--frames abc": (["--frames", "abc"], "argument --frames: invalid int value"),
    "--objects 0 3": (["--objects", "0", "3"], "objects_per_frame must be 1 <= min <= max"),
    "--objects 5 2": (["--objects", "5", "2"], "objects_per_frame must be 1 <= min <= max"),
    "--min-visible 1.5": (["--min-visible", "1.5"], "min_visible_fraction must be in [0, 1)"),
    "--test-fraction 1": (["--test-fraction", "1"], "test_fraction must be in [0, 1)"),
    "--width 8": (["--width", "8"], "width and height must be >= 16"),
    "--workers 0": (["--workers", "0"], "--workers must be >= 1"),
    "--workers -1": (["--workers", "-1"], "--workers must be >= 1"),
    "--camera nope": (["--camera", "nope"], "camera must be one of"),
    "--layout flat": (["--layout", "flat"], "argument --layout: invalid choice"),
    "--classes nope": (["--classes", "nope"], "unknown YCB-Video class name 'nope'"),
    "--holdout-objects nope": (["--holdout-objects", "nope"], "holdout objects ['nope']"),
    "--meshes and --classes": (["--meshes", "x", "--classes", "024_bowl"], "not both"),
    "--meshes missing": (["--meshes", "no_such_folder"], "mesh folder not found"),
}


@pytest.mark.parametrize("case", list(SYNTH_FLAGS))
def test_synth_flags_out_of_range(tmp_path, capsys, case):
    flags, expected = SYNTH_FLAGS[case]
    out = tmp_path / "data"
    classes = [] if "--classes" in flags or "--meshes" in flags else ["--classes", "024_bowl"]
    argv = ["synth", "--out", out, "--frames", "2", *classes, *flags]
    fails(capsys, "ycb-tools", [str(a) for a in argv], expected, outputs=[out])


EVAL_FLAGS = {
    "pose --max-frames -1": ("pose", ["--max-frames", "-1"], "must be >= 0, got -1"),
    "pose --max-frames abc": ("pose", ["--max-frames", "abc"], "expected a whole number >= 0"),
    "pose --symmetric-list all": ("pose", ["--symmetric-list", "all"], "invalid choice: 'all'"),
    "pose --device gpu": ("pose", ["--device", "gpu"], "argument --device"),
    "pose --device cuda:99": ("pose", ["--device", "cuda:99"], "argument --device: 'cuda:99'"),
    "pose without --checkpoint or --results": ("pose", None, "one of the arguments"),
    "symmetry --max-objects -1": ("symmetry", ["--max-objects", "-1"], "must be >= 0, got -1"),
    "symmetry --threshold strict": ("symmetry", ["--threshold", "strict"], "invalid choice"),
    "symmetry --device gpu": ("symmetry", ["--device", "gpu"], "argument --device"),
}


@pytest.mark.parametrize("case", list(EVAL_FLAGS))
def test_eval_flags_out_of_range(kit, tmp_path, capsys, case):
    command, flags, expected = EVAL_FLAGS[case]
    out = tmp_path / "report"
    prog, argv = _on_root(kit, f"ycb-eval {command}", kit.root, kit.lists["one"], out)
    if flags is None:
        argv = argv[:-2]
    fails(capsys, prog, [*argv, *(flags or [])], expected, outputs=[out])


@pytest.mark.parametrize(
    ("command", "device", "expected"),
    [
        ("symnet predict", "gpu", "argument --device: not a device name: 'gpu'"),
        ("symnet predict", "cuda:99", "argument --device: 'cuda:99'"),
        ("dfsym predict", "tpu", "argument --device"),
        ("dfsym predict", "cuda:99", "argument --device: 'cuda:99'"),
    ],
)
def test_predict_device_must_exist(kit, tmp_path, capsys, command, device, expected):
    out = tmp_path / "out.json"
    prog, argv = PREDICT[command]
    fails(capsys, prog, argv(kit, device=device, out=out), expected, outputs=[out])


DEMO_FLAGS = {
    "--frames 0": (["--frames", "0"], "frames must be >= 1, got 0"),
    "--symnet-epochs 0": (["--symnet-epochs", "0"], "symnet_epochs must be >= 1"),
    "--points 0": (["--points", "0"], "points must be >= 1"),
    "--batch-size 0": (["--batch-size", "0"], "batch_size must be >= 1"),
    "--workers 0": (["--workers", "0"], "workers must be >= 1"),
    "--max-test-frames -1": (["--max-test-frames", "-1"], "max_test_frames must be >= 0"),
    "--device gpu": (["--device", "gpu"], "argument --device: invalid choice"),
}


@pytest.mark.parametrize("case", list(DEMO_FLAGS))
def test_demo_flags_out_of_range(kit, tmp_path, capsys, case):
    """Refused before any data is made or read (with --root the demo would otherwise fail
    on the missing image_sets/test.txt)."""
    flags, expected = DEMO_FLAGS[case]
    out = tmp_path / "demo"
    argv = ["demo", "--root", kit.root, "--out", out, *flags]
    fails(capsys, "dfsym", argv, expected, outputs=[out])


def test_annotate_samples_out_of_range(kit, tmp_path, capsys):
    out = tmp_path / "table.json"
    argv = ["annotate", kit.points, "--out", out, "--samples", "0"]
    fails(capsys, "symnet", argv, "--samples must be >= 1, got 0", outputs=[out])


def _config_cases():
    sym = {"data": "d", "train_list": "l"}
    cases = {
        "symnet epochs=0": (SymTrainConfig, {"epochs": 0}, "epochs must be >= 1"),
        "symnet batch_size=0": (SymTrainConfig, {"batch_size": 0}, "batch_size"),
        "symnet lr=-1": (SymTrainConfig, {"lr": -1.0}, "lr must be > 0"),
        "symnet lr=inf": (SymTrainConfig, {"lr": float("inf")}, "lr must be > 0 and"),
        "symnet workers=-1": (SymTrainConfig, {"workers": -1}, "workers must be >= 0"),
        "symnet max_val_samples=-1": (SymTrainConfig, {"max_val_samples": -1}, "max_val"),
        "symnet device=gpu": (SymTrainConfig, {"device": "gpu"}, "device must be"),
        "dfsym num_points=0": (PoseTrainConfig, {"num_points": 0}, "num_points must be"),
        "dfsym num_model_points=0": (PoseTrainConfig, {"num_model_points": 0}, "num_model"),
        "dfsym refine_iterations=-1": (
            PoseTrainConfig, {"refine_iterations": -1}, "refine_iterations"
        ),
        "dfsym lr=nan": (PoseTrainConfig, {"lr": float("nan")}, "lr must be > 0"),
        "dfsym lr=inf": (PoseTrainConfig, {"lr": float("inf")}, "lr must be > 0 and"),
        "dfsym workers=-1": (PoseTrainConfig, {"workers": -1}, "workers must be >= 0"),
        "dfsym symmetric_list=all": (PoseTrainConfig, {"symmetric_list": "all"}, "all"),
        "SynthConfig frames=0": (SynthConfig, {"frames": 0}, "frames must be at least 1"),
        "SynthConfig test_fraction=1": (SynthConfig, {"test_fraction": 1.0}, "test_frac"),
        "SampleConfig num_points=0": (SampleConfig, {"num_points": 0}, "num_points"),
        "SampleConfig crop_size=4": (SampleConfig, {"crop_size": 4}, "crop_size"),
    }  # fmt: skip
    for name, (cls, values, expected) in cases.items():
        if cls in (SymTrainConfig, PoseTrainConfig):
            values = {**sym, **values}
        yield pytest.param(cls, values, expected, id=name)


@pytest.mark.parametrize(("cls", "values", "expected"), list(_config_cases()))
def test_config_dataclasses_out_of_range(cls, values, expected):
    raises(ValueError, lambda: cls(**values), expected)


# --------------------------------------------------------------------------------------------
# Output folders that cannot be written

OUTPUTS = [
    "symnet predict --out",
    "symnet predict --viz",
    "dfsym predict --out",
    "dfsym predict --viz",
    "symnet annotate --out",
    "ycb-tools align-meshes --out",
    "ycb-tools synth --out",
    "dfsym demo --out",
    "ycb-eval pose --out",
    "ycb-eval pose --export-bop",
    "ycb-eval symmetry --out",
    "symnet train --out",
    "dfsym train --out",
]
UNWRITABLE = ["parent is a file", "read-only folder"]


def _unwritable(tmp_path: Path, how: str) -> Path:
    """A folder under which nothing can be written."""
    if how == "parent is a file":
        blocker = tmp_path / "blocker"
        blocker.write_text("a file, not a folder\n")
        return blocker
    if IS_ROOT:
        pytest.skip("root writes into read-only folders")
    folder = tmp_path / "read_only"
    folder.mkdir()
    folder.chmod(0o500)
    return folder


@pytest.mark.parametrize("how", UNWRITABLE)
@pytest.mark.parametrize("output", OUTPUTS)
def test_unwritable_outputs(kit, tmp_path, capsys, output, how):
    blocked = _unwritable(tmp_path, how)
    try:
        _run_unwritable(kit, tmp_path, capsys, output, blocked)
    finally:
        if blocked.is_dir():
            blocked.chmod(0o700)


def _run_unwritable(kit, tmp_path, capsys, output: str, blocked: Path) -> None:
    prog, command, flag = output.split()
    name = {"--viz": "viz.png", "--export-bop": "bop.csv"}.get(flag, "out.json")
    target = blocked / (name if command in ("predict", "annotate", "align-meshes") else "out")
    if flag == "--export-bop":
        target = blocked / "bop" / name
    outputs = [target]
    if command == "predict":
        builder = symnet_predict if prog == "symnet" else dfsym_predict
        good_json = tmp_path / "out.json"  # must not be written when --viz fails
        argv = (
            builder(kit, out=good_json, viz=target) if flag == "--viz" else builder(kit, out=target)
        )
        outputs.append(good_json)
    elif command == "annotate":
        argv = ["annotate", kit.points, "--out", target]
    elif command == "align-meshes":
        argv = ["align-meshes", "--models", kit.root / "models", "--out", target]
    elif command == "synth":
        argv = ["synth", "--out", target, "--frames", "1", "--classes", "024_bowl"]
    elif command == "demo":
        argv = ["demo", "--root", kit.root, "--out", target]
    elif prog == "ycb-eval":
        report = tmp_path / "report" if flag == "--export-bop" else target
        _, argv = _on_root(kit, f"ycb-eval {command}", kit.root, kit.lists["one"], report)
        if flag == "--export-bop":
            argv += ["--export-bop", target]
            outputs.append(report)
    else:
        argv = _train(prog, kit.root, kit.lists["one"], target)
    line = fails(capsys, prog, argv, outputs=outputs)
    assert str(blocked) in line
    problems = ("not a folder", "Not a directory", "not writable", "denied")
    assert any(p in line for p in problems), line


@pytest.mark.parametrize("how", ["parent is a file", "path is a folder"])
def test_atomic_writes_name_the_target_and_leave_no_temporary_file(tmp_path, how):
    if how == "parent is a file":
        (tmp_path / "blocker").write_text("x")
        target = tmp_path / "blocker" / "out.json"
    else:
        target = tmp_path / "out.json"
        target.mkdir()
    before = sorted(os.listdir(tmp_path))
    with pytest.raises(OSError) as info:
        write_bytes_atomic(target, b"{}")
    assert str(target) in str(info.value) and ".tmp" not in str(info.value)
    assert sorted(os.listdir(tmp_path)) == before
    if target.is_dir():
        assert os.listdir(target) == []


# --------------------------------------------------------------------------------------------
# The console scripts themselves: one line, no traceback, no warnings


@pytest.mark.parametrize(
    ("script", "args", "expected"),
    [
        ("symnet", ["predict", "--checkpoint", "{junk}", "--rgb", "{rgb}", "--depth", "{depth}",
                    "--mask", "{mask}", "--intrinsics", "{K}"], "not a readable checkpoint"),
        ("ycb-tools", ["check", "{root}", "--list", "{missing}"], "cannot read list file"),
    ],
)  # fmt: skip
def test_console_scripts(kit, script, args, expected):
    """The installed scripts, as a user runs them (warnings or logging would add lines)."""
    exe = Path(sys.executable).parent / script
    if not exe.exists():
        pytest.skip(f"{exe} is not installed")
    values = {"junk": kit.junk, "root": kit.root, "missing": kit.lists["missing list"]}
    values.update(rgb=kit.rgb, depth=kit.depth, mask=kit.mask, K=kit.K)
    argv = [a.format(**values) for a in args]
    result = subprocess.run([str(exe), *argv], capture_output=True, text=True, timeout=120)
    lines = result.stderr.strip().splitlines()
    assert result.returncode == 2 and len(lines) == 1, result.stderr
    assert lines[0].startswith(f"{script} {argv[0]}: error: ") and expected in lines[0]
    assert "Traceback" not in result.stdout
