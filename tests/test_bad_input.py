"""The bad inputs users really produce, swept through every command line.

This is the command-line sweep: each command (the ``ycb-tools``, ``symnet``, ``dfsym`` and
``ycb-eval`` subcommands) is run on each bad input, and each case must fail cleanly. A command
exits with status 2 and one stderr line ``PROG COMMAND: error: MESSAGE`` naming the problem and
the file or flag, without a traceback (``ycb-tools check`` reports problems on stdout and exits
1, as documented). Nothing is left behind: the output a command names does not exist afterwards
and its folder lists the same files as before (no temporary files).

The same bad inputs at the library level (the readers, ``PoseDataset``,
``SymmetryPredictor.predict`` and ``from_checkpoint``, ``PoseEstimator.estimate`` and
``from_checkpoint``, ``load_checkpoint``, the config dataclasses, atomic writes) are tested in
the module test files, ``tests/<package>/test_<module>.py``; the bad files, arrays and
checkpoints that both use are fixtures of ``tests/conftest.py``.

Chosen behaviours tested here: RGBA colour files are taken (``read_color`` drops the alpha
channel, tests/ycb_tools/test_reader.py); grayscale files (with or without alpha) are refused;
a --label or mask too small to sample is reported as "not estimated" by ``dfsym predict``
(exit 0), as the README documents.

Training commands must refuse their input before training starts: iterating a DataLoader raises
:class:`TrainingStarted` in this module.
"""

from __future__ import annotations

import copy
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch

from densefusion_sym.build import CHECKPOINT_KIND as DFSYM_KIND
from densefusion_sym.cli import main as dfsym_main
from densefusion_sym.config import TrainConfig as PoseTrainConfig
from symmetrynet.cli import main as symnet_main
from symmetrynet.config import TrainConfig as SymTrainConfig
from symmetrynet.engine.checkpoint import save_checkpoint
from symmetrynet.model import ModelConfig
from symmetrynet.predictor import CHECKPOINT_KIND as SYMNET_KIND
from ycb_eval.cli import main as eval_main
from ycb_tools.cli import main as tools_main
from ycb_tools.reader import read_mask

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
# What the cases use: the shared bad files and checkpoints, and files only commands take


def _png(path: Path, image: np.ndarray) -> Path:
    assert cv2.imwrite(str(path), image), path
    return path


@pytest.fixture(scope="module")
def kit(tmp_path_factory, bad_files, bad_arrays, tiny_checkpoints):
    """The files of ``bad_files`` (tests/conftest.py) and the tiny checkpoints, with the files
    only the commands are given: depth as a float TIFF and as 3 channels, empty, one-pixel and
    half-size masks, labels with unknown ids or of one pixel, a results folder, a points file."""
    base = tmp_path_factory.mktemp("bad_input")
    k = copy.copy(bad_files)  # a SimpleNamespace: adding files leaves bad_files as it is
    k.symnet, k.dfsym = tiny_checkpoints.symnet, tiny_checkpoints.dfsym
    k.junk, _ = tiny_checkpoints.bad["symnet", "random bytes"]
    frame = k.frame = bad_arrays.frame
    # depth: millimetres, as most cameras write it (the frame stores 0.1 mm)
    depth_mm = np.round(frame.depth * 1000).astype(np.uint16)
    k.depth_rgb = _png(base / "depth_rgb.png", np.repeat(depth_mm[..., None], 3, axis=2))
    k.depth_float = base / "depth_float.tiff"
    assert cv2.imwrite(str(k.depth_float), frame.depth)
    # masks and labels
    mug, one = frame.mask(MUG), bad_arrays.one
    k.mask_empty = _png(base / "mask_empty.png", np.zeros_like(frame.label))
    k.mask_one = _png(base / "mask_one.png", one.astype(np.uint8) * 255)
    k.mask_small = _png(base / "mask_small.png", mug[::2, ::2].astype(np.uint8) * 255)
    label_30 = frame.label.copy()
    label_30[:10, :10] = 30
    k.label_30 = _png(base / "label_30.png", label_30)
    k.label_binary = _png(base / "label_binary.png", (frame.label > 0).astype(np.uint8) * 255)
    k.label_one = _png(base / "label_one.png", one.astype(np.uint8) * MUG)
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


# --------------------------------------------------------------------------------------------
# RGBA and grayscale colour


@pytest.mark.parametrize("command", list(PREDICT))
def test_unusable_colour_files_in_predict(kit, bad_colour_file, tmp_path, capsys, command):
    path, problem = bad_colour_file
    out = tmp_path / "out.json"
    prog, argv = PREDICT[command]
    fails(capsys, prog, argv(kit, rgb=path, out=out), str(path), problem, outputs=[out])


@pytest.mark.parametrize("command", list(PREDICT))
def test_rgba_colour_is_read_without_its_alpha(kit, tmp_path, capsys, command):
    out = tmp_path / "out.json"
    prog, argv = PREDICT[command]
    code, _, err = _run(prog, [str(a) for a in argv(kit, rgb=kit.rgba, out=out)], capsys)
    assert code == 0 and err == "", err
    assert set(json.loads(out.read_text())) <= {"symmetries", "objects"}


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


# --------------------------------------------------------------------------------------------
# Intrinsics that are not an invertible camera matrix


@pytest.mark.parametrize("command", list(PREDICT))
def test_bad_intrinsics_files_in_predict(kit, bad_intrinsics_file, tmp_path, capsys, command):
    path, problem = bad_intrinsics_file
    out = tmp_path / "out.json"
    prog, argv = PREDICT[command]
    fails(capsys, prog, argv(kit, intrinsics=path, out=out), str(path), problem, outputs=[out])


# --------------------------------------------------------------------------------------------
# Dataset frames: damaged files, meta files missing keys, unknown ids, implausible depth


ROOT_ENTRIES = [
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
    if entry == "ycb-tools check":
        code, out, err = _run("ycb-tools", ["check", str(root), "--list", str(list_file)], capsys)
        assert code == 1 and err == "" and "Traceback" not in out
        assert any(line.startswith("problem: ") and checked in line for line in out.splitlines())
    else:
        out = tmp_path / ("out.json" if "predict" in entry else "out")
        prog, argv = _on_root(kit, entry, root, list_file, out, results=True)
        fails(capsys, prog, argv, expected, outputs=[out])


@pytest.mark.parametrize("entry", ROOT_ENTRIES)
def test_damaged_frames(kit, damaged_frame, tmp_path, capsys, entry):
    root, expected = damaged_frame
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
    "symnet train",
    "dfsym train",
    "ycb-eval pose",
    "ycb-eval symmetry",
    "ycb-tools check",
]


@pytest.mark.parametrize("entry", LIST_ENTRIES)
def test_bad_list_files(kit, bad_list_file, tmp_path, capsys, entry):
    list_file, expected, case = bad_list_file.path, bad_list_file.expected, bad_list_file.case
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
}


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


@pytest.mark.parametrize("bad", BAD_CHECKPOINTS)
@pytest.mark.parametrize("entry", list(CHECKPOINT_ENTRIES))
def test_bad_checkpoints(kit, tiny_checkpoints, tmp_path, capsys, entry, bad):
    path, expected = tiny_checkpoints.bad[CHECKPOINT_ENTRIES[entry], bad]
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


# --------------------------------------------------------------------------------------------
# Config values out of range, through the flags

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
    "--init with --symnet": (["--init", "a.pt", "--symnet", "b.pt"], "give one"),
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
    "--budget-min 0": (["--budget-min", "0"], "budget_min must be > 0, got 0.0"),
    "--max-real-frames -1": (["--max-real-frames", "-1"], "max_real_frames must be >= 0"),
    "--max-symmetry-objects -1": (
        ["--max-symmetry-objects", "-1"],
        "max_symmetry_objects must be >= 0",
    ),
    "--real-list without --real-root": (["--real-list", "real.txt"], "needs real_root"),
    "--real-root missing": (
        ["--real-root", "no_such_real_root"],
        "no_such_real_root: real-frame root not found (--real-root)",
    ),
    "--real-root without its list": (
        ["--real-root", "{root}"],
        "image_sets/test.txt: list file not found (nor image_sets/real.txt; give --real-list)",
    ),
    "--real-list missing": (
        ["--real-root", "{root}", "--real-list", "no_such_list.txt"],
        "no_such_list.txt: list file not found (--real-list)",
    ),
}


@pytest.mark.parametrize("case", list(DEMO_FLAGS))
def test_demo_flags_out_of_range(kit, tmp_path, capsys, case):
    """Refused before any data is made or read (with --root the demo would otherwise fail
    on the missing image_sets/test.txt; the real frames are checked before it); ``{root}``
    is the sample root (no image_sets/real.txt nor test.txt)."""
    flags, expected = DEMO_FLAGS[case]
    out = tmp_path / "demo"
    flags = [str(kit.root) if f == "{root}" else f for f in flags]
    argv = ["demo", "--root", kit.root, "--out", out, *flags]
    fails(capsys, "dfsym", argv, expected, outputs=[out])


def test_annotate_samples_out_of_range(kit, tmp_path, capsys):
    out = tmp_path / "table.json"
    argv = ["annotate", kit.points, "--out", out, "--samples", "0"]
    fails(capsys, "symnet", argv, "--samples must be >= 1, got 0", outputs=[out])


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
