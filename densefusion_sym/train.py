"""Training loop of DenseFusion-sym (``dfsym train``): the estimator stage (PoseNet, with
SymmetryNet in mode "joint", loss = pose loss + lambda x SymmetryNet loss), then the refiner
stage once the validation distance is under the refine margin (the estimator frozen), with
DenseFusion's lr / w decay; ``last.pt`` / ``best.pt`` (best by mean validation distance),
``log.jsonl``, resume.

Conventions: metres; class ids 1-based in samples, 0-based class indices inside the networks.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from functools import cache

import numpy as np
import torch
from torch import nn
from torch.utils.data import DataLoader

from densefusion_sym.build import CHECKPOINT_KIND, build_model
from densefusion_sym.config import TrainConfig, train_config_from_dict
from densefusion_sym.correspondence import symmetric_coordinate_errors, symmetry_group
from densefusion_sym.loss import pose_distance, pose_loss, rotation_distances
from densefusion_sym.model import DenseFusionSym
from densefusion_sym.pose import Pose
from densefusion_sym.posenet import PoseOutput
from symmetrynet.engine.distributed import Context, gather
from symmetrynet.engine.fit import EpochEnd, run_training
from symmetrynet.engine.fit import train_step as engine_step
from symmetrynet.engine.options import data_sources
from symmetrynet.engine.precision import autocast, float32
from symmetrynet.losses import symmetry_loss
from symmetrynet.targets import build_targets
from ycb_tools import registry
from ycb_tools.batch import Batch
from ycb_tools.dataset import PoseDataset, SampleConfig, make_datasets

logger = logging.getLogger(__name__)


def symmetric_mask(class_ids: torch.Tensor, list_name: str) -> torch.Tensor:
    """(B,) bool: which 1-based class ids are on the registry's symmetric list."""
    ids = registry.symmetric_class_list(list_name).class_ids
    return torch.isin(class_ids, torch.tensor(sorted(ids), device=class_ids.device))


@cache
def class_groups(list_name: str, num_objects: int) -> tuple[torch.Tensor, torch.Tensor]:
    """Each class's proper symmetry group for the coordinate loss: (K, G, 4, 4) float32 model-
    frame motions and (K, G) bool valid, K = ``num_objects`` (0-based class index), padded with
    the identity. Classes on the registry's symmetric list get the group of their annotated
    symmetries (:func:`~densefusion_sym.correspondence.symmetry_group`), the others only the
    identity (as ADD treats them)."""
    ids = registry.symmetric_class_list(list_name).class_ids
    groups = [np.eye(4)[None] for _ in range(num_objects)]
    for class_id in ids:
        if class_id <= num_objects:
            s = registry.symmetries(class_id)
            groups[class_id - 1] = symmetry_group(
                s.reflection_points, s.reflection_normals, s.rotation_points, s.rotation_axes,
                s.rotation_orders,
            )  # fmt: skip
    size = max(len(g) for g in groups)
    out = np.tile(np.eye(4), (num_objects, size, 1, 1))
    valid = np.zeros((num_objects, size), dtype=bool)
    for k, g in enumerate(groups):
        out[k, : len(g)], valid[k, : len(g)] = g, True
    return torch.from_numpy(out).float(), torch.from_numpy(valid)


def coordinate_loss(
    output: PoseOutput, batch: Batch, cfg: TrainConfig, w: float
) -> tuple[torch.Tensor, torch.Tensor]:
    """The estimator loss of ``output="coordinates"``: DenseFusion's confidence-weighted form
    mean_i (e_i c_i - w log c_i) over every point's model-coordinate error e_i (metres; under
    the symmetry of its class that fits the sample best). Returns the loss and (B,) the mean
    coordinate error of each sample (detached)."""
    assert output.coordinates is not None
    groups, valid = class_groups(cfg.symmetric_list, cfg.network.num_objects)
    cls = (batch.class_id - 1).cpu()
    group, ok = groups[cls].to(batch.points.device), valid[cls].to(batch.points.device)
    observed = (batch.points - batch.t[:, None]) @ batch.R  # R^T (p - t), rows
    err = symmetric_coordinate_errors(output.coordinates, observed, group, ok)  # (B, N)
    c = output.confidence.clamp_min(1e-8)
    return (err * c - w * torch.log(c)).mean(), err.detach().mean(dim=1)


class Schedule:
    """DenseFusion's schedule state: current lr and w, whether they decayed, whether the
    refiner trains."""

    def __init__(self, cfg: TrainConfig):
        self.lr, self.w = cfg.lr, cfg.schedule.w
        self.decayed = False
        self.refining = False

    def state(self) -> dict:
        return {"lr": self.lr, "w": self.w, "decayed": self.decayed, "refining": self.refining}

    def load(self, state: dict) -> None:
        self.lr, self.w = float(state["lr"]), float(state["w"])
        self.decayed, self.refining = bool(state["decayed"]), bool(state["refining"])

    def update(self, cfg: TrainConfig, distance: float, next_epoch: int, optimizers) -> None:
        """After validation: decay once under the decay margin (or from ``decay_start_epoch``);
        refine under the refine margin (or from ``refine_start_epoch``)."""
        s = cfg.schedule
        self.start_decay(cfg, next_epoch, optimizers, distance < s.decay_margin)
        self.start_refiner(cfg, next_epoch, distance < s.refine_margin)

    def start_epoch(self, cfg: TrainConfig, epoch: int, optimizers) -> None:
        """At the start of ``epoch`` (a new run's first, or a run resumed at an epoch's
        start, whose stage epochs may have been changed): the stages due by epoch start now."""
        self.start_decay(cfg, epoch, optimizers)
        self.start_refiner(cfg, epoch)

    def start_decay(
        self, cfg: TrainConfig, epoch: int, optimizers, under_margin: bool = False
    ) -> None:
        """Multiply lr and w by their rates (once) from ``epoch`` on when it is
        ``decay_start_epoch`` or later, or when the distance is ``under_margin``; the
        optimisers' lr follows."""
        s = cfg.schedule
        by_epoch = 0 <= s.decay_start_epoch <= epoch
        if self.decayed or not (under_margin or by_epoch):
            return
        self.decayed = True
        self.lr *= s.lr_rate
        self.w *= s.w_rate
        for opt in optimizers:
            for group in opt.param_groups:
                group["lr"] = self.lr
        logger.info("lr %.2g, w %.3g from epoch %d", self.lr, self.w, epoch)

    def start_refiner(self, cfg: TrainConfig, epoch: int, under_margin: bool = False) -> None:
        """Refine from ``epoch`` on when it is ``refine_start_epoch`` or later, or when the
        distance is ``under_margin``: at the end of the epoch before, or as a run resumed
        at the start of ``epoch`` (whose ``refine_start_epoch`` may have been changed)."""
        by_epoch = 0 <= cfg.schedule.refine_start_epoch <= epoch
        if cfg.refine_iterations and not self.refining and (under_margin or by_epoch):
            self.refining = True
            logger.info("refiner training starts at epoch %d", epoch)


class DenseFusionSymWithLoss(nn.Module):
    """DenseFusion-sym's training losses as one module (what DistributedDataParallel wraps,
    with unused parameters allowed: one stage trains the estimator, the other the refiner):
    a batch in, the stage's loss parts out (scalars, float32; forwards under ``cfg.amp``).

    Estimator stage: the pose loss (+ lambda x SymmetryNet's loss in mode "joint"); refine
    stage: the summed distances after each refinement, the estimator under no_grad.
    """

    def __init__(self, model: DenseFusionSym, cfg: TrainConfig, schedule: Schedule):
        super().__init__()
        self.model, self.cfg, self.schedule = model, cfg, schedule

    def forward(self, batch: Batch) -> dict[str, torch.Tensor]:
        """The stage's loss parts, each a scalar (shape ()) float32 tensor, of a batch of B
        samples (points (B, N, 3)); ``"total"`` is the one to optimise."""
        model, cfg = self.model, self.cfg
        points, cls = batch.points, batch.class_id - 1
        symmetric = symmetric_mask(batch.class_id, cfg.symmetric_list)
        device = points.device
        parts: dict[str, torch.Tensor] = {}
        if not self.schedule.refining:
            with autocast(cfg.amp, device):
                output = model(batch.img, points, batch.choose, cls, matches=True)
            output = float32(output)
            if output.dense.coordinates is not None:
                total, err = coordinate_loss(output.dense, batch, cfg, self.schedule.w)
                parts["pose"], parts["coordinates"] = total, err.mean()
                distance = pose_distance(
                    output.pose.detach(), batch.model_points, batch.target, symmetric
                )
            else:
                pl = pose_loss(
                    output.dense.rotation(), output.dense.translation, output.dense.confidence,
                    batch.model_points, batch.target, symmetric, self.schedule.w,
                )  # fmt: skip
                total = parts["pose"] = pl.loss
                distance = pl.distance
            if cfg.schedule.rotation_weight > 0:
                d = rotation_distances(
                    output.dense.rotation(), batch.R, batch.model_points, symmetric
                )
                parts["rotation"] = d.mean()
                total = total + cfg.schedule.rotation_weight * parts["rotation"]
            if model.sym == "joint" and cfg.schedule.sym_weight > 0:
                m, loss_cfg = cfg.symnet_model, cfg.symnet_loss
                targets = build_targets(
                    points, batch, m.max_order, loss_cfg.match_tolerance, m.counterparts,
                    m.match_points,
                )  # fmt: skip
                sym = symmetry_loss(points, output.symmetry, targets, loss_cfg, m.explicit_normals)
                parts["sym"] = sym["total"]
                total = total + cfg.schedule.sym_weight * sym["total"]
            parts["dis"] = distance.detach().mean()
        else:
            with torch.no_grad(), autocast(cfg.amp, device):
                output = model(batch.img, points, batch.choose, cls)
            output = float32(output)
            pose, total = output.pose, points.new_zeros(())
            for _ in range(cfg.refine_iterations):
                pose = model.refine_step(points, output, cls, pose)
                d = pose_distance(pose, batch.model_points, batch.target, symmetric)
                total = total + d.mean()
            parts["refine"] = total.detach() / max(1, cfg.refine_iterations)
            parts["dis"] = d.detach().mean()
        parts["total"] = total
        return parts


def train_step(
    model: DenseFusionSym,
    optimizers: dict[str, torch.optim.Optimizer],
    batch: Batch,
    cfg: TrainConfig,
    schedule: Schedule,
    loss: nn.Module | None = None,
    ctx: Context | None = None,
    scaler: torch.amp.GradScaler | None = None,
) -> dict[str, float]:
    """One optimisation step: the estimator's (and SymmetryNet's, mode "joint") or, in the
    refine stage, the refiner's. Returns the loss parts and the mean distance as floats.

    Args:
        loss: the (possibly DistributedDataParallel-wrapped) :class:`DenseFusionSymWithLoss` of
            ``model``; built here when None.
        ctx: the process group (a non-finite loss on any rank stops every rank).
        scaler: fp16 loss scaling.
    """
    loss = loss or DenseFusionSymWithLoss(model, cfg, schedule)
    optimizer = optimizers["refiner" if schedule.refining else "estimator"]
    return engine_step(loss, model, optimizer, batch, ctx, scaler)


def estimate_batch(
    model: DenseFusionSym, batch: Batch, iterations: int
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Estimator + ``iterations`` refinements under no_grad: R (B, 3, 3), t (B, 3) and the
    estimator's confidence (B,)."""
    model.eval()
    output, pose = model.estimate(
        batch.img, batch.points, batch.choose, batch.class_id - 1, iterations
    )
    return pose.R, pose.t, output.dense.confidence.max(dim=1).values


def validate(
    model: DenseFusionSym,
    loader: DataLoader,
    cfg: TrainConfig,
    refine: bool,
    ctx: Context | None = None,
) -> dict:
    """Mean ADD / ADD-S distance (the loss's, per the symmetric list) of the final estimate
    over the validation objects, overall and per class id. Each rank estimates its share of
    the objects (``loader``); the distances are gathered, so every rank returns the same."""
    device = next(model.parameters()).device
    found: list[tuple[int, float]] = []
    for batch in loader:
        batch = batch.to(device)
        with autocast(cfg.amp, device):
            R, t, _ = estimate_batch(model, batch, cfg.refine_iterations if refine else 0)
        symmetric = symmetric_mask(batch.class_id, cfg.symmetric_list)
        pose = Pose(R.float(), t.float())
        d = pose_distance(pose, batch.model_points, batch.target, symmetric)
        found += zip(batch.class_id.tolist(), d.tolist(), strict=True)
    dists: list[float] = []
    per_class: dict[int, list[float]] = {}
    for part in gather(found, ctx or Context()):
        for cid, v in part:
            dists.append(v)
            per_class.setdefault(cid, []).append(v)
    return {
        "distance": float(np.mean(dists)) if dists else math.inf,
        "objects": len(dists),
        "per_class": {str(k): float(np.mean(v)) for k, v in sorted(per_class.items())},
    }


def _optimizers(model: DenseFusionSym, lr: float) -> dict[str, torch.optim.Optimizer]:
    return {
        "estimator": torch.optim.Adam(model.estimator_parameters(), lr=lr),
        "refiner": torch.optim.Adam(model.refiner.parameters(), lr=lr),
    }


RESUMABLE: tuple[str, ...] = ("schedule.refine_start_epoch", "schedule.decay_start_epoch")
"""What a resumed pose run may change beyond :data:`symmetrynet.engine.state.RESUMABLE`
(``dfsym train --resume RUN --refine-start-epoch E --decay-start-epoch D``): when the
refiner starts and when lr and w decay."""


def train(
    cfg: TrainConfig,
    resume: bool = False,
    progress: Callable[[int, int, dict], None] | None = None,
) -> dict:
    """Train DenseFusion-sym (one process or a torchrun rank; ``resume`` from
    ``cfg.out/last.pt``, with its schedule; see :func:`symmetrynet.engine.fit.run_training`);
    returns the last validation summary (or {})."""
    # what build_model derives from the SymmetryNet checkpoint comes from the run's own
    derived: tuple[str, ...] = ("network.sym_input", "network.sym_point_input")
    derived += ("symnet_model",) if cfg.symnet_checkpoint or cfg.init_checkpoint else ()
    return run_training(
        cfg, CHECKPOINT_KIND, train_config_from_dict, lambda: _datasets(cfg),
        lambda ctx, resumed: PoseTask(cfg, ctx, load_symnet=not resumed), resume, progress,
        derived, RESUMABLE,
    )  # fmt: skip


class PoseTask:
    """DenseFusion-sym's side of :func:`symmetrynet.engine.fit.fit`: one Adam for the
    estimator (with SymmetryNet in mode "joint") and one for the refiner, DenseFusion's
    schedule after each validation, ``best_distance`` (the lowest mean validation distance) in
    the checkpoints."""

    kind = CHECKPOINT_KIND
    find_unused = True  # one stage trains the estimator, the other the refiner

    def __init__(self, cfg: TrainConfig, ctx: Context, load_symnet: bool = True):
        self.cfg, self.ctx = cfg, ctx
        self.model = build_model(cfg, ctx.device, load_symnet=load_symnet)
        self.optimizers = _optimizers(self.model, cfg.lr)
        self.schedule = Schedule(cfg)
        self.schedule.start_epoch(cfg, 0, self.optimizers.values())  # a resume replaces it
        self.loss = DenseFusionSymWithLoss(self.model, cfg, self.schedule)
        self.best = math.inf

    def optimizer(self) -> torch.optim.Optimizer:
        return self.optimizers["refiner" if self.schedule.refining else "estimator"]

    def end_epoch(self, epoch: int, means: dict[str, float], val: DataLoader | None) -> EpochEnd:
        stage = "refiner" if self.schedule.refining else "estimator"
        summary: dict = {}
        if val is not None:
            summary = validate(self.model, val, self.cfg, self.schedule.refining, self.ctx)
        distance = summary.get("distance", means.get("dis", math.inf))
        improved, self.best = distance < self.best, min(self.best, distance)
        self.schedule.update(self.cfg, distance, epoch + 1, self.optimizers.values())
        record = {"epoch": epoch, "stage": stage, "train": means, "val": summary}
        return EpochEnd(record, improved, summary)

    def state_dict(self) -> dict:
        return {
            "optimizers": {k: v.state_dict() for k, v in self.optimizers.items()},
            "schedule": self.schedule.state(),
            "best_distance": self.best,
        }

    def load_state_dict(self, state: dict) -> None:
        for name, opt in self.optimizers.items():
            opt.load_state_dict(state["optimizers"][name])
        self.schedule.load(state["schedule"])
        position = state.get("position", {"epoch": state["epoch"] + 1, "step": 0})
        if position["step"] == 0:  # resumed at an epoch's start: its stage may start now
            self.schedule.start_epoch(self.cfg, position["epoch"], self.optimizers.values())
        self.best = state["best_distance"]


def _datasets(cfg: TrainConfig) -> tuple[PoseDataset, PoseDataset | None]:
    sample = SampleConfig(
        num_points=cfg.num_points, num_model_points=cfg.num_model_points,
        crop_size=cfg.crop_size, min_points=cfg.min_points, depth_gate=cfg.depth_gate,
    )  # fmt: skip
    return make_datasets(data_sources(cfg), sample)
