"""The run options both trainers' configs share: their checks (seed, workers, validation
size, checkpoint interval, lr schedule, device, mixed precision, more dataset roots) and the
(root, train list, val list) sources of a run."""

from __future__ import annotations

from dataclasses import dataclass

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
    for k, extra in enumerate(getattr(cfg, "extra_data", ())):
        if not isinstance(extra, ExtraData):
            raise TypeError(f"extra_data[{k}] must be an ExtraData, got {type(extra).__name__}")
        if not extra.root or not extra.train_list:
            raise ValueError(f"extra_data[{k}] needs a root and a train list, got {extra}")


@dataclass
class ExtraData:
    """One more dataset root of a run, beside the config's own ``data``.

    Attributes:
        root: a YCB-Video-format root (its own classes, models and symmetry table: e.g.
            procedural shapes beside the 21 YCB-Video objects).
        train_list: list file of its training frames.
        val_list: list file of its validation frames ("" = none from this root).
    """

    root: str
    train_list: str
    val_list: str = ""


def extra_data_from_dicts(values) -> list[ExtraData]:
    """The ``extra_data`` of a saved config (a list of dicts, or ExtraData)."""
    out = []
    for k, v in enumerate(values or ()):
        if isinstance(v, ExtraData):
            out.append(v)
        elif isinstance(v, dict) and set(v) <= {"root", "train_list", "val_list"}:
            out.append(ExtraData(**v))
        else:
            raise ValueError(f"extra_data[{k}]: expected root, train_list, val_list; got {v!r}")
    return out


def data_sources(cfg) -> list[tuple[str, str, str]]:
    """The (root, train list, val list) triples of a run: ``cfg.data`` first, then its
    ``extra_data`` in order (a val list "" = no validation frames from that root)."""
    extra = [(e.root, e.train_list, e.val_list) for e in getattr(cfg, "extra_data", ())]
    return [(cfg.data, cfg.train_list, cfg.val_list), *extra]
