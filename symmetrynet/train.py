"""Training loop of SymmetryNet (``symnet train``): Adam, validation by symmetry best-F1 each
epoch, ``last.pt`` / ``best.pt`` checkpoints with the typed config, resume.

The loop lives apart from the model: :func:`train_step` is one optimisation step,
:func:`validate` the PR evaluation, :func:`train` the epochs.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn
from torch.utils.data import DataLoader

from symmetrynet.config import TrainConfig, train_config_from_dict
from symmetrynet.engine.checkpoint import checkpoint_contents, dataclass_from_dict, load_checkpoint
from symmetrynet.engine.distributed import Context, gather
from symmetrynet.engine.fit import EpochEnd, run_training
from symmetrynet.engine.fit import train_step as engine_step
from symmetrynet.engine.options import data_sources
from symmetrynet.engine.precision import autocast, float32
from symmetrynet.geometry import Reflection, Rotation, Symmetry
from symmetrynet.losses import symmetry_loss
from symmetrynet.model import ModelConfig, SymmetryNet
from symmetrynet.predictor import CHECKPOINT_KIND, aggregate, candidates
from symmetrynet.targets import build_targets, symmetry_centre
from ycb_eval.symmetry_metrics import MatchRecords, match, pr_curve
from ycb_tools import registry
from ycb_tools.batch import Batch
from ycb_tools.dataset import PoseDataset, SampleConfig, make_datasets

logger = logging.getLogger(__name__)


class SymmetryNetWithLoss(nn.Module):
    """SymmetryNet and its multi-task loss as one module (what DistributedDataParallel wraps):
    a batch in, the loss parts out (scalars, float32; the forward under ``cfg.amp``)."""

    def __init__(self, model: SymmetryNet, cfg: TrainConfig):
        super().__init__()
        self.model, self.cfg = model, cfg

    def forward(self, batch: Batch) -> dict[str, torch.Tensor]:
        """The loss parts of :func:`symmetrynet.losses.symmetry_loss`, the scalar (shape ())
        ones, of a batch of B samples (points (B, N, 3)); ``"total"`` is the one to optimise."""
        cfg = self.cfg
        points = batch.points
        with autocast(cfg.amp, points.device):
            pred = self.model(batch.img, points, batch.choose)
        pred = float32(pred)
        m = cfg.model
        targets = build_targets(
            points, batch, m.max_order, cfg.loss.match_tolerance, m.counterparts, m.match_points
        )
        parts = symmetry_loss(points, pred, targets, cfg.loss, m.explicit_normals)
        return {k: v for k, v in parts.items() if v.ndim == 0}


def train_step(
    model: SymmetryNet,
    optimizer: torch.optim.Optimizer,
    batch: Batch,
    cfg: TrainConfig,
    loss: nn.Module | None = None,
    ctx: Context | None = None,
    scaler: torch.amp.GradScaler | None = None,
) -> dict[str, float]:
    """One optimisation step on a batch; returns the loss parts as floats.

    Args:
        loss: the (possibly DistributedDataParallel-wrapped) :class:`SymmetryNetWithLoss` of
            ``model``; built here when None.
        ctx: the process group (a non-finite loss on any rank stops every rank).
        scaler: fp16 loss scaling.
    """
    loss = loss or SymmetryNetWithLoss(model, cfg)
    return engine_step(loss, model, optimizer, batch, ctx, scaler)


def _np(x: torch.Tensor) -> np.ndarray:
    return x.detach().double().cpu().numpy()


def gt_symmetries(batch: Batch, b: int) -> list[Symmetry]:
    """The valid GT symmetries of sample ``b`` of a batch, typed."""
    out: list[Symmetry] = []
    for k in torch.nonzero(batch.ref_valid[b]).flatten().tolist():
        out.append(Reflection(_np(batch.ref_point[b, k]), _np(batch.ref_normal[b, k])))
    for k in torch.nonzero(batch.rot_valid[b]).flatten().tolist():
        out.append(
            Rotation(
                _np(batch.rot_point[b, k]), _np(batch.rot_axis[b, k]), int(batch.rot_order[b, k])
            )
        )
    return out


def validate(
    model: SymmetryNet, loader: DataLoader, cfg: TrainConfig, ctx: Context | None = None
) -> dict:
    """Aggregated predictions against the GT of every validation object (no visibility
    verification: the samples carry no depth image). Each rank predicts its share of the
    objects (``loader``); the matches are gathered, so every rank returns the same summary:
    per-type PR summaries and ``"score"``, the mean best-F1 over the types that have GT."""
    model.eval()
    device = next(model.parameters()).device
    records: dict[str, MatchRecords] = {}
    errors: dict[str, list[float]] = {"ref_angle_deg": [], "rot_angle_deg": [], "centre_mm": []}
    seen = 0
    anchor = cfg.predict.aggregation.anchor
    with torch.no_grad():
        for batch in loader:
            batch = batch.to(device)
            with autocast(cfg.amp, device):
                pred = model(batch.img, batch.points, batch.choose, matches=False)
            pred = float32(pred)
            for name, values in point_errors(batch, pred).items():
                errors[name] += values
            for b, cand in enumerate(candidates(batch.points, pred, anchor)):
                points = batch.points[b].double().cpu().numpy()
                found = aggregate(points, cand, cfg.predict.aggregation)
                match(found, gt_symmetries(batch, b), points, records)
                seen += 1
    merged: dict[str, MatchRecords] = {}
    all_errors: dict[str, list[float]] = {name: [] for name in errors}
    total_seen = 0
    for part, part_errors, count in gather((records, errors, seen), ctx or Context()):
        total_seen += count
        for name, values in part_errors.items():
            all_errors[name] += values
        for kind, rec in part.items():
            m = merged.setdefault(kind, MatchRecords.empty())
            m.confidences += rec.confidences
            m.true_positive += rec.true_positive
            m.num_gt += rec.num_gt
    summary: dict[str, Any] = {kind: pr_curve(rec).to_dict() for kind, rec in merged.items()}
    scored = [summary[k]["best_f1"] for k, rec in merged.items() if rec.num_gt]
    summary["score"] = float(np.mean(scored)) if scored else 0.0
    summary["objects"] = total_seen
    for name, values in all_errors.items():
        summary[name] = float(np.median(values)) if values else None
    return summary


def point_errors(batch: Batch, pred) -> dict[str, list[float]]:
    """Per-point accuracy of a batch's predictions, one value per GT symmetry / object:
    ``ref_angle_deg`` / ``rot_angle_deg``, for each GT plane (axis), the smallest over the
    slots of the median over points of the angle between the point's normal (axis) and the
    GT's (degrees, sign-free); ``centre_mm``, per object with a symmetry, the distance of the
    predicted centre (median over points) to the GT symmetry centre (millimetres)."""
    points = batch.points
    centre = symmetry_centre(
        batch.ref_point.to(points), batch.ref_normal.to(points), batch.ref_valid,
        batch.rot_point.to(points), batch.rot_axis.to(points), batch.rot_valid,
        batch.t.to(points),
    )  # fmt: skip
    found = (points + pred.centre).median(dim=1).values
    has = batch.ref_valid.any(1) | batch.rot_valid.any(1)
    out = {"centre_mm": (1000 * (found - centre).norm(dim=-1))[has].tolist()}
    for name, dirs, gt, valid in (
        ("ref_angle_deg", pred.ref_normal, batch.ref_normal, batch.ref_valid),
        ("rot_angle_deg", pred.rot_axis, batch.rot_axis, batch.rot_valid),
    ):
        if dirs.shape[2] == 0:
            out[name] = []
            continue
        gt = F.normalize(gt.to(points), dim=-1)  # (B, K, 3)
        cos = torch.einsum("bnmc,bkc->bnmk", dirs, gt).abs().clamp(max=1.0)
        angle = torch.rad2deg(torch.acos(cos)).median(dim=1).values  # (B, M, K)
        out[name] = angle.min(dim=1).values[valid].tolist()
    return out


def train(
    cfg: TrainConfig,
    resume: bool = False,
    progress: Callable[[int, int, dict], None] | None = None,
) -> dict:
    """Train SymmetryNet (one process or a torchrun rank; ``resume`` from ``cfg.out/last.pt``;
    see :func:`symmetrynet.engine.fit.run_training`); returns the last validation summary
    (or {})."""
    return run_training(
        cfg, CHECKPOINT_KIND, train_config_from_dict, lambda: _datasets(cfg),
        lambda ctx, resumed: SymmetryNetTask(cfg, ctx, resumed), resume, progress,
    )  # fmt: skip


def load_init(
    model: SymmetryNet, path: str | Path, config: ModelConfig, device: torch.device | str = "cpu"
) -> None:
    """Load the network weights of ``path`` (a ``symnet train`` checkpoint or exported
    weights, float16 ones included) into ``model``, whose ModelConfig is ``config``.

    Raises:
        CheckpointError: the file is missing, not a SymmetryNet checkpoint, or unusable.
        ValueError: its network was built with other settings (each named, both values).
    """
    state = load_checkpoint(path, CHECKPOINT_KIND, map_location=device)
    with checkpoint_contents(path):
        theirs = dataclass_from_dict(ModelConfig, state["config"]["model"])
    differ = [
        f"{k} ({getattr(theirs, k)!r} there, {v!r} here)"
        for k, v in asdict(config).items()
        if getattr(theirs, k) != v
    ]
    if differ:
        differ_text = ", ".join(differ)
        raise ValueError(f"{path}: init_checkpoint has other network settings: {differ_text}")
    with checkpoint_contents(path):
        model.load_state_dict(state["model"])
    logger.info("network initialised from %s", path)


class SymmetryNetTask:
    """SymmetryNet's side of :func:`symmetrynet.engine.fit.fit`: Adam with a step lr
    schedule, validation by the mean best-F1 over the types (the training loss when there is
    no validation set), ``best_score`` in the checkpoints."""

    kind = CHECKPOINT_KIND
    find_unused = False

    def __init__(self, cfg: TrainConfig, ctx: Context, resumed: bool = False):
        self.cfg, self.ctx = cfg, ctx
        self.model = SymmetryNet(cfg.model).to(ctx.device)
        if cfg.init_checkpoint and not resumed:  # a resumed run's weights are its own
            load_init(self.model, cfg.init_checkpoint, cfg.model, ctx.device)
        self.loss = SymmetryNetWithLoss(self.model, cfg)
        self.adam = torch.optim.Adam(self.model.parameters(), lr=cfg.lr)
        step, gamma = (cfg.lr_step_epochs, cfg.lr_gamma) if cfg.lr_step_epochs else (1, 1.0)
        self.scheduler = torch.optim.lr_scheduler.StepLR(self.adam, step_size=step, gamma=gamma)
        self.best = -math.inf

    def optimizer(self) -> torch.optim.Optimizer:
        return self.adam

    def end_epoch(self, epoch: int, means: dict[str, float], val: DataLoader | None) -> EpochEnd:
        self.scheduler.step()
        summary = validate(self.model, val, self.cfg, self.ctx) if val is not None else {}
        score = summary.get("score", -means.get("total", 0.0))
        improved, self.best = score > self.best, max(self.best, score)
        brief = _brief(summary)
        return EpochEnd({"epoch": epoch, "train": means, "val": brief}, improved, summary, brief)

    def state_dict(self) -> dict:
        return {
            "optimizer": self.adam.state_dict(),
            "scheduler": self.scheduler.state_dict(),
            "best_score": self.best,
        }

    def load_state_dict(self, state: dict) -> None:
        self.adam.load_state_dict(state["optimizer"])
        if "scheduler" in state:
            self.scheduler.load_state_dict(state["scheduler"])
        self.best = state["best_score"]


def _datasets(cfg: TrainConfig) -> tuple[PoseDataset, PoseDataset | None]:
    sample = SampleConfig(
        num_points=cfg.train_points or cfg.predict.num_points,
        crop_size=cfg.predict.crop_size,
        roll_deg=cfg.roll_deg,
        # the GT of a sample is padded to the network's slots (the paper assigns every GT
        # symmetry to a slot): an object with more symmetries than slots is refused, named,
        # or with skip_over_slots left out of the index
        max_reflections=max(cfg.model.num_reflections, registry.MAX_REFLECTIONS),
        max_rotations=max(cfg.model.num_rotations, registry.MAX_ROTATIONS),
        skip_over_slots=cfg.skip_over_slots,
    )
    train_set, val_set = make_datasets(data_sources(cfg), sample)
    if val_set is not None:  # validation sees what inference sees
        val_set.config.num_points = cfg.predict.num_points
    return train_set, val_set


def _brief(summary: dict) -> dict:
    """The numbers of a validation summary, without the curves."""
    brief = {}
    for k, v in summary.items():
        brief[k] = {m: x for m, x in v.items() if m != "curve"} if isinstance(v, dict) else v
    return brief
