"""The parts of a training loop that SymmetryNet's and DenseFusion-sym's trainers share: the
datasets and per-epoch loaders (a DistributedSampler reshuffled every epoch, each item's
randomness keyed to (seed, epoch, index) so that a run is the same in any number of processes
and after a resume), the position in the run and the RNG states that checkpoints hold,
mixed precision, one epoch of steps with the non-finite-loss stop, and the JSON-lines log.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import logging
import math
import random
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
from torch.utils.data import DataLoader, DistributedSampler

from symmetrynet.checkpoint import checkpoint_contents, load_checkpoint
from symmetrynet.distributed import Context, mean_over_ranks, sync_buffers
from ycb_tools.dataset import PoseDataset, SampleConfig
from ycb_tools.writer import remove_stale_temporaries, write_bytes_atomic

logger = logging.getLogger(__name__)

AMP_MODES = ("none", "bf16", "fp16")


def make_datasets(
    data: str, train_list: str, val_list: str, sample: SampleConfig
) -> tuple[PoseDataset, PoseDataset | None]:
    """The augmented training set and (when ``val_list`` is given) the plain validation set."""
    train = PoseDataset([(data, train_list)], sample, augment=True)
    val = None
    if val_list:
        val = PoseDataset([(data, val_list)], sample.without_augmentation(), augment=False)
    return train, val


def load_resume_state(
    out: Path, kind: str, cfg, from_dict: Callable, device, derived: tuple[str, ...] = ()
) -> dict:
    """``out/last.pt`` of ``kind``, checked to have been trained with ``cfg`` (a config
    dataclass with ``epochs``, ``out`` and ``to_dict``; ``from_dict`` rebuilds the saved one);
    only the number of epochs and the run folder (moved runs resume) may differ.

    ``derived``: dotted names of fields the trainer fills in itself (e.g.
    ``"network.sym_input"``); they are not compared, and ``cfg`` takes the saved values.
    """
    state = load_checkpoint(out / "last.pt", kind, map_location=device)
    with checkpoint_contents(out / "last.pt"):
        saved = from_dict(state["config"])
    saved.epochs, saved.out = cfg.epochs, cfg.out
    for name in derived:
        *parents, leaf = name.split(".")
        src, dst = saved, cfg
        for part in parents:
            src, dst = getattr(src, part), getattr(dst, part)
        setattr(dst, leaf, getattr(src, leaf))
    if saved.to_dict() != cfg.to_dict():
        raise ValueError(f"{out / 'last.pt'}: was trained with another configuration")
    return state


@dataclass
class Position:
    """Where a run is, as its checkpoints record it.

    Attributes:
        epoch: the current epoch (0-based).
        step: batches of that epoch done.
        global_step: batches done in the whole run.
        totals: sums of the loss parts over the epoch's batches done, averaged over ranks.
        world_size, batch_size: of the run that saved it (a mid-epoch resume needs the same).
    """

    epoch: int = 0
    step: int = 0
    global_step: int = 0
    totals: dict[str, float] = field(default_factory=dict)
    world_size: int = 1
    batch_size: int = 1

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> Position:
        return cls(**{f.name: d[f.name] for f in dataclasses.fields(cls) if f.name in d})


def resume_position(state: dict, ctx: Context, batch_size: int) -> Position:
    """Where to go on from a checkpoint: its position (checkpoints of older versions hold
    only the finished epoch). A checkpoint saved mid-epoch resumes only with the same number
    of processes and batch size (the epoch's order depends on them)."""
    if "position" not in state:
        return Position(state["epoch"] + 1, world_size=ctx.world_size, batch_size=batch_size)
    position = Position.from_dict(state["position"])
    if position.step and (position.world_size, position.batch_size) != (
        ctx.world_size,
        batch_size,
    ):
        raise ValueError(
            f"the checkpoint was saved mid-epoch by {position.world_size} process(es) at batch "
            f"size {position.batch_size}; resume with the same (this run: {ctx.world_size} at "
            f"{batch_size})"
        )
    position.world_size, position.batch_size = ctx.world_size, batch_size
    return position


def non_finite_message(loss: torch.Tensor) -> str:
    """What a step says when some rank's loss is not finite."""
    value = float(loss.detach())
    return f"loss is {value}" if not math.isfinite(value) else "loss is not finite on another rank"


def epoch_loader(
    dataset: PoseDataset,
    batch_size: int,
    workers: int,
    seed: int,
    epoch: int,
    ctx: Context,
    skip: int = 0,
) -> tuple[DataLoader, int]:
    """The training batches of ``epoch`` for this rank, after the first ``skip``; and the
    number of batches of the whole epoch.

    The order is a DistributedSampler's (shuffled with ``seed`` + epoch, padded to a multiple
    of the world size); the last partial batch is dropped when there is more than one batch.
    """
    dataset.set_epoch(epoch, seed)
    sampler = DistributedSampler(
        dataset, num_replicas=ctx.world_size, rank=ctx.rank, shuffle=True, seed=seed
    )
    sampler.set_epoch(epoch)
    indices = list(sampler)
    drop_last = len(indices) > batch_size
    steps = len(indices) // batch_size if drop_last else 1
    generator = torch.Generator().manual_seed(seed * 1_000_003 + epoch)
    loader = DataLoader(
        dataset, batch_size=batch_size, sampler=indices[skip * batch_size :],
        num_workers=workers, generator=generator, drop_last=drop_last,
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
    return DataLoader(dataset, batch_size=batch_size, sampler=indices, num_workers=workers)


def rng_state() -> dict:
    """The torch (CPU and CUDA), numpy and Python generators' states, in types that load
    with ``weights_only=True``."""
    # the legacy global generator: what any np.random.* call in user code draws from
    name, keys, pos, has_gauss, cached = np.random.get_state()  # noqa: NPY002
    version, internal, gauss = random.getstate()
    return {
        "torch": torch.get_rng_state(),
        "cuda": torch.cuda.get_rng_state_all() if torch.cuda.is_available() else [],
        "numpy": {
            "name": name,
            "keys": torch.from_numpy(keys.astype(np.int64)),
            "pos": int(pos),
            "has_gauss": int(has_gauss),
            "cached": float(cached),
        },
        "python": {"version": version, "internal": list(internal), "gauss": gauss},
    }


def set_rng_state(state: dict) -> None:
    """Restore what :func:`rng_state` returned (older checkpoints hold only ``"torch"``)."""
    torch.set_rng_state(state["torch"])
    if state.get("cuda") and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(state["cuda"])
    if "numpy" in state:
        n = state["numpy"]
        keys = n["keys"].numpy().astype(np.uint32)
        np.random.set_state((n["name"], keys, n["pos"], n["has_gauss"], n["cached"]))  # noqa: NPY002
    if "python" in state:
        p = state["python"]
        random.setstate((p["version"], tuple(p["internal"]), p["gauss"]))


def check_amp(amp: str, device: torch.device) -> None:
    """``amp`` is one of :data:`AMP_MODES` and runs on ``device`` (fp16 needs CUDA)."""
    if amp not in AMP_MODES:
        raise ValueError(f"amp must be one of {AMP_MODES}, got {amp!r}")
    if amp == "fp16" and device.type != "cuda":
        raise ValueError("amp 'fp16' needs CUDA (use 'bf16' on CPU)")


def autocast(amp: str, device: torch.device):
    """The ``torch.autocast`` context of a mixed-precision mode ("none": no change)."""
    if amp == "none":
        return contextlib.nullcontext()
    dtype = torch.bfloat16 if amp == "bf16" else torch.float16
    return torch.autocast(device.type, dtype=dtype)


def grad_scaler(amp: str, device: torch.device) -> torch.amp.GradScaler:
    """Loss scaling for fp16 (a pass-through for the other modes)."""
    return torch.amp.GradScaler(device.type, enabled=amp == "fp16")


def float32(value):
    """``value`` with every floating tensor in float32, through dataclasses, dicts, lists and
    tuples (what leaves an autocast region before the losses)."""
    if isinstance(value, torch.Tensor):
        return value.float() if value.is_floating_point() else value
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        changes = {f.name: float32(getattr(value, f.name)) for f in dataclasses.fields(value)}
        return dataclasses.replace(value, **changes)
    if isinstance(value, dict):
        return {k: float32(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return type(value)(float32(v) for v in value)
    return value


def optimise(
    loss: torch.Tensor, optimizer: torch.optim.Optimizer, scaler: torch.amp.GradScaler | None
) -> None:
    """Backward and one optimiser step (through ``scaler`` when given)."""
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
    step: Callable[[dict], dict[str, float]],
    position: Position,
    ctx: Context,
    out: Path,
    progress: Callable[[int, int, dict], None] | None = None,
    checkpoint: Callable[[], None] | None = None,
    every: int = 0,
) -> dict[str, float]:
    """Call ``step`` on every batch of ``loader`` (the rest of an epoch of ``steps`` batches,
    from ``position.step``); ``checkpoint`` after every ``every`` global steps within the
    epoch. Returns the mean of each loss part over the epoch and the ranks.

    A non-finite loss (``FloatingPointError`` from ``step``) stops with the epoch, the step
    and the last good checkpoint named; nothing is saved after it.
    """
    totals = dict(position.totals)
    local = dict.fromkeys(totals, 0.0)  # this rank's sums since the epoch (re)started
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
        if checkpoint and every and position.global_step % every == 0 and position.step < steps:
            reduced = mean_over_ranks(local, ctx)
            position.totals = {k: totals.get(k, 0.0) + v for k, v in reduced.items()}
            checkpoint()
    reduced = mean_over_ranks(local, ctx)
    totals = {k: totals.get(k, 0.0) + v for k, v in reduced.items()}
    position.totals = totals
    return {k: v / max(1, steps) for k, v in totals.items()}


def run_epochs(
    cfg,
    train_set: PoseDataset,
    model: torch.nn.Module,
    ctx: Context,
    position: Position,
    step: Callable[[dict], dict[str, float]],
    end_epoch: Callable[[int, dict[str, float]], tuple[dict, bool, dict]],
    save: Callable[[str, dict], None],
    progress: Callable[[int, int, dict], None] | None = None,
) -> None:
    """The epochs of a run from ``position`` to ``cfg.epochs`` (a trainer's config: out,
    epochs, batch_size, workers, seed, checkpoint_every), into ``cfg.out`` (its log trimmed
    to the epochs before ``position``, the temporary files of a killed run's writes removed).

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

    while position.epoch < cfg.epochs:
        epoch = position.epoch
        loader, steps = epoch_loader(
            train_set, cfg.batch_size, cfg.workers, cfg.seed, epoch, ctx, skip=position.step
        )
        means = run_epoch(
            loader, steps, step, position, ctx, out, progress if ctx.is_main else None,
            save_last, cfg.checkpoint_every,
        )  # fmt: skip
        sync_buffers(model, ctx)
        record, improved, val = end_epoch(epoch, means)
        position.epoch, position.step, position.totals = epoch + 1, 0, {}
        if ctx.is_main:
            append_log(out, record)
            logger.info("epoch %d: %s", epoch, record)
            if improved:
                save("best.pt", val)
            save("last.pt", val)


def trim_log(out: Path, epochs: int) -> None:
    """Keep the records of the first ``epochs`` epochs of ``out/log.jsonl`` (a resumed run
    rewrites what a killed one logged after its checkpoint)."""
    path = out / "log.jsonl"
    if not path.exists():
        return
    lines = [ln for ln in path.read_text().splitlines() if ln.strip()]
    kept = [ln for ln in lines if json.loads(ln).get("epoch", math.inf) < epochs]
    if len(kept) != len(lines):
        write_bytes_atomic(path, "".join(ln + "\n" for ln in kept).encode())


def append_log(out: Path, record: dict) -> None:
    """One JSON line per epoch in ``out/log.jsonl``."""
    with (out / "log.jsonl").open("a") as f:
        f.write(json.dumps(record) + "\n")
