"""What the training and inference commands of both networks share: the ``train`` flags,
whose defaults are read from the trainer's typed config (a default exists once), the progress
bar of a run, the config of a resumed run, and the ``--device`` type of inference."""

from __future__ import annotations

import argparse
import json
import os
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from symmetrynet.engine.checkpoint import checkpoint_contents, load_checkpoint
from symmetrynet.engine.device import DEVICE_NAMES
from symmetrynet.engine.precision import AMP_MODES


@dataclass(frozen=True)
class Flag:
    """One ``train`` flag and the config field it sets; its type and default are the field's
    (the config's default is the flag's, so a default exists once).

    Attributes:
        name: the flag, e.g. ``"--batch-size"``.
        field: the dotted path of the field in the trainer's config, e.g. ``"loss.shape"``.
        help: what the flag does (the default is appended).
        choices: the allowed values, where the field has a fixed set.
        negate: a ``--no-...`` switch of a boolean field that defaults to True.
        resumable: given with ``--resume``, it changes the resumed run's config (the run's
            length, its precision); other flags are the run's own and are ignored there.
    """

    name: str
    field: str
    help: str = ""
    choices: tuple[str, ...] | None = None
    negate: bool = False
    resumable: bool = False

    @property
    def dest(self) -> str:
        return self.name.removeprefix("--").replace("-", "_")


RUN_FLAGS: tuple[Flag, ...] = (
    Flag("--val-list", "val_list", "list file of validation frames (default: none)"),
    Flag("--epochs", "epochs", "epochs; with --resume, the run's new total", resumable=True),
    Flag("--batch-size", "batch_size", "samples per step (per process under torchrun)"),
    Flag("--lr", "lr", "Adam learning rate"),
    Flag("--workers", "workers", "DataLoader workers"),
    Flag("--seed", "seed", "seed of the run"),
    Flag("--max-val", "max_val_samples", "validation objects per epoch (0 = all)"),
    Flag("--device", "device", "where to train", choices=DEVICE_NAMES),
    Flag("--checkpoint-every", "checkpoint_every", "also save last.pt every N steps"),
    Flag(
        "--amp",
        "amp",
        "mixed precision (with --resume: from here on)",
        choices=AMP_MODES,
        resumable=True,
    ),
    Flag("--sync-bn", "sync_bn", "synchronised batch norm under torchrun (CUDA)"),
)
"""The flags of both ``train`` subcommands (the fields both trainers' configs have)."""

_REQUIRED = ("data", "train_list", "out")


def field_value(cfg: Any, path: str) -> Any:
    """The value of the dotted field ``path`` of a (nested) config dataclass."""
    for part in path.split("."):
        cfg = getattr(cfg, part)
    return cfg


def add_training_arguments(
    parser: argparse.ArgumentParser, defaults: Any, flags: Sequence[Flag] = ()
) -> None:
    """The flags of a ``train`` subcommand: data, lists, run folder, resume, then
    :data:`RUN_FLAGS` and the trainer's own ``flags``, each with the type and default of its
    field in ``defaults`` (the trainer's default config)."""
    parser.add_argument("--data", type=Path, help="dataset root")
    parser.add_argument("--train-list", type=Path, help="list file of training frames")
    parser.add_argument(
        "--extra-data",
        nargs="+",
        action="append",
        metavar="ROOT TRAIN_LIST [VAL_LIST]",
        help="one more dataset root whose frames are mixed with --data's, its training list "
        "and optionally its validation list (repeatable)",
    )
    parser.add_argument("--out", type=Path, help="run folder")
    parser.add_argument("--resume", type=Path, help="continue the run in this folder")
    for flag in (*RUN_FLAGS, *flags):
        default = field_value(defaults, flag.field)
        if isinstance(default, bool):
            if default is not flag.negate:  # a switch turns the default around
                raise ValueError(f"{flag.name}: {flag.field} defaults to {default}")
            parser.add_argument(flag.name, action="store_true", default=None, help=flag.help)
            continue
        shown = default if default != "" else "none"
        help_text = f"{flag.help} (default {shown})" if "default" not in flag.help else flag.help
        parser.add_argument(
            flag.name,
            type=type(default),
            default=None,  # not given: the config's default, or a resumed run's own value
            choices=flag.choices,
            help=help_text.strip(),
        )


def add_train_command(
    sub: Any, help: str, defaults: Any, flags: Sequence[Flag], run: Callable
) -> argparse.ArgumentParser:
    """The ``train`` subcommand of ``sub`` (an argparse subparsers object) with
    :func:`add_training_arguments`, running ``run(args)``."""
    parser = sub.add_parser("train", help=help)
    add_training_arguments(parser, defaults, flags)
    parser.set_defaults(run=run)
    return parser


def config_from_arguments(
    args: argparse.Namespace,
    defaults: Any,
    from_dict: Callable[[dict], Any],
    flags: Sequence[Flag] = (),
) -> Any:
    """The config of a new run: ``defaults`` (the trainer's default config) with the values
    of :func:`add_training_arguments`' flags, rebuilt (and so checked) by ``from_dict``.

    Raises:
        ValueError: ``--data``, ``--train-list`` or ``--out`` missing.
    """
    missing = [f"--{n.replace('_', '-')}" for n in _REQUIRED if not getattr(args, n)]
    if missing:
        raise ValueError(f"{', '.join(missing)} required (or --resume RUN)")
    values = defaults.to_dict()
    for name in _REQUIRED:
        values[name] = str(getattr(args, name))
    values["extra_data"] = [_extra_data(given) for given in args.extra_data or ()]
    for flag in (*RUN_FLAGS, *flags):
        value = getattr(args, flag.dest)
        if value is not None:  # None: not given
            _set_field(values, flag.field, (not value) if flag.negate else value)
    return from_dict(values)


def _extra_data(given: Sequence[str]) -> dict:
    """The ``extra_data`` entry of one ``--extra-data ROOT TRAIN_LIST [VAL_LIST]``."""
    if len(given) not in (2, 3):
        raise ValueError(
            f"--extra-data takes ROOT TRAIN_LIST [VAL_LIST], got {len(given)} values: "
            + " ".join(given)
        )
    keys = ("root", "train_list", "val_list")
    return dict(zip(keys, given, strict=False))


def _set_field(values: dict, field: str, value: Any) -> None:
    """Set the dotted ``field`` (e.g. ``"schedule.refine_start_epoch"``) of the nested
    config dict ``values``."""
    *parents, leaf = field.split(".")
    node = values
    for part in parents:
        node = node[part]
    node[leaf] = value


def train_command(
    args: argparse.Namespace,
    defaults: Any,
    from_dict: Callable[[dict], Any],
    flags: Sequence[Flag],
    kind: str,
    train: Callable[..., dict],
    desc: Callable[[Any], str],
    brief: Callable[[dict], dict],
) -> int:
    """A ``train`` subcommand: the config of ``--resume RUN`` (``kind``'s checkpoint) or of
    the flags (:func:`config_from_arguments`), ``train`` with a progress bar, and one closing
    line with ``brief(summary)`` (rank 0 only). ``desc(cfg)`` names the progress bar."""
    if args.resume:
        given = [f for f in (*RUN_FLAGS, *flags) if getattr(args, f.dest) is not None]
        fixed = [f"--{n.replace('_', '-')}" for n in _REQUIRED if getattr(args, n)]
        fixed += ["--extra-data"] if args.extra_data else []
        fixed += [f.name for f in given if not f.resumable]
        if fixed:
            allowed = ", ".join(f.name for f in (*RUN_FLAGS, *flags) if f.resumable)
            raise ValueError(
                f"{', '.join(fixed)}: a resumed run keeps its own settings; with --resume "
                f"only {allowed} may change"
            )
        changes = {f.field: getattr(args, f.dest) for f in given}
        cfg = resumed_config(args.resume, kind, from_dict, changes)
    else:
        cfg = config_from_arguments(args, defaults, from_dict, flags)
    summary = train_with_progress(train, cfg, bool(args.resume), desc(cfg))
    if is_main_process():
        print(f"done: {cfg.out} (last.pt, best.pt); validation {json.dumps(brief(summary))}")
    return 0


def is_main_process() -> bool:
    """Rank 0 of a torchrun run (or a plain run): the process that prints progress."""
    return os.environ.get("RANK", "0") in ("", "0")


def train_with_progress(train, cfg, resume: bool, desc: str) -> dict:
    """``train(cfg, resume=..., progress=...)`` with a progress bar per epoch on stderr (rank 0
    of a torchrun run only), closed before any error so that its message gets its own line."""
    from tqdm import tqdm

    bar = None

    def progress(step: int, total: int, losses: dict) -> None:
        nonlocal bar
        if bar is None or step == 1:
            if bar is not None:
                bar.close()
            # a run resumed mid-epoch starts its bar where the epoch stands
            bar = tqdm(total=total, initial=step - 1, desc=desc, unit="batch", file=sys.stderr)
        bar.update(step - bar.n)
        bar.set_postfix({k: f"{v:.4g}" for k, v in losses.items() if k != "total"}, refresh=False)
        bar.set_description(f"{desc} loss {losses['total']:.4g}")

    try:
        return train(cfg, resume=resume, progress=progress if is_main_process() else None)
    finally:
        if bar is not None:
            bar.close()


def resumed_config(run_folder: Path, kind: str, from_dict, changes: dict[str, Any] | None = None):
    """The config of the run in ``run_folder`` (its ``last.pt``), moved there if the folder
    was moved, with ``changes`` (dotted field -> value: the resumable flags given, e.g.
    ``{"epochs": 8, "amp": "bf16"}``), rebuilt (and so checked) by ``from_dict``."""

    path = Path(run_folder) / "last.pt"
    state = load_checkpoint(path, kind)
    with checkpoint_contents(path):
        cfg = from_dict(state["config"])
    cfg.out = str(run_folder)
    if not changes:
        return cfg
    values = cfg.to_dict()
    for field, value in changes.items():
        _set_field(values, field, value)
    return from_dict(values)  # a bad value is the flag's error, not the checkpoint's


def add_predict_arguments(parser: argparse.ArgumentParser, frame_help: str, viz_help: str) -> None:
    """The flags both ``predict`` subcommands take: the image as ``--root``/``--frame`` or
    as raw files (:func:`ycb_tools.clikit.add_rgbd_arguments`), ``--out`` JSON, ``--viz`` PNG
    and the ``--device``."""
    from ycb_tools.clikit import add_rgbd_arguments

    parser.add_argument("--root", type=Path, help="YCB-Video root")
    parser.add_argument("--frame", help=frame_help)
    add_rgbd_arguments(parser)
    parser.add_argument("--out", type=Path, help="JSON to write (default: print)")
    parser.add_argument("--viz", type=Path, help=viz_help)
    parser.add_argument("--device", default="cpu", type=device_type, help="cpu, cuda or cuda:N")


def device_type(value: str) -> str:
    """The argparse ``type`` of the inference commands' ``--device``: a torch device name
    (``cpu``, ``cuda``, ``cuda:N``) of a device this machine has."""
    import torch

    try:
        device = torch.device(value)
    except (RuntimeError, ValueError):
        raise argparse.ArgumentTypeError(
            f"not a device name: {value!r} (cpu, cuda, cuda:N)"
        ) from None
    if device.type not in ("cpu", "cuda"):
        raise argparse.ArgumentTypeError(f"must be cpu, cuda or cuda:N, got {value!r}")
    if device.type == "cuda":
        if not torch.cuda.is_available():
            raise argparse.ArgumentTypeError(f"{value!r}: CUDA is not available on this machine")
        if device.index is not None and device.index >= torch.cuda.device_count():
            raise argparse.ArgumentTypeError(
                f"{value!r}: this machine has {torch.cuda.device_count()} CUDA device(s)"
            )
    return value


def add_amp_argument(parser: argparse.ArgumentParser) -> None:
    """``--amp none|bf16`` of an inference command (``args.amp``)."""
    parser.add_argument(
        "--amp", choices=("none", "bf16"), default="none",
        help="the networks in bfloat16 (faster on CPUs with bfloat16 matrix units; the pose "
        "arithmetic stays float32) (default none)",
    )  # fmt: skip


def _metres(value: str) -> float:
    try:
        metres = float(value)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number of metres: {value!r}") from None
    if not 0 <= metres < float("inf"):
        raise argparse.ArgumentTypeError(f"must be >= 0 metres, got {value!r}")
    return metres


def add_depth_gate_argument(
    parser: argparse.ArgumentParser, default: str = "the checkpoint's, 0.15 for the shipped weights"
) -> None:
    """``--depth-gate M`` of an inference command (``args.depth_gate``, None when not given:
    the checkpoint's gate, or the shipped models' own, which ``default`` names in the help)."""
    parser.add_argument(
        "--depth-gate", metavar="M", type=_metres, default=None,
        help=f"use only the mask's points within M metres of its median depth (0: all; "
        f"default: {default})",
    )  # fmt: skip


def non_negative_int(value: str) -> int:
    """argparse type: a whole number >= 0."""
    try:
        n = int(value)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number >= 0, got {value!r}") from None
    if n < 0:
        raise argparse.ArgumentTypeError(f"must be >= 0, got {n}")
    return n


def add_icp_argument(parser: argparse.ArgumentParser) -> None:
    """``--icp-iterations N`` of a pose inference command (``args.icp_iterations``, None when
    not given: the estimator's default)."""
    parser.add_argument(
        "--icp-iterations", metavar="N", type=non_negative_int, default=None,
        help="ICP iterations aligning each object's model to its depth points after the "
        "networks (0: none; default 40)",
    )  # fmt: skip
