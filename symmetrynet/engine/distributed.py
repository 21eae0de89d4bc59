"""Data-parallel training on ``torch.distributed``: the process group that ``torchrun`` sets
up through its environment (``RANK``, ``WORLD_SIZE``, ``LOCAL_RANK``, ``MASTER_ADDR``...),
DistributedDataParallel wrapping, and the collectives the trainers need (means of losses,
gathered validation records, a common verdict on a non-finite loss).

Without those variables (a plain ``python`` or console-script run) everything here is the
single-process identity: rank 0 of 1, no process group, no wrapping.

Backends: gloo on CPU, NCCL on CUDA (one GPU per process, ``cuda:LOCAL_RANK``).
"""

from __future__ import annotations

import logging
import os
from collections.abc import Callable
from dataclasses import dataclass
from typing import TypeVar

import torch
import torch.distributed as dist
from torch import nn

from symmetrynet.engine.device import resolve_device

logger = logging.getLogger(__name__)
T = TypeVar("T")


@dataclass(frozen=True)
class Context:
    """Where this process stands in the run.

    Attributes:
        rank, world_size: global rank and number of processes.
        local_rank: rank on this node (the GPU index on CUDA).
        device: the device this process computes on.
        owns_group: this process initialised the process group (and destroys it).
    """

    rank: int = 0
    world_size: int = 1
    local_rank: int = 0
    device: torch.device = torch.device("cpu")
    owns_group: bool = False

    @property
    def distributed(self) -> bool:
        return self.world_size > 1

    @property
    def is_main(self) -> bool:
        """Rank 0: the one that writes checkpoints and logs."""
        return self.rank == 0


def _env_int(name: str, default: int) -> int:
    value = os.environ.get(name, "")
    if not value:
        return default
    try:
        return int(value)
    except ValueError:
        raise ValueError(f"environment variable {name}={value!r} is not an integer") from None


def setup(device_name: str) -> Context:
    """Join the process group described by torchrun's environment, if any.

    Args:
        device_name: "auto" (CUDA when available), "cpu" or "cuda".
    """
    use_cuda = resolve_device(device_name).type == "cuda"
    world_size = _env_int("WORLD_SIZE", 1)
    rank, local_rank = _env_int("RANK", 0), _env_int("LOCAL_RANK", 0)
    if world_size < 1 or not 0 <= rank < world_size:
        raise ValueError(f"RANK={rank} does not fit WORLD_SIZE={world_size}")
    device = torch.device("cpu")
    if use_cuda:
        if local_rank >= torch.cuda.device_count():
            raise ValueError(
                f"LOCAL_RANK={local_rank} but only {torch.cuda.device_count()} GPUs are visible"
            )
        device = torch.device("cuda", local_rank)
        torch.cuda.set_device(device)
    owns = False
    if world_size > 1 and not dist.is_initialized():
        backend = "nccl" if use_cuda else "gloo"
        dist.init_process_group(backend, rank=rank, world_size=world_size)
        owns = True
        logger.info("rank %d of %d on %s (%s)", rank, world_size, device, backend)
    elif dist.is_initialized():
        rank, world_size = dist.get_rank(), dist.get_world_size()
    return Context(rank, world_size, local_rank, device, owns)


def teardown(ctx: Context, finished: bool = True) -> None:
    """Leave the process group this process created; after a barrier when the run
    ``finished`` (a rank that destroys the group while another still talks to it can abort
    with "terminate called without an active exception"); at once after an error, when the
    other ranks may never reach the barrier."""
    if ctx.owns_group and dist.is_initialized():
        if finished:
            dist.barrier()
        dist.destroy_process_group()


def in_group(device: str, body: Callable[[Context], T]) -> T:
    """``body(ctx)`` inside this process's group (:func:`setup`), left by :func:`teardown`
    (after a barrier when ``body`` returns, at once when it raises)."""
    ctx = setup(device)
    try:
        result = body(ctx)
    except BaseException:
        teardown(ctx, finished=False)
        raise
    teardown(ctx)
    return result


def wrap(
    module: nn.Module, ctx: Context, sync_bn: bool = False, find_unused: bool = False
) -> nn.Module:
    """``module`` as DistributedDataParallel when the run has several processes (its batch
    norms synchronised across them with ``sync_bn``), else ``module`` itself.

    ``sync_bn`` needs CUDA: torch's SyncBatchNorm does not run on CPU.
    """
    if not ctx.distributed:
        return module
    if sync_bn:
        if ctx.device.type != "cuda":
            raise ValueError("sync_bn needs CUDA (torch's SyncBatchNorm does not run on CPU)")
        module = nn.SyncBatchNorm.convert_sync_batchnorm(module)
    ids = [ctx.device.index] if ctx.device.type == "cuda" else None
    return nn.parallel.DistributedDataParallel(
        module, device_ids=ids, find_unused_parameters=find_unused
    )


def sync_buffers(module: nn.Module, ctx: Context) -> None:
    """Give every rank rank 0's buffers (batch-norm running statistics). DDP broadcasts them
    at the start of each forward; this makes them equal for validation and at the end."""
    if ctx.distributed:
        for buffer in module.buffers():
            dist.broadcast(buffer, src=0)


def mean_over_ranks(values: dict[str, float], ctx: Context) -> dict[str, float]:
    """The mean of each value over the ranks (every rank must pass the same keys)."""
    if not ctx.distributed or not values:
        return dict(values)
    keys = sorted(values)
    t = torch.tensor([values[k] for k in keys], dtype=torch.float64, device=ctx.device)
    dist.all_reduce(t, op=dist.ReduceOp.SUM)
    return {k: float(v) / ctx.world_size for k, v in zip(keys, t.tolist(), strict=True)}


def all_finite(value: torch.Tensor, ctx: Context) -> bool:
    """Whether every element of ``value`` (any shape, e.g. a loss of shape ()) is finite on
    every rank (so that all stop together)."""
    ok = torch.isfinite(value.detach()).all().to(device=ctx.device, dtype=torch.float32)
    if ctx.distributed:
        dist.all_reduce(ok, op=dist.ReduceOp.MIN)
    return bool(ok.item())


def gather(obj, ctx: Context) -> list:
    """``[obj of rank 0, obj of rank 1, ...]`` on every rank (picklable objects)."""
    if not ctx.distributed:
        return [obj]
    out: list = [None] * ctx.world_size
    dist.all_gather_object(out, obj)
    return out


def barrier(ctx: Context) -> None:
    if ctx.distributed:
        dist.barrier()
