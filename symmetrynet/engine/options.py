"""The checks of the run options both trainers' configs share (seed, workers, validation size,
checkpoint interval, lr schedule, device, mixed precision)."""

from __future__ import annotations

from symmetrynet.engine.device import DEVICE_NAMES
from symmetrynet.engine.precision import AMP_MODES


def check_run_options(cfg) -> None:
    """The checks both trainers' configs share: seed, workers, validation size, checkpoint
    interval, lr schedule, device name and mixed precision."""
    for name in ("seed", "workers", "max_val_samples", "checkpoint_every", "lr_step_epochs"):
        if getattr(cfg, name, 0) < 0:
            raise ValueError(f"{name} must be >= 0, got {getattr(cfg, name)}")
    if hasattr(cfg, "lr_gamma") and not 0 < cfg.lr_gamma <= 1:
        raise ValueError(f"lr_gamma must be in (0, 1], got {cfg.lr_gamma}")
    if cfg.device not in DEVICE_NAMES:
        raise ValueError(f"device must be auto, cpu or cuda, got {cfg.device!r}")
    if cfg.amp not in AMP_MODES:
        raise ValueError(f"amp must be one of {AMP_MODES}, got {cfg.amp!r}")
