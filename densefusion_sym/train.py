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
from torch.utils.data import DataLoader

from densefusion_sym.config import TrainConfig, train_config_from_dict
from densefusion_sym.loss import pose_distance, pose_loss
from densefusion_sym.model import DenseFusionSym
from densefusion_sym.pose import Pose
from densefusion_sym.symfeatures import summary_size
from symmetrynet.checkpoint import load_checkpoint, save_checkpoint
from symmetrynet.loop import (
    append_log,
    load_resume_state,
    make_datasets,
    make_loaders,
    run_epoch,
)
from symmetrynet.losses import symmetry_loss
from symmetrynet.model import ModelConfig, SymmetryNet
from symmetrynet.predictor import CHECKPOINT_KIND as SYMNET_KIND
from symmetrynet.targets import build_targets
from symmetrynet.train import batch_to, resolve_device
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
            cfg.symnet_model = ModelConfig(**state["config"]["model"])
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


def train_step(
    model: DenseFusionSym,
    optimizers: dict[str, torch.optim.Optimizer],
    batch: dict,
    cfg: TrainConfig,
    schedule: Schedule,
) -> dict[str, float]:
    """One optimisation step: the estimator's (and SymmetryNet's, mode "joint") or, in the
    refine stage, the refiner's. Returns the loss parts and the mean distance as floats."""
    model.train()
    points, cls = batch["points"], batch["class_id"] - 1
    symmetric = symmetric_mask(batch["class_id"], cfg.symmetric_list)
    out: dict[str, float] = {}
    if not schedule.refining:
        fwd = model(batch["img"], points, batch["choose"], cls, matches=True)
        pl = pose_loss(
            fwd.dense.rotation(), fwd.dense.translation, fwd.dense.confidence,
            batch["model_points"], batch["target"], symmetric, schedule.w,
        )  # fmt: skip
        total = pl.loss
        out["pose"] = float(pl.loss.detach())
        if model.sym == "joint" and cfg.schedule.sym_weight > 0:
            m = cfg.symnet_model
            loss_cfg = cfg.symnet_loss
            targets = build_targets(
                points, batch, m.max_order, loss_cfg.match_tolerance, matches=m.counterparts
            )
            parts = symmetry_loss(points, fwd.symmetry, targets, loss_cfg, m.explicit_normals)
            total = total + cfg.schedule.sym_weight * parts["total"]
            out["sym"] = float(parts["total"].detach())
        out["dis"] = float(pl.distance.mean())
        optimizer = optimizers["estimator"]
    else:
        with torch.no_grad():
            fwd = model(batch["img"], points, batch["choose"], cls)
        pose, total = fwd.pose, points.new_zeros(())
        for _ in range(cfg.refine_iterations):
            pose = model.refine_step(points, fwd, cls, pose)
            d = pose_distance(pose, batch["model_points"], batch["target"], symmetric)
            total = total + d.mean()
        out["refine"] = float(total.detach()) / max(1, cfg.refine_iterations)
        out["dis"] = float(d.detach().mean())
        optimizer = optimizers["refiner"]
    if not torch.isfinite(total):
        raise FloatingPointError(f"loss is {float(total)}")
    optimizer.zero_grad(set_to_none=True)
    total.backward()
    optimizer.step()
    out["total"] = float(total.detach())
    return out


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


def validate(model: DenseFusionSym, loader: DataLoader, cfg: TrainConfig, refine: bool) -> dict:
    """Mean ADD / ADD-S distance (the loss's, per the symmetric list) of the final estimate
    over the validation objects, overall and per class id."""
    device = next(model.parameters()).device
    dists: list[float] = []
    per_class: dict[int, list[float]] = {}
    for batch in loader:
        batch = batch_to(batch, device)
        R, t, _ = estimate_batch(model, batch, cfg.refine_iterations if refine else 0)
        symmetric = symmetric_mask(batch["class_id"], cfg.symmetric_list)
        d = pose_distance(Pose(R, t), batch["model_points"], batch["target"], symmetric)
        for cid, v in zip(batch["class_id"].tolist(), d.tolist(), strict=True):
            dists.append(v)
            per_class.setdefault(cid, []).append(v)
        if cfg.max_val_samples and len(dists) >= cfg.max_val_samples:
            break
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

    Args:
        resume: continue from ``cfg.out/last.pt`` (its config must match, except epochs).
        progress: called after every step with (step in epoch, steps per epoch, losses).
    """
    out = Path(cfg.out)
    device = resolve_device(cfg.device)
    torch.manual_seed(cfg.seed)
    sample = SampleConfig(
        num_points=cfg.num_points, num_model_points=cfg.num_model_points, crop_size=cfg.crop_size
    )
    train_set, val_set = make_datasets(cfg.data, cfg.train_list, cfg.val_list, sample)
    state = None
    if resume:
        state = load_resume_state(out, CHECKPOINT_KIND, cfg, train_config_from_dict, device)
    model = build_model(cfg, device, load_symnet=state is None)
    optimizers = _optimizers(model, cfg.lr)
    schedule = Schedule(cfg)
    start_epoch, best = 0, math.inf
    if state is not None:
        model.load_state_dict(state["model"])
        for name, opt in optimizers.items():
            opt.load_state_dict(state["optimizers"][name])
        schedule.load(state["schedule"])
        start_epoch, best = state["epoch"] + 1, state["best_distance"]
        torch.set_rng_state(state["rng"]["torch"])
        logger.info("resumed from %s at epoch %d", out / "last.pt", start_epoch)
    loader, val_loader = make_loaders(
        train_set, val_set, cfg.batch_size, cfg.workers, cfg.seed + start_epoch
    )
    summary: dict = {}
    out.mkdir(parents=True, exist_ok=True)
    for epoch in range(start_epoch, cfg.epochs):
        means = run_epoch(
            loader,
            lambda batch: train_step(model, optimizers, batch_to(batch, device), cfg, schedule),
            epoch,
            out,
            progress,
        )
        stage = "refiner" if schedule.refining else "estimator"
        if val_loader is not None:
            summary = validate(model, val_loader, cfg, refine=schedule.refining)
        distance = summary.get("distance", means.get("dis", math.inf))
        record = {"epoch": epoch, "stage": stage, "train": means, "val": summary}
        append_log(out, record)
        logger.info("epoch %d (%s): %s", epoch, stage, record)
        improved = distance < best
        best = min(best, distance)
        schedule.update(cfg, distance, epoch + 1, optimizers.values())
        payload = {
            "config": cfg.to_dict(),
            "model": model.state_dict(),
            "optimizers": {k: v.state_dict() for k, v in optimizers.items()},
            "schedule": schedule.state(),
            "epoch": epoch,
            "best_distance": best,
            "val": summary,
            "rng": {"torch": torch.get_rng_state()},
        }
        if improved:
            save_checkpoint(out / "best.pt", CHECKPOINT_KIND, payload)
        save_checkpoint(out / "last.pt", CHECKPOINT_KIND, payload)
    return summary
