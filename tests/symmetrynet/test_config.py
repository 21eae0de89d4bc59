"""symmetrynet.config: the checks of TrainConfig and its round trip through plain dicts."""

from __future__ import annotations

import math

import pytest

from symmetrynet.config import TrainConfig, train_config_from_dict
from symmetrynet.model import ModelConfig


@pytest.mark.parametrize(
    ("fields", "message"),
    [
        ({"epochs": 0}, "epochs must be >= 1, got 0"),
        ({"batch_size": 0}, "batch_size must be >= 1, got 0"),
        ({"lr": 0.0}, "lr must be > 0 and finite, got 0.0"),
        ({"lr": math.inf}, "lr must be > 0 and finite, got inf"),
        ({"lr": -1.0}, "lr must be > 0 and finite, got -1.0"),
        ({"workers": -1}, "workers must be >= 0, got -1"),
        ({"max_val_samples": -1}, "max_val_samples must be >= 0, got -1"),
        ({"device": "gpu"}, "device must be auto, cpu or cuda, got 'gpu'"),
        ({"train_points": -1}, "train_points must be >= 0, got -1"),
        ({"roll_deg": 181.0}, r"roll_deg must be in \[0, 180\] degrees, got 181.0"),
        ({"max_seconds": -1.0}, "max_seconds must be >= 0 and finite, got -1.0"),
        ({"max_seconds": math.inf}, "max_seconds must be >= 0 and finite, got inf"),
        ({"seed": -1}, "seed must be >= 0, got -1"),  # the run options' checks
    ],
)
def test_impossible_values_are_refused_by_name(fields: dict, message: str):
    with pytest.raises(ValueError, match=message) as info:
        TrainConfig(**fields)
    assert "\n" not in str(info.value)


def test_a_config_comes_back_from_its_dict():
    cfg = TrainConfig(epochs=3, lr=1e-3, model=ModelConfig(global_dim=64), amp="bf16")
    cfg.predict.num_points = 96
    cfg.predict.aggregation.method = "dbscan"
    back = train_config_from_dict(cfg.to_dict())
    assert back == cfg
    assert back.model.global_dim == 64 and back.predict.aggregation.method == "dbscan"


def test_missing_fields_take_their_defaults():
    back = train_config_from_dict({"epochs": 2, "model": {"embed_dim": 4}})
    assert back.epochs == 2 and back.model.embed_dim == 4
    assert back.lr == TrainConfig().lr and back.model.global_dim == ModelConfig().global_dim


@pytest.mark.parametrize(
    ("d", "message"),
    [
        ({"nonsense": 1}, r"unknown TrainConfig fields \['nonsense'\]"),
        ({"model": {"width": 2}}, r"unknown ModelConfig fields \['width'\]"),
        ({"loss": {"gain": 2}}, r"unknown LossConfig fields \['gain'\]"),
        ({"predict": {"k": 2}}, r"unknown PredictConfig fields \['k'\]"),
    ],
)
def test_unknown_fields_are_refused_by_name(d: dict, message: str):
    with pytest.raises(ValueError, match=message):
        train_config_from_dict(d)
