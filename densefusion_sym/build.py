"""The networks of a DenseFusion-sym configuration, for training and for inference alike:
PoseNet, the refiner and (modes "frozen" and "joint") SymmetryNet, with the weights of a
SymmetryNet checkpoint where the configuration names one."""

from __future__ import annotations

import torch

from densefusion_sym.config import TrainConfig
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
    ``cfg.symnet_checkpoint``, which updates ``cfg.symnet_model``; without it the networks are
    built from ``cfg.symnet_model`` for weights loaded afterwards (resume, inference)."""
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
