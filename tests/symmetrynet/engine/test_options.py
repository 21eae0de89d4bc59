"""symmetrynet.engine.options: the run options' checks both trainers' configs share."""

from __future__ import annotations

from types import SimpleNamespace

import pytest

from densefusion_sym.config import TrainConfig as PoseTrainConfig
from symmetrynet.config import TrainConfig as SymTrainConfig
from symmetrynet.engine.options import check_run_options


def _options(**kw) -> SimpleNamespace:
    values = dict(seed=0, workers=0, max_val_samples=0, checkpoint_every=0, lr_step_epochs=0,
                  lr_gamma=0.1, device="cpu", amp="none")  # fmt: skip
    return SimpleNamespace(**{**values, **kw})


def test_the_trainers_configs_check_their_run_options():
    with pytest.raises(ValueError, match="amp must be one of"):
        SymTrainConfig(amp="fp8")
    with pytest.raises(ValueError, match="checkpoint_every must be >= 0"):
        PoseTrainConfig(checkpoint_every=-1)
    with pytest.raises(ValueError, match="workers must be >= 0"):
        SymTrainConfig(workers=-2)


@pytest.mark.parametrize(
    "amp_device", [("none", "cpu"), ("bf16", "auto"), ("fp16", "cuda")], ids=str
)
def test_valid_options_pass(amp_device: tuple[str, str]):
    amp, device = amp_device
    assert check_run_options(_options(amp=amp, device=device, lr_gamma=1.0, seed=7)) is None


@pytest.mark.parametrize(
    ("fields", "message"),
    [
        ({"seed": -1}, "seed must be >= 0, got -1"),
        ({"workers": -2}, "workers must be >= 0, got -2"),
        ({"max_val_samples": -1}, "max_val_samples must be >= 0, got -1"),
        ({"checkpoint_every": -1}, "checkpoint_every must be >= 0, got -1"),
        ({"lr_step_epochs": -3}, "lr_step_epochs must be >= 0, got -3"),
        ({"lr_gamma": 0.0}, r"lr_gamma must be in \(0, 1\], got 0.0"),
        ({"lr_gamma": 1.5}, r"lr_gamma must be in \(0, 1\], got 1.5"),
        ({"device": "tpu"}, "device must be auto, cpu or cuda, got 'tpu'"),
        ({"amp": "fp8"}, r"amp must be one of \('none', 'bf16', 'fp16'\), got 'fp8'"),
    ],
)
def test_each_bad_option_is_refused_by_name(fields: dict, message: str):
    with pytest.raises(ValueError, match=message):
        check_run_options(_options(**fields))


def test_a_config_without_an_lr_schedule_skips_its_checks():
    cfg = _options()
    del cfg.lr_gamma, cfg.lr_step_epochs
    assert check_run_options(cfg) is None
