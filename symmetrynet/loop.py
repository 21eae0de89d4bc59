"""The parts of a training loop that SymmetryNet's and DenseFusion-sym's trainers share: the
datasets and loaders, the resume checkpoint, one epoch of steps with a progress callback, and
the JSON-lines log."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

import torch
from torch.utils.data import DataLoader, Dataset

from symmetrynet.checkpoint import load_checkpoint
from ycb_tools.dataset import PoseDataset, SampleConfig


def make_datasets(
    data: str, train_list: str, val_list: str, sample: SampleConfig
) -> tuple[PoseDataset, PoseDataset | None]:
    """The augmented training set and (when ``val_list`` is given) the plain validation set."""
    train = PoseDataset([(data, train_list)], sample, augment=True)
    val = None
    if val_list:
        val = PoseDataset([(data, val_list)], sample.without_augmentation(), augment=False)
    return train, val


def load_resume_state(out: Path, kind: str, cfg, from_dict: Callable, device) -> dict:
    """``out/last.pt`` of ``kind``, checked to have been trained with ``cfg`` (a config
    dataclass with ``epochs`` and ``to_dict``; ``from_dict`` rebuilds the saved one); only the
    number of epochs may differ."""
    state = load_checkpoint(out / "last.pt", kind, map_location=device)
    saved = from_dict(state["config"])
    saved.epochs = cfg.epochs
    if saved.to_dict() != cfg.to_dict():
        raise ValueError(f"{out / 'last.pt'}: was trained with another configuration")
    return state


def make_loaders(
    train_set: Dataset, val_set: Dataset | None, batch_size: int, workers: int, seed: int
) -> tuple[DataLoader, DataLoader | None]:
    """A shuffled training loader (seeded; the last partial batch dropped when there is more
    than one batch) and an ordered validation loader."""
    generator = torch.Generator().manual_seed(seed)
    train = DataLoader(
        train_set, batch_size=batch_size, shuffle=True, num_workers=workers,
        generator=generator, drop_last=len(train_set) > batch_size,
    )  # fmt: skip
    val = None
    if val_set is not None:
        val = DataLoader(val_set, batch_size=batch_size, num_workers=workers)
    return train, val


def run_epoch(
    loader: DataLoader,
    step: Callable[[dict], dict[str, float]],
    epoch: int,
    out: Path,
    progress: Callable[[int, int, dict], None] | None = None,
) -> dict[str, float]:
    """Call ``step`` on every batch; return the mean of each loss part. A non-finite loss
    (``FloatingPointError`` from ``step``) stops with the epoch, step and last checkpoint
    named."""
    totals: dict[str, float] = {}
    for i, batch in enumerate(loader):
        try:
            losses = step(batch)
        except FloatingPointError as e:
            raise FloatingPointError(
                f"epoch {epoch} step {i}: {e}; the last good checkpoint is {out / 'last.pt'}"
            ) from None
        for k, v in losses.items():
            totals[k] = totals.get(k, 0.0) + v
        if progress:
            progress(i + 1, len(loader), losses)
    return {k: v / max(1, len(loader)) for k, v in totals.items()}


def append_log(out: Path, record: dict) -> None:
    """One JSON line per epoch in ``out/log.jsonl``."""
    with (out / "log.jsonl").open("a") as f:
        f.write(json.dumps(record) + "\n")
