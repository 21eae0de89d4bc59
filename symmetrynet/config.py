"""The typed configuration of ``symnet train``, saved in every checkpoint as plain dicts."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field

from symmetrynet.engine.checkpoint import dataclass_from_dict
from symmetrynet.engine.options import ExtraData, check_run_options, extra_data_from_dicts
from symmetrynet.losses import LossConfig
from symmetrynet.model import ModelConfig
from symmetrynet.predictor import PredictConfig, predict_config_from_dict


@dataclass
class TrainConfig:
    """Everything a SymmetryNet training run depends on.

    Attributes:
        data: dataset root (YCB-Video layout).
        train_list, val_list: list files of frames (val_list may be empty: no validation).
        extra_data: more roots whose frames are mixed with ``data``'s, each with its own
            classes, models and symmetry table (procedural shapes beside the 21 YCB-Video
            objects, say).
        init_checkpoint: a ``symnet train`` checkpoint or exported weights (the shipped ones)
            whose network this run starts from, with a fresh optimiser, schedule and epochs
            (to fine-tune on more or other data); its ModelConfig must be this run's.
        out: run folder (checkpoints ``last.pt`` and ``best.pt``, ``log.jsonl``).
        epochs, batch_size, lr: Adam with the paper's lr 1e-4; the paper's batch is 32.
        workers: DataLoader worker processes.
        seed: torch seed of the run.
        max_val_samples: validation objects per epoch (0 = all).
        device: "auto" (CUDA when available), "cpu" or "cuda"; under torchrun each process
            takes ``cuda:LOCAL_RANK``.
        lr_step_epochs, lr_gamma: multiply the lr by ``lr_gamma`` every ``lr_step_epochs``
            epochs (0 = constant lr, the paper).
        checkpoint_every: also write ``last.pt`` every this many steps (0 = once an epoch).
        max_seconds: stop the run after the step at which this many seconds of training
            (wall time, from the start of this process's first epoch) have passed; mid-epoch,
            ``last.pt`` is written there and a resumed run (which may change or drop the limit)
            goes on from it (0 = no limit; :func:`symmetrynet.engine.fit.run_epochs`).
        amp: mixed precision of the forward passes: "none", "bf16" or "fp16" (CUDA).
        sync_bn: synchronise batch norm across the processes of a torchrun run (CUDA).
        train_points: points per training sample (0 = ``predict.num_points``); the network
            takes any number, so training may use fewer points than inference.
        roll_deg: +-degrees of random rotation of the training clouds about the optical axis.
        skip_over_slots: leave the objects with more symmetries than the network's slots out
            of the data (counted in the log; a prism of many planes for a network of 3
            reflection slots, say) instead of stopping the run at the first one.
        model, loss: the network and its training loss.
        predict: the inference settings saved with the weights (what ``symnet predict``
            uses). Its sample sizes (``num_points``, ``crop_size``) are also the training and
            validation samples' (``train_points`` may give training fewer points): the network
            sees at inference what it saw in training.
    """

    data: str = ""
    train_list: str = ""
    val_list: str = ""
    extra_data: list[ExtraData] = field(default_factory=list)
    init_checkpoint: str = ""
    out: str = "runs/symnet"
    epochs: int = 10
    batch_size: int = 8
    lr: float = 1e-4
    workers: int = 0
    seed: int = 0
    max_val_samples: int = 200
    device: str = "auto"
    lr_step_epochs: int = 0
    lr_gamma: float = 0.1
    checkpoint_every: int = 0
    max_seconds: float = 0.0
    amp: str = "none"
    sync_bn: bool = False
    train_points: int = 0
    roll_deg: float = 45.0
    skip_over_slots: bool = False
    model: ModelConfig = field(default_factory=ModelConfig)
    loss: LossConfig = field(default_factory=LossConfig)
    predict: PredictConfig = field(default_factory=PredictConfig)

    def __post_init__(self) -> None:
        if self.epochs < 1:
            raise ValueError(f"epochs must be >= 1, got {self.epochs}")
        if self.batch_size < 1:
            raise ValueError(f"batch_size must be >= 1, got {self.batch_size}")
        if not 0 < self.lr < math.inf:
            raise ValueError(f"lr must be > 0 and finite, got {self.lr}")
        if self.train_points < 0:
            raise ValueError(f"train_points must be >= 0, got {self.train_points}")
        if not 0 <= self.roll_deg <= 180:
            raise ValueError(f"roll_deg must be in [0, 180] degrees, got {self.roll_deg}")
        if not 0 <= self.max_seconds < math.inf:
            raise ValueError(f"max_seconds must be >= 0 and finite, got {self.max_seconds}")
        check_run_options(self)

    def to_dict(self) -> dict:
        return asdict(self)


def train_config_from_dict(d: dict) -> TrainConfig:
    d = dict(d)
    model = dataclass_from_dict(ModelConfig, d.pop("model", {}))
    loss = dataclass_from_dict(LossConfig, d.pop("loss", {}))
    predict = predict_config_from_dict(d.pop("predict", {}))
    extra = extra_data_from_dicts(d.pop("extra_data", []))
    parts = {"model": model, "loss": loss, "predict": predict, "extra_data": extra}
    return dataclass_from_dict(TrainConfig, {**d, **parts})
