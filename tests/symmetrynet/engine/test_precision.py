"""symmetrynet.engine.precision: amp modes, autocast, loss scaling, float32; bf16 training."""

from __future__ import annotations

import dataclasses
import logging
import math
from collections import namedtuple
from dataclasses import dataclass
from pathlib import Path

import pytest
import torch

from densefusion_sym.train import train as train_pose
from symmetrynet import train as symnet_train
from symmetrynet.config import TrainConfig as SymTrainConfig
from symmetrynet.engine.precision import AMP_MODES, autocast, check_amp, float32, grad_scaler

CPU, CUDA = torch.device("cpu"), torch.device("cuda")


def test_the_modes():
    assert AMP_MODES == ("none", "bf16", "fp16")


@pytest.mark.parametrize(("amp", "device"), [("none", CPU), ("bf16", CPU), ("fp16", CUDA)])
def test_check_amp_passes_the_modes_where_they_run(amp: str, device: torch.device):
    assert check_amp(amp, device) is None


def test_check_amp_refuses_fp16_on_the_cpu():
    with pytest.raises(ValueError, match=r"amp 'fp16' needs CUDA \(use 'bf16' on CPU\)"):
        check_amp("fp16", CPU)


def test_check_amp_refuses_an_unknown_mode():
    with pytest.raises(ValueError, match="amp must be one of .*, got 'fp8'"):
        check_amp("fp8", CPU)


def test_a_training_run_refuses_fp16_on_the_cpu():
    with pytest.raises(ValueError, match="fp16' needs CUDA"):
        symnet_train.train(SymTrainConfig(amp="fp16", device="cpu"))


@pytest.mark.parametrize(("amp", "dtype"), [("none", torch.float32), ("bf16", torch.bfloat16)])
def test_autocast_runs_the_forward_in_the_modes_dtype(amp: str, dtype: torch.dtype):
    layer = torch.nn.Linear(4, 2)
    with autocast(amp, CPU):
        out = layer(torch.ones(3, 4))
    assert out.dtype == dtype and out.shape == (3, 2)


@pytest.mark.parametrize(("amp", "enabled"), [("none", False), ("bf16", False), ("fp16", True)])
def test_only_fp16_scales_the_loss(amp: str, enabled: bool):
    assert grad_scaler(amp, CPU).is_enabled() is enabled


@dataclass
class _Outputs:
    value: torch.Tensor
    index: torch.Tensor
    extra: dict
    note: str = "kept"


def test_float32_casts_every_floating_tensor_through_containers():
    half = torch.tensor([1.5, -2.25], dtype=torch.bfloat16)
    index = torch.tensor([3, 4])
    nested = _Outputs(half, index, {"a": [half, (half.half(), 7)], "b": None})
    got = float32(nested)
    assert isinstance(got, _Outputs) and got.note == "kept"
    assert got.value.dtype == torch.float32 and got.value.tolist() == [1.5, -2.25]
    assert got.index.dtype == torch.int64 and got.index.tolist() == [3, 4]
    a = got.extra["a"]
    assert isinstance(a, list) and isinstance(a[1], tuple) and a[1][1] == 7
    assert a[0].dtype == a[1][0].dtype == torch.float32 and a[1][0].tolist() == [1.5, -2.25]
    assert got.extra["b"] is None
    assert nested.value.dtype == torch.bfloat16  # the input is left as it was


def test_bf16_autocast_trains_symmetrynet_with_finite_losses(bf16_symnet_run: Path, read_log):
    log = read_log(bf16_symnet_run)
    assert [r["epoch"] for r in log] == [0, 1]
    assert all(math.isfinite(r["train"]["total"]) for r in log)


@pytest.fixture(scope="module")
def bf16_pose_run(pose_config, tmp_path_factory) -> tuple[dict, Path]:
    """(summary, folder) of 2 epochs (estimator, then refiner) of the pose network in bf16."""
    out = tmp_path_factory.mktemp("bf16_pose") / "p"
    return train_pose(pose_config(out, epochs=2, amp="bf16")), out


def test_bf16_autocast_trains_the_pose_network_to_a_finite_distance(bf16_pose_run):
    summary, _ = bf16_pose_run
    assert math.isfinite(summary["distance"])


def test_bf16_autocast_trains_both_stages_of_the_pose_network(bf16_pose_run, read_log):
    _, out = bf16_pose_run
    assert [r["stage"] for r in read_log(out)] == ["estimator", "refiner"]


def test_float32_keeps_namedtuples_and_fields_without_init():
    pair = namedtuple("Pair", "values count")
    out = float32(pair(torch.ones(2, dtype=torch.bfloat16), 3))
    assert type(out) is pair and out.values.dtype == torch.float32 and out.count == 3

    @dataclasses.dataclass
    class Derived:
        values: torch.Tensor
        size: int = dataclasses.field(init=False, default=5)

    derived = float32(Derived(torch.ones(1, dtype=torch.float16)))
    assert derived.values.dtype == torch.float32 and derived.size == 5


@pytest.mark.parametrize("native", [True, False])
def test_bf16_on_a_cpu_without_native_bfloat16_warns(native, monkeypatch, caplog):
    from symmetrynet.engine import precision

    monkeypatch.setattr(precision, "cpu_has_native_bf16", lambda: native)
    with caplog.at_level(logging.WARNING, logger=precision.__name__):
        check_amp("bf16", CPU)
        check_amp("none", CPU)
    warned = [r.getMessage() for r in caplog.records]
    if native:
        assert warned == []
    else:
        assert len(warned) == 1 and "without native bfloat16" in warned[0], warned


def test_cpu_has_native_bf16_is_a_bool():
    from symmetrynet.engine.precision import cpu_has_native_bf16

    assert isinstance(cpu_has_native_bf16(), bool)
