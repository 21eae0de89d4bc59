"""The parts of a training loop that SymmetryNet's and DenseFusion-sym's trainers share: the
data loaders, one epoch of steps with a progress callback, and the JSON-lines log."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

import torch
from torch.utils.data import DataLoader, Dataset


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
