"""densefusion_sym.config: TrainConfig / ScheduleConfig validation and the dict round trip."""

from __future__ import annotations

import math

import pytest

from densefusion_sym.config import ScheduleConfig, TrainConfig, train_config_from_dict
from densefusion_sym.posenet import PoseNetConfig
from symmetrynet.model import ModelConfig
from symmetrynet.predictor import PredictConfig


def test_frozen_needs_a_symmetrynet_checkpoint():
    with pytest.raises(ValueError, match="symnet_checkpoint"):
        TrainConfig(sym="frozen")
    assert TrainConfig(sym="frozen", symnet_checkpoint="s.pt").symnet_checkpoint == "s.pt"


@pytest.mark.parametrize(
    "values, message",
    [
        ({"sym": "both"}, "sym must be one of ('none', 'frozen', 'joint'), got 'both'"),
        ({"epochs": 0}, "epochs must be >= 1, got 0"),
        ({"batch_size": 0}, "batch_size must be >= 1, got 0"),
        ({"num_points": 0}, "num_points must be >= 1, got 0"),
        ({"num_model_points": -1}, "num_model_points must be >= 1, got -1"),
        ({"num_model_points": 0}, "num_model_points must be >= 1, got 0"),
        ({"min_points": 0}, "min_points must be >= 1, got 0"),
        ({"refine_iterations": -1}, "refine_iterations must be >= 0, got -1"),
        ({"lr": 0.0}, "lr must be > 0 and finite, got 0.0"),
        ({"lr": math.inf}, "lr must be > 0 and finite, got inf"),
        ({"lr": math.nan}, "lr must be > 0 and finite, got nan"),
        ({"workers": -1}, "workers must be >= 0, got -1"),
        (
            {"symmetric_list": "x"},
            "unknown symmetric-class list 'x'; choose from ['bop', 'posecnn']",
        ),
        (
            {"symmetric_list": "all"},
            "unknown symmetric-class list 'all'; choose from ['bop', 'posecnn']",
        ),
        ({"device": "tpu"}, "device must be auto, cpu or cuda, got 'tpu'"),
        ({"seed": -1}, "seed must be >= 0, got -1"),
        ({"max_val_samples": -1}, "max_val_samples must be >= 0, got -1"),
        ({"max_seconds": -1.0}, "max_seconds must be >= 0 and finite, got -1.0"),
        ({"max_seconds": math.inf}, "max_seconds must be >= 0 and finite, got inf"),
    ],
    ids=lambda v: next(iter(v)) if isinstance(v, dict) else None,
)
def test_train_config_messages(values, message):
    with pytest.raises(ValueError) as e:
        TrainConfig(**{"sym": "none", **values})
    assert str(e.value) == message


@pytest.mark.parametrize(
    "values, message",
    [
        ({"w": 0.0}, "w must be > 0, got 0.0"),
        ({"decay_margin": 0.0}, "decay_margin must be > 0 metres, got 0.0"),
        ({"refine_margin": -0.01}, "refine_margin must be > 0 metres, got -0.01"),
        ({"lr_rate": 1.5}, "lr_rate must be in (0, 1], got 1.5"),
        ({"w_rate": 0.0}, "w_rate must be in (0, 1], got 0.0"),
        ({"sym_weight": -1.0}, "sym_weight must be >= 0 and finite, got -1.0"),
        ({"rotation_weight": float("inf")}, "rotation_weight must be >= 0 and finite, got inf"),
    ],
    ids=lambda v: next(iter(v)) if isinstance(v, dict) else None,
)
def test_schedule_config_messages(values, message):
    with pytest.raises(ValueError) as e:
        ScheduleConfig(**values)
    assert str(e.value) == message


def test_rates_of_one_and_a_zero_sym_weight_are_allowed():
    s = ScheduleConfig(lr_rate=1.0, w_rate=1.0, sym_weight=0.0)
    assert (s.lr_rate, s.w_rate, s.sym_weight) == (1.0, 1.0, 0.0)


def test_defaults_are_densefusion_s():
    cfg = TrainConfig()
    assert (cfg.sym, cfg.lr, cfg.num_points, cfg.num_model_points) == ("joint", 1e-4, 1000, 500)
    assert (cfg.refine_iterations, cfg.symmetric_list) == (2, "posecnn")
    s = cfg.schedule
    assert (s.w, s.decay_margin, s.refine_margin, s.lr_rate, s.w_rate) == (
        0.015, 0.016, 0.013, 0.3, 0.3,
    )  # fmt: skip
    assert cfg.symnet_predict.refine is False


def test_symnet_predict_takes_the_pose_network_sample_sizes():
    cfg = TrainConfig(sym="none", num_points=64, crop_size=48, min_points=20)
    p = cfg.symnet_predict
    assert (p.num_points, p.crop_size, p.min_points) == (64, 48, 20)


def test_dict_round_trip_keeps_every_field_and_type():
    cfg = TrainConfig(sym="frozen", symnet_checkpoint="s.pt", epochs=3, num_points=64)
    cfg.network = PoseNetConfig(num_objects=5, sym_input=92)
    cfg.schedule.refine_start_epoch = 2
    cfg.symnet_model = ModelConfig(color_channels=16, global_dim=32, embed_dim=4)
    back = train_config_from_dict(cfg.to_dict())
    assert back == cfg
    assert isinstance(back.network, PoseNetConfig) and isinstance(back.schedule, ScheduleConfig)
    assert isinstance(back.symnet_model, ModelConfig)
    assert isinstance(back.symnet_predict, PredictConfig)
    assert back.symnet_predict.num_points == 64


def test_from_dict_fills_missing_parts_with_defaults():
    """Missing parts get their defaults, but a network saved before the output and centring
    options is DenseFusion's (per-point poses of the absolute cloud), as it was trained."""
    back = train_config_from_dict({"sym": "none", "epochs": 4})
    assert back.epochs == 4 and back.network == PoseNetConfig(output="pose", centre=False)
    assert back.schedule == ScheduleConfig()
    saved = TrainConfig(sym="none").to_dict()
    assert train_config_from_dict(saved).network == PoseNetConfig()
    assert PoseNetConfig().output == "coordinates" and PoseNetConfig().centre


def test_a_config_saved_before_sym_features_existed_is_the_summary_design():
    saved = TrainConfig(sym="none").to_dict()
    del saved["sym_features"]
    assert train_config_from_dict(saved).sym_features == "summary"
    assert train_config_from_dict(TrainConfig().to_dict()).sym_features == "points"
