"""symmetrynet.engine.checkpoint: checkpoints of a kind, their errors, export, configs."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import pytest
import torch

from symmetrynet.engine.checkpoint import (
    CheckpointError,
    checkpoint_contents,
    dataclass_from_dict,
    export_weights,
    load_checkpoint,
    save_checkpoint,
)


def _payload() -> dict:
    return {
        "config": {"lr": 1e-3, "model": {"width": 8}},
        "model": {"w": torch.arange(6.0).reshape(2, 3), "n": torch.tensor(5)},
        "optimizer": {"state": {}},
        "val": {"score": 0.5},
        "epoch": 3,
    }


def test_a_checkpoint_loads_back_what_was_saved(tmp_path: Path):
    path = save_checkpoint(tmp_path / "sub" / "a.pt", "symmetrynet", _payload())
    assert path == tmp_path / "sub" / "a.pt"
    data = load_checkpoint(path, "symmetrynet")
    assert data["kind"] == "symmetrynet" and data["epoch"] == 3
    assert data["config"] == {"lr": 1e-3, "model": {"width": 8}}
    assert data["model"]["w"].tolist() == [[0.0, 1.0, 2.0], [3.0, 4.0, 5.0]]
    assert sorted(p.name for p in path.parent.iterdir()) == ["a.pt"]  # no temporary left


@pytest.mark.parametrize(
    ("content", "message"),
    [
        (None, "checkpoint file not found"),
        (b"not a checkpoint", r"not a readable checkpoint \(\w+\)"),
        ("list", "not a densefusion-sym checkpoint"),
        ("no_kind", "not a densefusion-sym checkpoint"),
        ("other", "holds a 'densefusion_sym' model, expected 'symmetrynet'"),
    ],
)
def test_unusable_files_raise_one_checkpoint_error_naming_the_file(tmp_path, content, message):
    path = tmp_path / "c.pt"
    if isinstance(content, bytes):
        path.write_bytes(content)
    elif content == "list":
        torch.save([1, 2], path)
    elif content == "no_kind":
        torch.save({"model": {}}, path)
    elif content == "other":
        save_checkpoint(path, "densefusion_sym", {"model": {}})
    with pytest.raises(CheckpointError, match=f"^{path}: {message}") as info:
        load_checkpoint(path, "symmetrynet")
    assert "\n" not in str(info.value)


def test_a_checkpoint_error_is_a_value_error():
    assert issubclass(CheckpointError, ValueError)


@pytest.mark.parametrize(
    ("error", "message"),
    [
        (KeyError("model"), r"incomplete checkpoint \(no 'model' entry\)"),
        (RuntimeError("size mismatch"), "the weights do not fit the model configuration"),
        (TypeError("bad field"), r"unusable checkpoint configuration \(bad field\)"),
        (ValueError("bad value"), r"unusable checkpoint configuration \(bad value\)"),
    ],
)
def test_checkpoint_contents_turns_build_errors_into_one_line(error, message):
    with pytest.raises(CheckpointError, match=f"^x.pt: {message}"):
        with checkpoint_contents("x.pt"):
            raise error


def test_export_keeps_the_inference_part_in_half_precision(tmp_path: Path):
    src = save_checkpoint(tmp_path / "last.pt", "symmetrynet", _payload())
    dst = export_weights(src, tmp_path / "w.pt", "symmetrynet")
    data = load_checkpoint(dst, "symmetrynet")
    assert set(data) == {"kind", "config", "model", "val", "epoch"}
    assert data["model"]["w"].dtype == torch.float16 and data["model"]["n"].dtype == torch.int64
    assert data["model"]["w"].tolist() == [[0.0, 1.0, 2.0], [3.0, 4.0, 5.0]]
    assert data["val"] == {"score": 0.5} and data["epoch"] == 3


def test_export_in_full_precision_with_another_config(tmp_path: Path):
    src = save_checkpoint(tmp_path / "last.pt", "symmetrynet", _payload())
    dst = export_weights(src, tmp_path / "w.pt", "symmetrynet", half=False, config={"lr": 1})
    data = load_checkpoint(dst, "symmetrynet")
    assert data["model"]["w"].dtype == torch.float32 and data["config"] == {"lr": 1}


def test_export_of_a_checkpoint_without_weights_names_the_missing_entry(tmp_path: Path):
    src = save_checkpoint(tmp_path / "last.pt", "symmetrynet", {"config": {}})
    with pytest.raises(CheckpointError, match=r"incomplete checkpoint \(no 'model' entry\)"):
        export_weights(src, tmp_path / "w.pt", "symmetrynet")


@dataclass
class _Point:
    x: float = 0.0
    y: float = 0.0


def test_dataclass_from_dict_builds_the_dataclass():
    assert dataclass_from_dict(_Point, {"x": 1.5}) == _Point(1.5, 0.0)


def test_dataclass_from_dict_names_the_unknown_fields():
    with pytest.raises(ValueError, match=r"unknown _Point fields \['a', 'z'\]"):
        dataclass_from_dict(_Point, {"x": 1.0, "z": 2, "a": 3})
