"""densefusion_sym.cli: ``dfsym predict`` on real frames, and the bad inputs of ``dfsym``."""

from __future__ import annotations

import json

import cv2
import pytest

from densefusion_sym.cli import main, train_flags
from densefusion_sym.config import TrainConfig
from ycb_tools import registry
from ycb_tools.reader import YCBVideo

FRAMES = ("0000/000001", "0000/000002")


@pytest.fixture(scope="module")
def predictions(ycb_sample_root, trained_run, tmp_path_factory):
    """``dfsym predict`` of the trained run's best.pt on two real frames: frame name ->
    (exit code, JSON written, --viz path)."""
    base = tmp_path_factory.mktemp("predict")
    out = {}
    for name in FRAMES:
        stem = name.replace("/", "_")
        json_path, viz = base / f"{stem}.json", base / f"{stem}.png"
        argv = ["predict", "--checkpoint", str(trained_run.out / "best.pt"),
                "--root", str(ycb_sample_root), "--frame", name, "--out", str(json_path),
                "--viz", str(viz)]  # fmt: skip
        code = main(argv)
        out[name] = (code, json.loads(json_path.read_text()) if code == 0 else None, viz)
    return out


def test_predict_exits_0_on_real_frames(predictions):
    assert [predictions[name][0] for name in FRAMES] == [0, 0]


def test_predict_writes_one_object_per_labelled_class(predictions, ycb_sample_root):
    dataset = YCBVideo(ycb_sample_root)
    for name in FRAMES:
        objects = predictions[name][1]["objects"]
        ids = sorted(dataset.frame(name).class_ids)
        assert [o["class_id"] for o in objects] == ids
        assert [o["name"] for o in objects] == [registry.class_name(c) for c in ids]


def test_predict_json_holds_poses_and_symmetries(predictions):
    for name in FRAMES:
        objects = predictions[name][1]["objects"]
        assert objects and all(len(o["R"]) == 3 and len(o["t"]) == 3 for o in objects)
        assert all(len(row) == 3 for o in objects for row in o["R"])
        assert all(len(o["quaternion_wxyz"]) == 4 and 0 < o["confidence"] < 1 for o in objects)
        assert all(o["name"] and isinstance(o["symmetries"], list) for o in objects)
        assert all("type" in s for o in objects for s in o["symmetries"])


def test_predict_viz_is_a_png_of_the_frame_size(predictions, ycb_sample_root):
    dataset = YCBVideo(ycb_sample_root)
    for name in FRAMES:
        viz = predictions[name][2]
        assert viz.read_bytes().startswith(b"\x89PNG")
        image = cv2.imread(str(viz), cv2.IMREAD_UNCHANGED)
        assert image.shape == dataset.frame(name).rgb.shape


def _fails(argv: list[str], capsys, match: str) -> str:
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and match in err[0], err
    return err[0]


def test_predict_with_a_symmetrynet_checkpoint_exits_2(symnet_checkpoint, ycb_sample_root, capsys):
    argv = ["predict", "--checkpoint", str(symnet_checkpoint), "--root", str(ycb_sample_root)]
    line = _fails([*argv, "--frame", "0000/000001"], capsys, "symmetrynet")
    assert line.startswith("dfsym predict: error: ")


def test_predict_root_without_frame_exits_2(tmp_path, capsys):
    argv = ["predict", "--checkpoint", str(tmp_path / "none.pt"), "--root", str(tmp_path)]
    assert _fails(argv, capsys, "--root needs --frame") == (
        "dfsym predict: error: --root needs --frame"
    )


def test_train_without_a_train_list_exits_2(tmp_path, capsys):
    assert main(["train", "--data", str(tmp_path), "--out", str(tmp_path / "x")]) == 2
    assert "--train-list" in capsys.readouterr().err
    assert not (tmp_path / "x").exists()


def test_demo_with_a_missing_root_exits_2(tmp_path, capsys):
    argv = ["demo", "--root", str(tmp_path / "missing"), "--out", str(tmp_path)]
    _fails(argv, capsys, "list file not found")


def test_train_flags_name_fields_of_the_config():
    cfg = TrainConfig()
    flags = train_flags()
    assert len({f.name for f in flags}) == len(flags)
    for flag in flags:
        owner = cfg
        *parents, leaf = flag.field.split(".")
        for part in parents:
            owner = getattr(owner, part)
        assert hasattr(owner, leaf), flag.field
    by_name = {f.name: f for f in flags}
    assert by_name["--sym"].choices == ("none", "frozen", "joint")
    assert by_name["--sym-weight"].field == "schedule.sym_weight"
