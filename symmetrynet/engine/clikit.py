"""What the training and inference commands of both networks share: the ``train`` flags,
whose defaults are read from the trainer's typed config (a default exists once), the progress
bar of a run, the config of a resumed run, and the ``--device`` type of inference."""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from symmetrynet.engine.checkpoint import checkpoint_contents, load_checkpoint


def add_training_arguments(parser: argparse.ArgumentParser) -> None:
    """The flags every ``train`` subcommand takes: data, lists, run folder, resume, sizes."""
    parser.add_argument("--data", type=Path, help="dataset root")
    parser.add_argument("--train-list", type=Path, help="list file of training frames")
    parser.add_argument("--val-list", type=Path, help="list file of validation frames")
    parser.add_argument("--out", type=Path, help="run folder")
    parser.add_argument("--resume", type=Path, help="continue the run in this folder")
    parser.add_argument("--epochs", type=int, help="epochs (default 10)")
    parser.add_argument("--batch-size", type=int, default=8)
    parser.add_argument("--lr", type=float, default=1e-4)
    parser.add_argument("--workers", type=int, default=0, help="DataLoader workers")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--points", type=int, default=1000, help="points per object")
    parser.add_argument("--crop-size", type=int, default=160, help="side of the RGB crop")
    parser.add_argument("--max-val", type=int, default=200, help="validation objects per epoch")
    parser.add_argument("--device", default="auto", choices=("auto", "cpu", "cuda"))
    parser.add_argument(
        "--checkpoint-every", type=int, default=0, help="also save last.pt every N steps"
    )
    parser.add_argument(
        "--amp", default="none", choices=("none", "bf16", "fp16"), help="mixed precision"
    )
    parser.add_argument(
        "--sync-bn", action="store_true", help="synchronised batch norm under torchrun (CUDA)"
    )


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
            bar = tqdm(total=total, desc=desc, unit="batch", file=sys.stderr)
        bar.update(1)
        bar.set_postfix({k: f"{v:.4g}" for k, v in losses.items() if k != "total"}, refresh=False)
        bar.set_description(f"{desc} loss {losses['total']:.4g}")

    try:
        return train(cfg, resume=resume, progress=progress if is_main_process() else None)
    finally:
        if bar is not None:
            bar.close()


def resumed_config(run_folder: Path, kind: str, from_dict, epochs: int):
    """The config of the run in ``run_folder`` (its ``last.pt``), moved there if the folder
    was moved, with ``epochs`` when given (not None)."""

    path = Path(run_folder) / "last.pt"
    state = load_checkpoint(path, kind)
    with checkpoint_contents(path):
        cfg = from_dict(state["config"])
    cfg.out = str(run_folder)
    if epochs is not None:
        cfg.epochs = epochs
        cfg.__post_init__()
    return cfg


def run_options(args: argparse.Namespace) -> dict:
    """The TrainConfig values of the run flags both trainers share."""
    return {
        "checkpoint_every": args.checkpoint_every,
        "amp": args.amp,
        "sync_bn": args.sync_bn,
    }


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
