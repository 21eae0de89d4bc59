"""The typed configuration of ``dfsym train``, saved in every checkpoint as plain dicts."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field

from densefusion_sym.model import SYM_FEATURES, SYM_MODES
from densefusion_sym.posenet import PoseNetConfig
from symmetrynet.engine.checkpoint import dataclass_from_dict
from symmetrynet.engine.options import ExtraData, check_run_options, extra_data_from_dicts
from symmetrynet.losses import LossConfig
from symmetrynet.model import ModelConfig
from symmetrynet.predictor import PredictConfig, predict_config_from_dict
from ycb_tools import registry


@dataclass
class ScheduleConfig:
    """DenseFusion's loss weight and schedule.

    Attributes:
        w: confidence regulariser of the estimator loss (0.015).
        decay_margin: metres; when the mean validation distance first falls under it, lr and w
            are multiplied by ``lr_rate`` and ``w_rate`` (0.016, 0.3, 0.3).
        refine_margin: metres; under it the estimator is frozen and the refiner trains (0.013).
        refine_start_epoch: start the refiner at this epoch whatever the distance (-1 = only by
            the margin, as released; short runs never reach the margin).
        decay_start_epoch: decay lr and w (once) from this epoch on whatever the distance
            (-1 = only by the margin, as released).
        sym_weight: lambda of the SymmetryNet loss in mode "joint".
        rotation_weight: weight of a rotation-only term added to the estimator loss: every
            point's rotation scored in the model frame, mean_j |R_i x_j - R_gt x_j| (nearest
            point for symmetric classes), averaged over the points without confidences, so
            that the translation error does not drown the rotation's (0 = DenseFusion's loss).
    """

    w: float = 0.015
    decay_margin: float = 0.016
    refine_margin: float = 0.013
    lr_rate: float = 0.3
    w_rate: float = 0.3
    refine_start_epoch: int = -1
    decay_start_epoch: int = -1
    sym_weight: float = 1.0
    rotation_weight: float = 0.0

    def __post_init__(self) -> None:
        if not self.w > 0:
            raise ValueError(f"w must be > 0, got {self.w}")
        for name in ("decay_margin", "refine_margin"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be > 0 metres, got {getattr(self, name)}")
        for name in ("lr_rate", "w_rate"):
            if not 0 < getattr(self, name) <= 1:
                raise ValueError(f"{name} must be in (0, 1], got {getattr(self, name)}")
        for name in ("sym_weight", "rotation_weight"):
            if not 0 <= getattr(self, name) < math.inf:
                raise ValueError(f"{name} must be >= 0 and finite, got {getattr(self, name)}")


@dataclass
class TrainConfig:
    """Everything a DenseFusion-sym training run depends on.

    Attributes:
        data, train_list, val_list, out: dataset root, list files, run folder.
        extra_data: more roots whose frames are mixed with ``data``'s (e.g. real frames
            beside renders); each keeps its own models.
        sym: "none", "frozen" or "joint" (see :mod:`densefusion_sym.model`).
        sym_features: with symmetry features on, which: "points" (every point's own slot
            features: the default, measurably better), "summary" (the summary vector, the
            paper's design), "both", or "embedding" (a control: each point's hidden
            SymmetryNet feature in place of its symmetry outputs, to tell a gain of the
            symmetry predictions from one of a second point network).
        symnet_checkpoint: a ``symnet train`` checkpoint: the fixed provider in mode "frozen"
            (required), the starting weights in mode "joint" (optional).
        init_checkpoint: a ``dfsym train`` checkpoint or exported weights (the shipped ones,
            say) whose networks this run starts from: estimator, refiner and SymmetryNet, with
            fresh optimisers, schedule and epochs (DenseFusion's ``--resume_posenet``), e.g. to
            fine-tune on more or other data. Its network settings (sym, sym_features, network)
            must be this run's; its SymmetryNet configuration becomes this run's.
        epochs, batch_size, lr: Adam, DenseFusion's lr 1e-4.
        num_points, num_model_points, crop_size: samples (1000 points, 500 model points).
        min_points: objects with fewer valid depth pixels in the mask are neither sampled for
            training nor estimated.
        refine_iterations: refiner iterations (2).
        depth_gate: only the mask's points within this many metres of its median depth are
            sampled, in training and estimation (0 = all). Real masks hold background depth:
            on the 31 real development frames the shipped joint model's ADD-S AUC is 63.7 with
            all points and 81.8 with a 0.1 m gate; on realistic renders 78.9 and 84.1, on clean
            ones 86.3 either way. Checkpoints saved before the option get the default.
        symmetric_list: registry list of classes trained with ADD-S ("posecnn" or "bop").
        max_val_samples: validation objects per epoch (0 = all).
        device: "auto" (CUDA when available), "cpu" or "cuda"; under torchrun each process
            takes ``cuda:LOCAL_RANK``.
        checkpoint_every: also write ``last.pt`` every this many steps (0 = once an epoch).
        max_seconds: stop the run after the step at which this many seconds of training
            (wall time, from the start of this process's first epoch) have passed; mid-epoch,
            ``last.pt`` is written there and a resumed run (which may change or drop the limit)
            goes on from it (0 = no limit; :func:`symmetrynet.engine.fit.run_epochs`).
        amp: mixed precision of the forward passes: "none", "bf16" or "fp16" (CUDA).
        sync_bn: synchronise batch norm (SymmetryNet's) across torchrun processes (CUDA).
    """

    data: str = ""
    train_list: str = ""
    val_list: str = ""
    extra_data: list[ExtraData] = field(default_factory=list)
    out: str = "runs/dfsym"
    sym: str = "joint"
    sym_features: str = "points"
    symnet_checkpoint: str = ""
    init_checkpoint: str = ""
    epochs: int = 10
    batch_size: int = 8
    lr: float = 1e-4
    workers: int = 0
    seed: int = 0
    device: str = "auto"
    num_points: int = 1000
    num_model_points: int = 500
    crop_size: int = 160
    min_points: int = 50
    refine_iterations: int = 2
    depth_gate: float = 0.1
    symmetric_list: str = registry.DEFAULT_SYMMETRIC_LIST
    max_val_samples: int = 200
    checkpoint_every: int = 0
    max_seconds: float = 0.0
    amp: str = "none"
    sync_bn: bool = False
    network: PoseNetConfig = field(default_factory=PoseNetConfig)
    schedule: ScheduleConfig = field(default_factory=ScheduleConfig)
    symnet_model: ModelConfig = field(default_factory=ModelConfig)
    symnet_loss: LossConfig = field(default_factory=LossConfig)
    symnet_predict: PredictConfig = field(default_factory=lambda: PredictConfig(refine=False))
    """How the pose estimator reports the symmetries it used (a by-product of the pose):
    without the proposal refinement, which costs more than the pose itself. Its sample sizes
    (num_points, crop_size, min_points) are the pose network's own: one sample feeds both."""

    def __post_init__(self) -> None:
        if self.sym not in SYM_MODES:
            raise ValueError(f"sym must be one of {SYM_MODES}, got {self.sym!r}")
        if self.sym_features not in SYM_FEATURES:
            raise ValueError(
                f"sym_features must be one of {SYM_FEATURES}, got {self.sym_features!r}"
            )
        if self.init_checkpoint and self.symnet_checkpoint:
            raise ValueError(
                "init_checkpoint and symnet_checkpoint: give one (the SymmetryNet weights of "
                "an init_checkpoint run come from it)"
            )
        if self.sym == "frozen" and not (self.symnet_checkpoint or self.init_checkpoint):
            raise ValueError("sym 'frozen' needs symnet_checkpoint (a symnet train checkpoint)")
        for name in ("epochs", "batch_size", "num_points", "num_model_points", "min_points"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")
        if self.refine_iterations < 0:
            raise ValueError(f"refine_iterations must be >= 0, got {self.refine_iterations}")
        if not 0 <= self.depth_gate < math.inf:
            raise ValueError(f"depth_gate must be >= 0 metres, got {self.depth_gate}")
        if not 0 < self.lr < math.inf:
            raise ValueError(f"lr must be > 0 and finite, got {self.lr}")
        if not 0 <= self.max_seconds < math.inf:
            raise ValueError(f"max_seconds must be >= 0 and finite, got {self.max_seconds}")
        registry.symmetric_class_list(self.symmetric_list)
        check_run_options(self)
        p = self.symnet_predict
        p.num_points, p.crop_size, p.min_points = self.num_points, self.crop_size, self.min_points

    def to_dict(self) -> dict:
        return asdict(self)


def train_config_from_dict(d: dict) -> TrainConfig:
    d = dict(d)
    # checkpoints written before sym_features existed all used the summary
    d.setdefault("sym_features", "summary")
    # and before the network's output and centring options, DenseFusion's per-point poses of
    # the absolute cloud
    network = {"output": "pose", "centre": False, **d.pop("network", {})}
    parts = {
        "network": dataclass_from_dict(PoseNetConfig, network),
        "schedule": dataclass_from_dict(ScheduleConfig, d.pop("schedule", {})),
        "symnet_model": dataclass_from_dict(ModelConfig, d.pop("symnet_model", {})),
        "symnet_loss": dataclass_from_dict(LossConfig, d.pop("symnet_loss", {})),
        "symnet_predict": predict_config_from_dict(d.pop("symnet_predict", {})),
        "extra_data": extra_data_from_dicts(d.pop("extra_data", [])),
    }
    return dataclass_from_dict(TrainConfig, {**d, **parts})
