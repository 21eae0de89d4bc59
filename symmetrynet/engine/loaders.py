"""The per-epoch loaders of a run: a DistributedSampler reshuffled every epoch, each item's
randomness keyed to (seed, epoch, index), so that a run is the same in any number of processes
and after a resume; and every rank's share of the validation set."""

from __future__ import annotations

import torch
from torch.utils.data import DataLoader, DistributedSampler

from symmetrynet.engine.distributed import Context
from ycb_tools.batch import collate
from ycb_tools.dataset import PoseDataset


def epoch_loader(
    dataset: PoseDataset,
    batch_size: int,
    workers: int,
    seed: int,
    epoch: int,
    ctx: Context,
    skip: int = 0,
) -> tuple[DataLoader, int]:
    """The training batches (:class:`ycb_tools.batch.Batch`) of ``epoch`` for this rank,
    after the first ``skip``; and the number of batches of the whole epoch.

    The order is a DistributedSampler's (shuffled with ``seed`` + epoch, padded to a multiple
    of the world size); the last partial batch is dropped when there is more than one batch.
    """
    dataset.set_epoch(epoch, seed)
    sampler: DistributedSampler[int] = DistributedSampler(
        dataset, num_replicas=ctx.world_size, rank=ctx.rank, shuffle=True, seed=seed
    )
    sampler.set_epoch(epoch)
    indices = list(sampler)
    drop_last = len(indices) > batch_size
    steps = len(indices) // batch_size if drop_last else 1
    generator = torch.Generator().manual_seed(seed * 1_000_003 + epoch)
    loader = DataLoader(
        dataset, batch_size=batch_size, sampler=indices[skip * batch_size :],
        num_workers=workers, generator=generator, drop_last=drop_last, collate_fn=collate,
    )  # fmt: skip
    return loader, steps


def validation_loader(
    dataset: PoseDataset, batch_size: int, workers: int, seed: int, limit: int, ctx: Context
) -> DataLoader:
    """This rank's share (every world-size-th item) of the first ``limit`` validation items
    (0 = all), in order, sampled the same way every epoch."""
    dataset.set_epoch(0, seed)
    n = min(len(dataset), limit) if limit else len(dataset)
    indices = list(range(ctx.rank, n, ctx.world_size))
    return DataLoader(
        dataset, batch_size=batch_size, sampler=indices, num_workers=workers, collate_fn=collate
    )
