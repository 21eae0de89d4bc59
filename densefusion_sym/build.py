"""The networks of a DenseFusion-sym configuration, for training and for inference alike:
PoseNet, the refiner and (modes "frozen" and "joint") SymmetryNet, with the weights of a
SymmetryNet checkpoint, or of a whole earlier pose run, where the configuration names one."""

from __future__ import annotations

import torch

from densefusion_sym.config import TrainConfig, train_config_from_dict
from densefusion_sym.model import DenseFusionSym
from densefusion_sym.symfeatures import summary_size
from symmetrynet.engine.checkpoint import checkpoint_contents, dataclass_from_dict, load_checkpoint
from symmetrynet.model import FEATURE_DIM, ModelConfig, SymmetryNet
from symmetrynet.predictor import CHECKPOINT_KIND as SYMNET_KIND

CHECKPOINT_KIND = "densefusion_sym"
"""The kind of ``dfsym train`` checkpoints."""


def build_model(
    cfg: TrainConfig, device: torch.device | str = "cpu", load_symnet: bool = True
) -> DenseFusionSym:
    """The networks of a configuration. With ``load_symnet``, in mode "frozen" (and "joint"
    with a checkpoint) the SymmetryNet weights and ModelConfig come from
    ``cfg.symnet_checkpoint``, which updates ``cfg.symnet_model``, and every weight from
    ``cfg.init_checkpoint`` where it names one (:func:`load_init`); without it the networks are
    built from ``cfg.symnet_model`` for weights loaded afterwards (resume, inference)."""
    if cfg.init_checkpoint and load_symnet:
        return load_init(cfg, device)
    symnet = None
    if cfg.sym != "none":
        if cfg.symnet_checkpoint and load_symnet:
            state = load_checkpoint(cfg.symnet_checkpoint, SYMNET_KIND, map_location=device)
            with checkpoint_contents(cfg.symnet_checkpoint):
                cfg.symnet_model = dataclass_from_dict(ModelConfig, state["config"]["model"])
                symnet = SymmetryNet(cfg.symnet_model)
                symnet.load_state_dict(state["model"])
        else:
            symnet = SymmetryNet(cfg.symnet_model)
        m = cfg.symnet_model
        size = summary_size(m.num_reflections, m.num_rotations, m.max_order)
        cfg.network.sym_input = size if cfg.sym_features in ("summary", "both") else 0
        cfg.network.sym_point_input = size if cfg.sym_features in ("points", "both") else 0
        if cfg.sym_features == "embedding":
            cfg.network.sym_point_input = FEATURE_DIM
    else:
        cfg.network.sym_input = cfg.network.sym_point_input = 0
    embedding = cfg.sym != "none" and cfg.sym_features == "embedding"
    return DenseFusionSym(cfg.network, cfg.sym, symnet, embedding).to(device)


def network_settings(cfg: TrainConfig) -> dict:
    """What fixes the networks' shapes: sym, sym_features and each ``network.*`` field (after
    :func:`build_model` has derived the symmetry input sizes)."""
    network = {f"network.{k}": v for k, v in cfg.to_dict()["network"].items()}
    return {"sym": cfg.sym, "sym_features": cfg.sym_features, **network}


def load_init(cfg: TrainConfig, device: torch.device | str = "cpu") -> DenseFusionSym:
    """The networks of ``cfg`` with the weights of ``cfg.init_checkpoint`` (a ``dfsym train``
    checkpoint or exported weights, float16 ones included), whose SymmetryNet ModelConfig
    becomes ``cfg.symnet_model``.

    Raises:
        CheckpointError: the file is missing, not a pose checkpoint, or unusable.
        ValueError: its run had other network settings than ``cfg`` (each named, both values).
    """
    path = cfg.init_checkpoint
    state = load_checkpoint(path, CHECKPOINT_KIND, map_location=device)
    with checkpoint_contents(path):
        init = train_config_from_dict(state["config"])
    cfg.symnet_model = init.symnet_model
    model = build_model(cfg, device, load_symnet=False)
    ours, theirs = network_settings(cfg), network_settings(init)
    differ = [f"{k} ({theirs[k]!r} there, {v!r} here)" for k, v in ours.items() if theirs[k] != v]
    if differ:
        raise ValueError(
            f"{path}: init_checkpoint was trained with other network settings: " + ", ".join(differ)
        )
    with checkpoint_contents(path):
        model.load_state_dict(state["model"])
    return model
