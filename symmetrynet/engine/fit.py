"""The training engine both trainers run: :func:`fit` takes a trainer's :class:`Task` (its
networks, loss, optimiser and end-of-epoch work) and runs the epochs: resume, one step per
batch with the non-finite-loss stop, checkpoints at the step interval and each epoch's end,
the JSON-lines log, the stop at a time limit (``max_seconds`` of the config).

Every rank of a torchrun run calls :func:`fit`; rank 0 writes the checkpoints and the log.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import torch
from torch import nn
from torch.utils.data import DataLoader

from symmetrynet.engine.checkpoint import checkpoint_contents, save_checkpoint
from symmetrynet.engine.distributed import (
    Context,
    all_finite,
    in_group,
    mean_over_ranks,
    sync_buffers,
    wrap,
)
from symmetrynet.engine.loaders import epoch_loader, validation_loader
from symmetrynet.engine.precision import check_amp, grad_scaler
from symmetrynet.engine.runlog import append_log, trim_log
from symmetrynet.engine.state import (
    Position,
    load_resume_state,
    resume_position,
    rng_state,
    set_rng_state,
)
from ycb_tools.batch import Batch
from ycb_tools.dataset import PoseDataset
from ycb_tools.files import remove_stale_temporaries

logger = logging.getLogger(__name__)


def non_finite_message(loss: torch.Tensor) -> str:
    """What a step says when some rank's loss (a scalar, shape ()) is not finite."""
    value = float(loss.detach())
    return f"loss is {value}" if not math.isfinite(value) else "loss is not finite on another rank"


def optimise(
    loss: torch.Tensor, optimizer: torch.optim.Optimizer, scaler: torch.amp.GradScaler | None
) -> None:
    """Backward from ``loss`` (a scalar, shape ()) and one optimiser step (through ``scaler``
    when given)."""
    optimizer.zero_grad(set_to_none=True)
    if scaler is None:
        loss.backward()
        optimizer.step()
        return
    scaler.scale(loss).backward()
    scaler.step(optimizer)
    scaler.update()


def run_epoch(
    loader: DataLoader,
    steps: int,
    step: Callable[[Batch], dict[str, float]],
    position: Position,
    ctx: Context,
    out: Path,
    progress: Callable[[int, int, dict], None] | None = None,
    checkpoint: Callable[[], None] | None = None,
    every: int = 0,
    stop: Callable[[], bool] | None = None,
) -> dict[str, float]:
    """Call ``step`` on every batch of ``loader`` (the rest of an epoch of ``steps`` batches,
    from ``position.step``); ``checkpoint`` after every ``every`` global steps within the
    epoch. Returns the mean of each loss part over the epoch and the ranks.

    ``stop`` (called on every rank after each step but the epoch's last, see
    :func:`time_limit`): when it says True the epoch ends there, ``checkpoint`` is called (a
    mid-epoch checkpoint that a resumed run goes on from) and ``position.step`` stays under
    ``steps``, which tells the caller that the epoch did not finish.

    A non-finite loss (``FloatingPointError`` from ``step``) stops with the epoch, the step
    and the last good checkpoint named; nothing is saved after it.
    """
    totals = dict(position.totals)
    local = dict.fromkeys(totals, 0.0)  # this rank's sums since the epoch (re)started
    stopped = False
    for batch in loader:
        try:
            losses = step(batch)
        except FloatingPointError as e:
            raise FloatingPointError(
                f"epoch {position.epoch} step {position.step} (global step "
                f"{position.global_step}): {e}; stopped, the last good checkpoint is "
                f"{out / 'last.pt'}"
            ) from None
        for k, v in losses.items():
            local[k] = local.get(k, 0.0) + v
        position.step += 1
        position.global_step += 1
        if progress:
            progress(position.step, steps, losses)
        if stop is not None and position.step < steps and stop():
            stopped = True
            break
        if checkpoint and every and position.global_step % every == 0 and position.step < steps:
            reduced = mean_over_ranks(local, ctx)
            position.totals = {k: totals.get(k, 0.0) + v for k, v in reduced.items()}
            checkpoint()
    reduced = mean_over_ranks(local, ctx)
    totals = {k: totals.get(k, 0.0) + v for k, v in reduced.items()}
    position.totals = totals
    if stopped and checkpoint:
        checkpoint()
    return {k: v / max(1, steps) for k, v in totals.items()}


def time_limit(seconds: float, ctx: Context) -> Callable[[], bool] | None:
    """None when ``seconds`` is 0 (no limit); else ``() -> bool``: whether ``seconds`` of wall
    time have passed since this call, by the mean clock of the ranks, so that every rank
    gets the same answer (call it on every rank at the same step)."""
    if not seconds:
        return None
    start = time.monotonic()

    def reached() -> bool:
        elapsed = mean_over_ranks({"elapsed": time.monotonic() - start}, ctx)["elapsed"]
        return elapsed >= seconds

    return reached


def run_epochs(
    cfg,
    train_set: PoseDataset,
    model: torch.nn.Module,
    ctx: Context,
    position: Position,
    step: Callable[[Batch], dict[str, float]],
    end_epoch: Callable[[int, dict[str, float]], tuple[dict, bool, dict]],
    save: Callable[[str, dict], None],
    progress: Callable[[int, int, dict], None] | None = None,
) -> None:
    """The epochs of a run from ``position`` to ``cfg.epochs`` (a trainer's config: out,
    epochs, batch_size, workers, seed, checkpoint_every, max_seconds), into ``cfg.out`` (its
    log trimmed to the epochs before ``position``, the temporary files of a killed run's
    writes removed).

    With ``cfg.max_seconds`` > 0 the run stops after the step at which that many seconds
    have passed since this call: mid-epoch, ``"last.pt"`` is written there (as at the
    ``checkpoint_every`` interval; no validation, no log line) and a resumed run goes on from
    it; at an epoch's end (validated, logged, checkpointed as always) no further epoch starts.

    Args:
        step: one optimisation step on a batch; returns its loss parts.
        end_epoch: ``(epoch, mean losses) -> (log record, improved, validation summary)``,
            after the epoch's steps (validation, schedules); called on every rank.
        save: ``(file name, validation summary)`` writes a checkpoint; called on rank 0 only,
            ``"last.pt"`` every ``cfg.checkpoint_every`` steps and at each epoch's end,
            ``"best.pt"`` when the epoch improved.
    """
    out = Path(cfg.out)
    if ctx.is_main:
        out.mkdir(parents=True, exist_ok=True)
        for name in ("last.pt", "best.pt", "log.jsonl"):  # a killed run's half-written files
            for tmp in remove_stale_temporaries(out / name):
                logger.info("removed %s, left by an interrupted write", tmp)
        trim_log(out, position.epoch)

    def save_last() -> None:
        if ctx.is_main:
            save("last.pt", {})

    stop = time_limit(cfg.max_seconds, ctx)
    while position.epoch < cfg.epochs:
        epoch = position.epoch
        loader, steps = epoch_loader(
            train_set, cfg.batch_size, cfg.workers, cfg.seed, epoch, ctx, skip=position.step
        )
        means = run_epoch(
            loader, steps, step, position, ctx, out, progress if ctx.is_main else None,
            save_last, cfg.checkpoint_every, stop,
        )  # fmt: skip
        if position.step < steps:  # stopped by the time limit
            logger.info("time limit of %g s reached at epoch %d step %d; last.pt saved there",
                        cfg.max_seconds, epoch, position.step)  # fmt: skip
            return
        sync_buffers(model, ctx)
        record, improved, val = end_epoch(epoch, means)
        position.epoch, position.step, position.totals = epoch + 1, 0, {}
        if ctx.is_main:
            append_log(out, record)
            logger.info("epoch %d: %s", epoch, record)
            if improved:
                save("best.pt", val)
            save("last.pt", val)
        if stop is not None and position.epoch < cfg.epochs and stop():
            logger.info("time limit of %g s reached after epoch %d", cfg.max_seconds, epoch)
            return


def train_step(
    loss: nn.Module,
    model: nn.Module,
    optimizer: torch.optim.Optimizer,
    batch: Batch,
    ctx: Context | None = None,
    scaler: torch.amp.GradScaler | None = None,
) -> dict[str, float]:
    """One optimisation step: ``model`` in training mode, ``loss(batch)`` (the loss parts,
    scalars, ``"total"`` among them), backward and ``optimizer``'s step. Returns the parts as
    floats.

    Raises:
        FloatingPointError: the total is not finite on some rank of ``ctx`` (every rank
            stops); nothing is stepped.
    """
    model.train()
    parts = loss(batch)
    total = parts["total"]
    if not all_finite(total, ctx or Context()):
        raise FloatingPointError(non_finite_message(total))
    optimise(total, optimizer, scaler)
    return {k: float(v.detach()) for k, v in parts.items()}


@dataclass
class EpochEnd:
    """What a task reports at the end of an epoch.

    Attributes:
        record: the epoch's line in ``log.jsonl``.
        improved: the epoch beat the best so far (``best.pt`` is written).
        summary: the validation summary (what :func:`fit` returns after the last epoch).
        saved: the part of it the checkpoints hold as ``"val"`` (None: all of it).
    """

    record: dict
    improved: bool
    summary: dict = field(default_factory=dict)
    saved: dict | None = None


class Task(Protocol):
    """A trainer's side of a run, what :func:`fit` needs and nothing else.

    Attributes:
        kind: the checkpoint kind (``load_checkpoint`` refuses other kinds).
        model: the networks; saved as ``"model"``, batch-norm buffers synchronised each epoch.
        loss: batch (on the run's device) -> loss parts (scalar tensors, ``"total"`` among
            them); wrapped in DistributedDataParallel under torchrun.
        find_unused: DDP may find parameters without gradient (stages that train a part).
    """

    @property
    def kind(self) -> str: ...
    @property
    def model(self) -> nn.Module: ...
    @property
    def loss(self) -> nn.Module: ...
    @property
    def find_unused(self) -> bool: ...

    def optimizer(self) -> torch.optim.Optimizer:
        """The optimiser of the next step."""
        ...

    def end_epoch(self, epoch: int, means: dict[str, float], val: DataLoader | None) -> EpochEnd:
        """After the epoch's steps, on every rank: validation on ``val`` (this rank's share;
        None without a validation set), schedules; ``means`` are the epoch's mean losses."""
        ...

    def state_dict(self) -> dict[str, Any]:
        """The trainer's own checkpoint entries (optimisers, schedules, best score)."""
        ...

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore them from a checkpoint's contents."""
        ...


def fit(
    cfg: Any,
    task: Task,
    ctx: Context,
    train_set: PoseDataset,
    val_set: PoseDataset | None,
    resumed: dict | None = None,
    progress: Callable[[int, int, dict], None] | None = None,
) -> dict:
    """Train ``task`` from the start or from ``resumed`` (the contents of ``cfg.out/last.pt``,
    see :func:`symmetrynet.engine.state.load_resume_state`) to ``cfg.epochs``; returns the
    last validation summary (or {}).

    Args:
        cfg: the trainer's config: out, epochs, batch_size, workers, seed, max_val_samples,
            checkpoint_every, max_seconds (the time limit of :func:`run_epochs`), amp, sync_bn
            and ``to_dict()``, saved in every checkpoint.
        ctx: this process's place in the run (:func:`symmetrynet.engine.distributed.in_group`).
        progress: called after every step with (step in epoch, steps per epoch, losses),
            on rank 0.

    Checkpoints hold ``config``, ``model``, the task's :meth:`Task.state_dict` entries,
    ``scaler``, ``position``, ``epoch`` (the last finished one), ``val`` and ``rng``.
    """
    out, device = Path(cfg.out), ctx.device
    scaler = grad_scaler(cfg.amp, device)
    position = Position(world_size=ctx.world_size, batch_size=cfg.batch_size)
    if resumed is not None:
        with checkpoint_contents(out / "last.pt"):
            task.model.load_state_dict(resumed["model"])
            task.load_state_dict(resumed)
            if resumed.get("scaler"):  # empty when saved without fp16 (resumed with --amp)
                scaler.load_state_dict(resumed["scaler"])
        position = resume_position(resumed, ctx, cfg.batch_size)
        set_rng_state(resumed["rng"])
        logger.info("resumed from %s at epoch %d step %d", out / "last.pt", position.epoch,
                    position.step)  # fmt: skip
    loss = wrap(task.loss, ctx, cfg.sync_bn, find_unused=task.find_unused)
    val_loader = None
    if val_set is not None:
        val_loader = validation_loader(
            val_set, cfg.batch_size, cfg.workers, cfg.seed, cfg.max_val_samples, ctx
        )
    summary: dict = {}

    def save(name: str, val: dict) -> None:
        payload = {
            "config": cfg.to_dict(),
            "model": task.model.state_dict(),
            **task.state_dict(),
            "scaler": scaler.state_dict(),
            "position": position.to_dict(),
            "epoch": position.epoch - 1,  # the last finished epoch
            "val": val,
            "rng": rng_state(),
        }
        save_checkpoint(out / name, task.kind, payload)

    def end_epoch(epoch: int, means: dict) -> tuple[dict, bool, dict]:
        nonlocal summary
        end = task.end_epoch(epoch, means, val_loader)
        summary = end.summary
        return end.record, end.improved, end.summary if end.saved is None else end.saved

    def step(batch: Batch) -> dict[str, float]:
        batch = batch.to(device)
        return train_step(loss, task.model, task.optimizer(), batch, ctx, scaler)

    run_epochs(cfg, train_set, task.model, ctx, position, step, end_epoch, save, progress)
    return summary


LIMITS: tuple[str, ...] = ("max_seconds",)
"""The config fields of a run's length besides ``epochs`` that every resumed run may change
(a run stopped by its time limit goes on with another, or none)."""


def run_training(
    cfg: Any,
    kind: str,
    from_dict: Callable[[dict], Any],
    datasets: Callable[[], tuple[PoseDataset, PoseDataset | None]],
    make_task: Callable[[Context, bool], Task],
    resume: bool = False,
    progress: Callable[[int, int, dict], None] | None = None,
    derived: tuple[str, ...] = (),
    changeable: tuple[str, ...] = (),
) -> dict:
    """A whole run, as one process or as one of the processes of ``torchrun``
    (DistributedDataParallel: each rank takes ``cfg.batch_size`` samples a step; rank 0 writes
    the checkpoints and the log); returns the last validation summary (or {}).

    Args:
        cfg: the trainer's config (see :func:`fit`), seeding torch (``cfg.seed``) before the
            task is built.
        kind, from_dict: the checkpoint kind and the config's rebuilder.
        datasets: () -> the training set and the validation set (or None).
        make_task: (process context, resumed) -> the task; ``resumed`` says that its
            weights will come from the checkpoint.
        resume: continue from ``cfg.out/last.pt`` (its config must match, except the epochs,
            the time limit, the precision, ``derived`` and ``changeable``; see
            :func:`symmetrynet.engine.state.load_resume_state`): at the epoch and step it was
            saved at, with the task's state and the RNG states.
        progress: called after every step with (step in epoch, steps per epoch, losses).
    """

    def run(ctx: Context) -> dict:
        check_amp(cfg.amp, ctx.device)
        torch.manual_seed(cfg.seed)
        train_set, val_set = datasets()
        state = None
        if resume:
            state = load_resume_state(
                Path(cfg.out), kind, cfg, from_dict, ctx.device, derived, (*changeable, *LIMITS)
            )
        task = make_task(ctx, state is not None)
        return fit(cfg, task, ctx, train_set, val_set, state, progress)

    return in_group(cfg.device, run)
