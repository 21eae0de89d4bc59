"""What a checkpoint holds of a run besides the weights: the position in the run, the random
generators' states, and the checks that a resumed run is the run that was saved."""

from __future__ import annotations

import dataclasses
import random
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import cast

import numpy as np
import torch

from symmetrynet.engine.checkpoint import checkpoint_contents, load_checkpoint
from symmetrynet.engine.distributed import Context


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


RESUMABLE: tuple[str, ...] = ("epochs", "out", "amp")
"""The config fields every resumed run may change: its length, its folder (moved runs
resume) and its precision (the weights and the optimiser states are float32 in every mode)."""


def load_resume_state(
    out: Path,
    kind: str,
    cfg,
    from_dict: Callable,
    device,
    derived: tuple[str, ...] = (),
    changeable: tuple[str, ...] = (),
) -> dict:
    """``out/last.pt`` of ``kind``, checked to have been trained with ``cfg`` (a config
    dataclass with ``epochs``, ``out`` and ``to_dict``; ``from_dict`` rebuilds the saved one);
    only :data:`RESUMABLE` and ``changeable`` (dotted names, the trainer's own, e.g.
    ``"schedule.refine_start_epoch"``) may differ.

    ``derived``: dotted names of fields the trainer fills in itself (e.g.
    ``"network.sym_input"``); they are not compared, and ``cfg`` takes the saved values.
    """
    state = load_checkpoint(out / "last.pt", kind, map_location=device)
    with checkpoint_contents(out / "last.pt"):
        saved = from_dict(state["config"])
    for name in (*RESUMABLE, *changeable):
        _copy_field(cfg, saved, name)
    for name in derived:
        _copy_field(saved, cfg, name)
    if saved.to_dict() != cfg.to_dict():
        raise ValueError(f"{out / 'last.pt'}: was trained with another configuration")
    return state


def _copy_field(src, dst, name: str) -> None:
    """Set the dotted field ``name`` of the config ``dst`` to that of ``src``."""
    *parents, leaf = name.split(".")
    for part in parents:
        src, dst = getattr(src, part), getattr(dst, part)
    setattr(dst, leaf, getattr(src, leaf))


def rng_state() -> dict:
    """The torch (CPU and CUDA), numpy and Python generators' states, in types that load
    with ``weights_only=True``."""
    # the legacy global generator: what any np.random.* call in user code draws from
    legacy = cast(tuple[str, np.ndarray, int, int, float], np.random.get_state())  # noqa: NPY002
    name, keys, pos, has_gauss, cached = legacy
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
