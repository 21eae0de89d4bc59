"""densefusion_sym.cli: ``dfsym predict`` on real frames, and the bad inputs of ``dfsym``."""

from __future__ import annotations

import json

import cv2
import numpy as np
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


@pytest.mark.parametrize(
    "flag, value",
    [("--depth-gate", v) for v in ("-0.1", "far", "inf")]
    + [("--icp-iterations", v) for v in ("-1", "two", "1.5")],
)
def test_predict_with_a_bad_depth_gate_or_icp_exits_2(ycb_sample_root, flag, value, capsys):
    argv = ["predict", "--root", str(ycb_sample_root), "--frame", "0000/000001"]
    with pytest.raises(SystemExit) as exit_:
        main([*argv, flag, value])
    err = capsys.readouterr().err.strip().splitlines()
    assert exit_.value.code == 2 and len(err) == 1, err
    assert f"argument {flag}" in err[0] and value in err[0], err


@pytest.fixture(scope="module")
def exported(trained_run, tmp_path_factory):
    """``dfsym export`` of the trained run's last.pt: {"fp32": path, "fp16": path}."""
    base = tmp_path_factory.mktemp("export")
    paths = {"fp32": base / "fp32.pt", "fp16": base / "fp16.pt"}
    src = str(trained_run.out / "last.pt")
    assert main(["export", "--checkpoint", src, "--out", str(paths["fp32"]), "--fp32"]) == 0
    assert main(["export", "--checkpoint", src, "--out", str(paths["fp16"])]) == 0
    return paths


def test_export_keeps_the_weights_and_drops_the_training_state(exported, trained_run):
    import torch

    full = torch.load(trained_run.out / "last.pt", weights_only=True)
    for kind, dtype in (("fp32", torch.float32), ("fp16", torch.float16)):
        data = torch.load(exported[kind], weights_only=True)
        assert set(data) == {"kind", "config", "model", "val", "epoch"}
        assert data["config"]["data"] == trained_run.root.name  # no local paths
        assert data["config"]["sym"] == "joint" and data["epoch"] == full["epoch"]
        for name, w in full["model"].items():
            if w.is_floating_point():
                assert data["model"][name].dtype == dtype
                torch.testing.assert_close(data["model"][name].float(), w, atol=1e-3, rtol=1e-3)
    assert exported["fp16"].stat().st_size < 0.6 * exported["fp32"].stat().st_size


def _tiny_train_args(root, out) -> list[str]:
    """``dfsym train`` flags of a one-epoch CPU run on the tiny dataset (the trained run's
    sizes and network settings)."""
    return [
        "train", "--data", str(root), "--train-list", str(root / "image_sets/train.txt"),
        "--out", str(out), "--epochs", "1", "--batch-size", "4", "--points", "64",
        "--model-points", "100", "--crop-size", "64", "--max-val", "6", "--device", "cpu",
    ]  # fmt: skip


def test_train_init_starts_from_the_exported_weights(exported, trained_run, tmp_path):
    """``--init`` (float16 exported weights): a run at a negligible lr ends with the init's
    parameters, its SymmetryNet configuration taken from them, and resumes."""
    import torch

    from densefusion_sym.build import CHECKPOINT_KIND
    from symmetrynet.engine.checkpoint import load_checkpoint

    out = tmp_path / "run"
    argv = _tiny_train_args(trained_run.root, out) + ["--sym", "joint", "--lr", "1e-12"]
    assert main([*argv, "--init", str(exported["fp16"])]) == 0
    init = load_checkpoint(exported["fp16"], CHECKPOINT_KIND)
    state = load_checkpoint(out / "last.pt", CHECKPOINT_KIND)
    assert state["config"]["init_checkpoint"] == str(exported["fp16"])
    assert state["config"]["symnet_model"] == init["config"]["symnet_model"]
    names = {n for n, _ in torch.nn.Module.named_parameters(_model(state))}
    assert names and names <= set(init["model"])
    for name in names:
        torch.testing.assert_close(
            state["model"][name], init["model"][name].float(), atol=1e-4, rtol=0
        )
    assert main(["train", "--resume", str(out), "--epochs", "2"]) == 0
    assert load_checkpoint(out / "last.pt", CHECKPOINT_KIND)["epoch"] == 1


def _model(state: dict):
    from densefusion_sym.build import build_model
    from densefusion_sym.config import train_config_from_dict

    cfg = train_config_from_dict(state["config"])
    cfg.init_checkpoint = ""
    return build_model(cfg, load_symnet=False)


@pytest.mark.parametrize(
    "flags, named",
    [(["--sym", "none"], "sym ('joint' there, 'none' here)"),
     (["--sym", "joint", "--output", "pose"],
      "network.output ('coordinates' there, 'pose' here)")],
    ids=["another mode", "another output"],
)  # fmt: skip
def test_train_init_with_other_network_settings_exits_2(
    exported, trained_run, tmp_path, capsys, flags, named
):
    out = tmp_path / "run"
    argv = _tiny_train_args(trained_run.root, out) + flags
    assert main([*argv, "--init", str(exported["fp32"])]) == 2
    err = capsys.readouterr().err
    assert str(exported["fp32"]) in err and named in err
    assert not (out / "last.pt").exists()


def test_predict_without_checkpoint_uses_the_shipped_weights(
    exported, ycb_sample_root, trained_run, tmp_path, monkeypatch
):
    """``--pretrained joint`` (the default) reads PRETRAINED["joint"] and estimates with the
    shipped depth gate: the same estimates as the run's checkpoint with that gate when the
    shipped file is its float32 export."""
    from densefusion_sym import estimator

    monkeypatch.setitem(estimator.PRETRAINED, "joint", exported["fp32"])
    frame = ["--root", str(ycb_sample_root), "--frame", "0000/000001"]
    shipped, own = tmp_path / "shipped.json", tmp_path / "own.json"
    assert main(["predict", *frame, "--out", str(shipped)]) == 0
    ckpt = str(trained_run.out / "last.pt")
    gate = str(estimator.PRETRAINED_DEPTH_GATE)
    argv = ["predict", "--checkpoint", ckpt, "--depth-gate", gate, *frame, "--out", str(own)]
    assert main(argv) == 0
    a, b = (json.loads(p.read_text())["objects"] for p in (shipped, own))
    assert [o["class_id"] for o in a] == [o["class_id"] for o in b] and a
    for x, y in zip(a, b, strict=True):
        np.testing.assert_allclose(x["t"], y["t"], atol=1e-6, rtol=0)
        np.testing.assert_allclose(x["R"], y["R"], atol=1e-5, rtol=0)


def test_predict_without_shipped_weights_exits_2_naming_the_file(
    ycb_sample_root, tmp_path, monkeypatch, capsys
):
    from densefusion_sym import estimator

    missing = tmp_path / "dfsym_plain_ycb.pt"
    monkeypatch.setitem(estimator.PRETRAINED, "plain", missing)
    argv = ["predict", "--pretrained", "plain", "--root", str(ycb_sample_root)]
    line = _fails([*argv, "--frame", "0000/000001"], capsys, str(missing))
    assert "ships no plain pose weights" in line


def test_export_of_a_missing_checkpoint_exits_2(tmp_path, capsys):
    argv = ["export", "--checkpoint", str(tmp_path / "no.pt"), "--out", str(tmp_path / "w.pt")]
    _fails(argv, capsys, "no.pt")
    assert not (tmp_path / "w.pt").exists()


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
