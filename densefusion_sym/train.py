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
from pathlib import Path

import numpy as np
import torch
from torch import nn
from torch.utils.data import DataLoader

from densefusion_sym.config import TrainConfig, train_config_from_dict
from densefusion_sym.loss import pose_distance, pose_loss
from densefusion_sym.model import DenseFusionSym
from densefusion_sym.pose import Pose
from densefusion_sym.symfeatures import summary_size
from symmetrynet.checkpoint import (
    checkpoint_contents,
    dataclass_from_dict,
    load_checkpoint,
    save_checkpoint,
)
from symmetrynet.distributed import (
    Context,
    all_finite,
    gather,
    in_group,
    wrap,
)
from symmetrynet.loop import (
    Position,
    autocast,
    check_amp,
    float32,
    grad_scaler,
    load_resume_state,
    make_datasets,
    non_finite_message,
    optimise,
    resume_position,
    rng_state,
    run_epochs,
    set_rng_state,
    validation_loader,
)
from symmetrynet.losses import symmetry_loss
from symmetrynet.model import ModelConfig, SymmetryNet
from symmetrynet.predictor import CHECKPOINT_KIND as SYMNET_KIND
from symmetrynet.targets import build_targets
from symmetrynet.train import batch_to
from ycb_tools import registry
from ycb_tools.dataset import SampleConfig

logger = logging.getLogger(__name__)

CHECKPOINT_KIND = "densefusion_sym"


def symmetric_mask(class_ids: torch.Tensor, list_name: str) -> torch.Tensor:
    """(B,) bool: which 1-based class ids are on the registry's symmetric list."""
    ids = registry.symmetric_class_list(list_name).class_ids
    ids = torch.tensor(sorted(ids), device=class_ids.device)
    return torch.isin(class_ids, ids)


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
        cfg.network.sym_input = summary_size(m.num_reflections, m.num_rotations, m.max_order)
    else:
        cfg.network.sym_input = 0
    return DenseFusionSym(cfg.network, cfg.sym, symnet).to(device)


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
        """After validation: decay once under the decay margin; refine under the refine margin
        (or from ``refine_start_epoch``)."""
        s = cfg.schedule
        if not self.decayed and distance < s.decay_margin:
            self.decayed = True
            self.lr *= s.lr_rate
            self.w *= s.w_rate
            for opt in optimizers:
                for group in opt.param_groups:
                    group["lr"] = self.lr
            logger.info("distance %.4f m < %.3f: lr %.2g, w %.3g", distance, s.decay_margin,
                        self.lr, self.w)  # fmt: skip
        by_epoch = 0 <= s.refine_start_epoch <= next_epoch
        if cfg.refine_iterations and not self.refining and (distance < s.refine_margin or by_epoch):
            self.refining = True
            logger.info("refiner training starts at epoch %d", next_epoch)


class PoseTrainingLoss(nn.Module):
    """DenseFusion-sym's training losses as one module (what DistributedDataParallel wraps,
    with unused parameters allowed: one stage trains the estimator, the other the refiner):
    a batch in, the stage's loss parts out (scalars, float32; forwards under ``cfg.amp``).

    Estimator stage: the pose loss (+ lambda x SymmetryNet's loss in mode "joint"); refine
    stage: the summed distances after each refinement, the estimator under no_grad.
    """

    def __init__(self, model: DenseFusionSym, cfg: TrainConfig, schedule: Schedule):
        super().__init__()
        self.model, self.cfg, self.schedule = model, cfg, schedule

    def forward(self, batch: dict) -> dict[str, torch.Tensor]:
        model, cfg = self.model, self.cfg
        points, cls = batch["points"], batch["class_id"] - 1
        symmetric = symmetric_mask(batch["class_id"], cfg.symmetric_list)
        device = points.device
        parts: dict[str, torch.Tensor] = {}
        if not self.schedule.refining:
            with autocast(cfg.amp, device):
                fwd = model(batch["img"], points, batch["choose"], cls, matches=True)
            fwd = float32(fwd)
            pl = pose_loss(
                fwd.dense.rotation(), fwd.dense.translation, fwd.dense.confidence,
                batch["model_points"], batch["target"], symmetric, self.schedule.w,
            )  # fmt: skip
            total = parts["pose"] = pl.loss
            if model.sym == "joint" and cfg.schedule.sym_weight > 0:
                m, loss_cfg = cfg.symnet_model, cfg.symnet_loss
                targets = build_targets(
                    points, batch, m.max_order, loss_cfg.match_tolerance, m.counterparts,
                    m.match_points,
                )  # fmt: skip
                sym = symmetry_loss(points, fwd.symmetry, targets, loss_cfg, m.explicit_normals)
                parts["sym"] = sym["total"]
                total = total + cfg.schedule.sym_weight * sym["total"]
            parts["dis"] = pl.distance.detach().mean()
        else:
            with torch.no_grad(), autocast(cfg.amp, device):
                fwd = model(batch["img"], points, batch["choose"], cls)
            fwd = float32(fwd)
            pose, total = fwd.pose, points.new_zeros(())
            for _ in range(cfg.refine_iterations):
                pose = model.refine_step(points, fwd, cls, pose)
                d = pose_distance(pose, batch["model_points"], batch["target"], symmetric)
                total = total + d.mean()
            parts["refine"] = total.detach() / max(1, cfg.refine_iterations)
            parts["dis"] = d.detach().mean()
        parts["total"] = total
        return parts


def train_step(
    model: DenseFusionSym,
    optimizers: dict[str, torch.optim.Optimizer],
    batch: dict,
    cfg: TrainConfig,
    schedule: Schedule,
    loss: nn.Module | None = None,
    ctx: Context | None = None,
    scaler: torch.amp.GradScaler | None = None,
) -> dict[str, float]:
    """One optimisation step: the estimator's (and SymmetryNet's, mode "joint") or, in the
    refine stage, the refiner's. Returns the loss parts and the mean distance as floats.

    Args:
        loss: the (possibly DistributedDataParallel-wrapped) :class:`PoseTrainingLoss` of
            ``model``; built here when None.
        ctx: the process group (a non-finite loss on any rank stops every rank).
        scaler: fp16 loss scaling.
    """
    model.train()
    parts = (loss or PoseTrainingLoss(model, cfg, schedule))(batch)
    total = parts["total"]
    if not all_finite(total, ctx or Context()):
        raise FloatingPointError(non_finite_message(total))
    optimizer = optimizers["refiner" if schedule.refining else "estimator"]
    optimise(total, optimizer, scaler)
    return {k: float(v.detach()) for k, v in parts.items()}


def estimate_batch(
    model: DenseFusionSym, batch: dict, iterations: int
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Estimator + ``iterations`` refinements under no_grad: R (B, 3, 3), t (B, 3) and the
    estimator's confidence (B,)."""
    model.eval()
    cls = batch["class_id"] - 1
    with torch.no_grad():
        fwd = model(batch["img"], batch["points"], batch["choose"], cls)
        pose = fwd.pose
        for _ in range(iterations):
            pose = model.refine_step(batch["points"], fwd, cls, pose)
    return pose.R, pose.t, fwd.dense.confidence.max(dim=1).values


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
        batch = batch_to(batch, device)
        with autocast(cfg.amp, device):
            R, t, _ = estimate_batch(model, batch, cfg.refine_iterations if refine else 0)
        symmetric = symmetric_mask(batch["class_id"], cfg.symmetric_list)
        pose = Pose(R.float(), t.float())
        d = pose_distance(pose, batch["model_points"], batch["target"], symmetric)
        found += zip(batch["class_id"].tolist(), d.tolist(), strict=True)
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


def train(
    cfg: TrainConfig,
    resume: bool = False,
    progress: Callable[[int, int, dict], None] | None = None,
) -> dict:
    """Train DenseFusion-sym; returns the last validation summary (or {}).

    Runs as one process, or as one of the processes of ``torchrun`` (DistributedDataParallel:
    each rank takes ``cfg.batch_size`` samples a step; rank 0 writes the checkpoints and the
    log).

    Args:
        resume: continue from ``cfg.out/last.pt`` (its config must match, except epochs):
            at the epoch and step it was saved at, with its schedule and RNG states.
        progress: called after every step with (step in epoch, steps per epoch, losses).
    """
    return in_group(cfg.device, lambda ctx: _train(cfg, ctx, resume, progress))


def _train(cfg: TrainConfig, ctx: Context, resume: bool, progress) -> dict:
    out = Path(cfg.out)
    device = ctx.device
    check_amp(cfg.amp, device)
    torch.manual_seed(cfg.seed)
    sample = SampleConfig(
        num_points=cfg.num_points, num_model_points=cfg.num_model_points, crop_size=cfg.crop_size
    )
    train_set, val_set = make_datasets(cfg.data, cfg.train_list, cfg.val_list, sample)
    state = None
    if resume:
        # what build_model derived from the SymmetryNet checkpoint comes from the run's own
        derived = ("network.sym_input",) + (("symnet_model",) if cfg.symnet_checkpoint else ())
        state = load_resume_state(
            out, CHECKPOINT_KIND, cfg, train_config_from_dict, device, derived
        )
    model = build_model(cfg, device, load_symnet=state is None)
    optimizers = _optimizers(model, cfg.lr)
    schedule = Schedule(cfg)
    scaler = grad_scaler(cfg.amp, device)
    position = Position(world_size=ctx.world_size, batch_size=cfg.batch_size)
    best = math.inf
    if state is not None:
        with checkpoint_contents(out / "last.pt"):
            model.load_state_dict(state["model"])
            for name, opt in optimizers.items():
                opt.load_state_dict(state["optimizers"][name])
            schedule.load(state["schedule"])
            if "scaler" in state:
                scaler.load_state_dict(state["scaler"])
        position, best = resume_position(state, ctx, cfg.batch_size), state["best_distance"]
        set_rng_state(state["rng"])
        logger.info("resumed from %s at epoch %d step %d", out / "last.pt", position.epoch,
                    position.step)  # fmt: skip
    loss = wrap(PoseTrainingLoss(model, cfg, schedule), ctx, cfg.sync_bn, find_unused=True)
    val_loader = None
    if val_set is not None:
        val_loader = validation_loader(
            val_set, cfg.batch_size, cfg.workers, cfg.seed, cfg.max_val_samples, ctx
        )
    summary: dict = {}

    def payload(val: dict) -> dict:
        return {
            "config": cfg.to_dict(),
            "model": model.state_dict(),
            "optimizers": {k: v.state_dict() for k, v in optimizers.items()},
            "schedule": schedule.state(),
            "scaler": scaler.state_dict(),
            "position": position.to_dict(),
            "epoch": position.epoch - 1,  # the last finished epoch
            "best_distance": best,
            "val": val,
            "rng": rng_state(),
        }

    def end_epoch(epoch: int, means: dict) -> tuple[dict, bool, dict]:
        nonlocal best, summary
        stage = "refiner" if schedule.refining else "estimator"
        if val_loader is not None:
            summary = validate(model, val_loader, cfg, schedule.refining, ctx)
        distance = summary.get("distance", means.get("dis", math.inf))
        improved, best = distance < best, min(best, distance)
        schedule.update(cfg, distance, epoch + 1, optimizers.values())
        return {"epoch": epoch, "stage": stage, "train": means, "val": summary}, improved, summary

    def save(name: str, val: dict) -> None:
        save_checkpoint(out / name, CHECKPOINT_KIND, payload(val))

    def step(batch: dict) -> dict[str, float]:
        batch = batch_to(batch, device)
        return train_step(model, optimizers, batch, cfg, schedule, loss, ctx, scaler)

    run_epochs(cfg, train_set, model, ctx, position, step, end_epoch, save, progress)
    return summary
