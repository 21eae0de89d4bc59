"""Training loop of SymmetryNet (``symnet train``): Adam, validation by symmetry best-F1 each
epoch, ``last.pt`` / ``best.pt`` checkpoints with the typed config, resume.

The loop lives apart from the model: :func:`train_step` is one optimisation step,
:func:`validate` the PR evaluation, :func:`train` the epochs.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from pathlib import Path

import numpy as np
import torch
from torch.utils.data import DataLoader

from symmetrynet.checkpoint import save_checkpoint
from symmetrynet.config import TrainConfig, train_config_from_dict
from symmetrynet.geometry import Reflection, Rotation, Symmetry
from symmetrynet.loop import (
    append_log,
    load_resume_state,
    make_datasets,
    make_loaders,
    run_epoch,
)
from symmetrynet.losses import symmetry_loss
from symmetrynet.metrics import MatchRecords, match, pr_curve
from symmetrynet.model import SymmetryNet
from symmetrynet.predictor import CHECKPOINT_KIND, aggregate, candidates
from symmetrynet.targets import build_targets
from ycb_tools.dataset import SampleConfig

logger = logging.getLogger(__name__)


def resolve_device(name: str) -> torch.device:
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if name == "cuda" and not torch.cuda.is_available():
        raise ValueError("device 'cuda' requested but CUDA is not available")
    return torch.device(name)


def batch_to(batch: dict, device: torch.device) -> dict:
    """The tensors of a collated batch moved to ``device``; other values as they are."""
    return {k: v.to(device) if isinstance(v, torch.Tensor) else v for k, v in batch.items()}


def train_step(
    model: SymmetryNet, optimizer: torch.optim.Optimizer, batch: dict, cfg: TrainConfig
) -> dict[str, float]:
    """One optimisation step on a batch; returns the loss parts as floats."""
    model.train()
    points = batch["points"]
    pred = model(batch["img"], points, batch["choose"])
    targets = build_targets(
        points,
        batch,
        cfg.model.max_order,
        cfg.loss.match_tolerance,
        matches=cfg.model.counterparts,
    )
    parts = symmetry_loss(points, pred, targets, cfg.loss, cfg.model.explicit_normals)
    total = parts["total"]
    if not torch.isfinite(total):
        raise FloatingPointError(f"loss is {float(total)}")
    optimizer.zero_grad(set_to_none=True)
    total.backward()
    optimizer.step()
    return {k: float(v.detach()) for k, v in parts.items() if v.ndim == 0}


def gt_symmetries(batch: dict, b: int) -> list[Symmetry]:
    """The valid GT symmetries of sample ``b`` of a batch, typed."""
    out: list[Symmetry] = []
    for k in torch.nonzero(batch["ref_valid"][b]).flatten().tolist():
        out.append(
            Reflection(batch["ref_point"][b, k].double(), batch["ref_normal"][b, k].double())
        )
    for k in torch.nonzero(batch["rot_valid"][b]).flatten().tolist():
        out.append(
            Rotation(
                batch["rot_point"][b, k].double(),
                batch["rot_axis"][b, k].double(),
                int(batch["rot_order"][b, k]),
            )
        )
    return out


def validate(model: SymmetryNet, loader: DataLoader, cfg: TrainConfig) -> dict:
    """Aggregated predictions against the GT of every validation object (no visibility
    verification: the samples carry no depth image). Returns per-type PR summaries and
    ``"score"``, the mean best-F1 over the types that have GT."""
    model.eval()
    device = next(model.parameters()).device
    records: dict[str, MatchRecords] = {}
    seen = 0
    with torch.no_grad():
        for batch in loader:
            batch = batch_to(batch, device)
            pred = model(batch["img"], batch["points"], batch["choose"], matches=False)
            for b, cand in enumerate(candidates(batch["points"], pred)):
                points = batch["points"][b].double().cpu().numpy()
                found = aggregate(points, cand, cfg.predict.aggregation)
                match(found, gt_symmetries(batch, b), points, records)
                seen += 1
                if cfg.max_val_samples and seen >= cfg.max_val_samples:
                    break
            if cfg.max_val_samples and seen >= cfg.max_val_samples:
                break
    summary = {kind: pr_curve(rec).to_dict() for kind, rec in records.items()}
    scored = [summary[k]["best_f1"] for k, rec in records.items() if rec.num_gt]
    summary["score"] = float(np.mean(scored)) if scored else 0.0
    summary["objects"] = seen
    return summary


def train(
    cfg: TrainConfig,
    resume: bool = False,
    progress: Callable[[int, int, dict], None] | None = None,
) -> dict:
    """Train SymmetryNet; returns the summary of the last validation (or {}).

    Args:
        resume: continue from ``cfg.out/last.pt`` (its config must match, except epochs).
        progress: called after every step with (step in epoch, steps per epoch, losses).
    """
    out = Path(cfg.out)
    device = resolve_device(cfg.device)
    torch.manual_seed(cfg.seed)
    sample = SampleConfig(num_points=cfg.predict.num_points, crop_size=cfg.predict.crop_size)
    train_set, val_set = make_datasets(cfg.data, cfg.train_list, cfg.val_list, sample)
    model = SymmetryNet(cfg.model).to(device)
    optimizer = torch.optim.Adam(model.parameters(), lr=cfg.lr)
    start_epoch, best = 0, -math.inf
    if resume:
        state = load_resume_state(out, CHECKPOINT_KIND, cfg, train_config_from_dict, device)
        model.load_state_dict(state["model"])
        optimizer.load_state_dict(state["optimizer"])
        start_epoch, best = state["epoch"] + 1, state["best_score"]
        torch.set_rng_state(state["rng"]["torch"])
        logger.info("resumed from %s at epoch %d", out / "last.pt", start_epoch)
    loader, val_loader = make_loaders(train_set, val_set, cfg.batch_size, cfg.workers, cfg.seed)
    summary: dict = {}
    out.mkdir(parents=True, exist_ok=True)
    for epoch in range(start_epoch, cfg.epochs):
        means = run_epoch(
            loader,
            lambda batch: train_step(model, optimizer, batch_to(batch, device), cfg),
            epoch,
            out,
            progress,
        )
        summary = validate(model, val_loader, cfg) if val_loader is not None else {}
        score = summary.get("score", -means.get("total", 0.0))
        record = {"epoch": epoch, "train": means, "val": _brief(summary)}
        append_log(out, record)
        logger.info("epoch %d: %s", epoch, record)
        payload = {
            "config": cfg.to_dict(),
            "model": model.state_dict(),
            "optimizer": optimizer.state_dict(),
            "epoch": epoch,
            "best_score": max(best, score),
            "val": _brief(summary),
            "rng": {"torch": torch.get_rng_state()},
        }
        if score > best:
            best = score
            save_checkpoint(out / "best.pt", CHECKPOINT_KIND, payload)
        save_checkpoint(out / "last.pt", CHECKPOINT_KIND, payload)
    return summary


def _brief(summary: dict) -> dict:
    """The numbers of a validation summary, without the curves."""
    brief = {}
    for k, v in summary.items():
        brief[k] = {m: x for m, x in v.items() if m != "curve"} if isinstance(v, dict) else v
    return brief
