"""densefusion_sym.build: the networks of each mode, with a SymmetryNet checkpoint's weights."""

from __future__ import annotations

import pytest
import torch

from densefusion_sym.build import build_model
from densefusion_sym.config import TrainConfig
from densefusion_sym.posenet import PoseNetConfig
from symmetrynet.engine.checkpoint import load_checkpoint
from symmetrynet.model import FEATURE_DIM, ModelConfig
from symmetrynet.predictor import CHECKPOINT_KIND as SYMNET_KIND


def _cfg(sym: str, ckpt: str = "", features: str = "summary") -> TrainConfig:
    """Three classes: small heads (build_model keeps num_objects, sets sym_input)."""
    return TrainConfig(
        sym=sym, sym_features=features, symnet_checkpoint=ckpt, device="cpu",
        network=PoseNetConfig(num_objects=3),
    )  # fmt: skip


@pytest.mark.parametrize(
    "features, summary, per_point",
    [("points", 0, 92), ("summary", 92, 0), ("both", 92, 92), ("embedding", 0, FEATURE_DIM)],
)
def test_sym_features_choose_the_inputs(features: str, summary: int, per_point: int):
    """The default design is each point's own features; the summary is the paper's."""
    assert TrainConfig().sym_features == "points"
    cfg = _cfg("joint", features=features)
    model = build_model(cfg)
    assert (cfg.network.sym_input, cfg.network.sym_point_input) == (summary, per_point)
    assert (model.posenet.sym_mlp is not None) == bool(summary)
    assert (model.refiner.sym_point_mlp is not None) == bool(per_point)
    assert model.embedding == (features == "embedding")


def test_mode_none_has_no_symmetry_input():
    cfg = _cfg("none")
    model = build_model(cfg)
    assert model.sym == "none" and model.symnet is None
    assert cfg.network.sym_input == 0 and model.posenet.sym_mlp is None
    assert model.posenet.config.num_objects == model.refiner.config.num_objects == 3


@pytest.mark.parametrize(
    "slots, sym_input",
    [((3, 1, 10), 4 * (13 + 10)), ((2, 1, 4), 3 * (13 + 4)), ((1, 1, 2), 2 * (13 + 2))],
    ids=["3 planes, 1 axis, orders to 10", "2 planes, 1 axis, orders to 4", "1 plane, 1 axis"],
)
def test_joint_without_a_checkpoint_sizes_sym_input_from_the_model_config(slots, sym_input):
    """sym_input = (planes + axes) x (confidence 1 + outer 9 + point 3 + max_order)."""
    reflections, rotations, max_order = slots
    model_cfg = ModelConfig(
        num_reflections=reflections, num_rotations=rotations, max_order=max_order,
        color_channels=16, global_dim=32, embed_dim=4,
    )  # fmt: skip
    cfg = _cfg("joint")
    cfg.symnet_model = model_cfg
    model = build_model(cfg)
    assert cfg.network.sym_input == sym_input == model.posenet.config.sym_input
    assert model.symnet is not None and model.symnet.config == model_cfg
    assert model.posenet.sym_mlp[0].in_features == sym_input
    assert all(p.requires_grad for p in model.symnet.parameters())


def test_frozen_loads_the_checkpoint_weights_and_model_config(symnet_checkpoint, small_sym):
    cfg = _cfg("frozen", str(symnet_checkpoint))
    assert cfg.symnet_model == ModelConfig()  # the default until the checkpoint is read
    model = build_model(cfg)
    assert cfg.symnet_model == small_sym and cfg.network.sym_input == 92
    state = load_checkpoint(symnet_checkpoint, SYMNET_KIND)["model"]
    got = model.symnet.state_dict()
    assert set(got) == set(state)
    assert all(torch.equal(got[k], state[k]) for k in state)
    assert not any(p.requires_grad for p in model.symnet.parameters())


def test_joint_starts_from_the_checkpoint_weights(symnet_checkpoint):
    cfg = _cfg("joint", str(symnet_checkpoint))
    model = build_model(cfg)
    state = load_checkpoint(symnet_checkpoint, SYMNET_KIND)["model"]
    assert all(torch.equal(model.symnet.state_dict()[k], state[k]) for k in state)
    assert all(p.requires_grad for p in model.symnet.parameters())


def test_without_load_symnet_the_networks_come_from_the_config(symnet_checkpoint, small_sym):
    """Resume and inference build the networks from the saved config, weights loaded after."""
    cfg = _cfg("joint", str(symnet_checkpoint))
    cfg.symnet_model = small_sym
    torch.manual_seed(1)
    model = build_model(cfg, load_symnet=False)
    state = load_checkpoint(symnet_checkpoint, SYMNET_KIND)["model"]
    assert cfg.network.sym_input == 92 and model.symnet.config == small_sym
    assert not all(torch.equal(model.symnet.state_dict()[k], state[k]) for k in state)
