"""What the console scripts share: the raw RGB-D input flags and running a subcommand with
user errors as one line on stderr and exit status 2."""

from __future__ import annotations

import argparse
import logging
import sys
from collections.abc import Sequence
from pathlib import Path


def add_rgbd_arguments(parser: argparse.ArgumentParser) -> None:
    """``--rgb --depth --intrinsics --depth-scale``: one image from one's own camera."""
    parser.add_argument("--rgb", type=Path, help="colour image")
    parser.add_argument("--depth", type=Path, help="16-bit depth PNG")
    parser.add_argument("--intrinsics", type=Path, help='JSON {"fx","fy","cx","cy"} or {"K"}')
    parser.add_argument("--depth-scale", type=float, default=1000.0, help="depth units per metre")


def add_training_arguments(parser: argparse.ArgumentParser) -> None:
    """The flags every ``train`` subcommand takes: data, lists, run folder, resume, sizes."""
    parser.add_argument("--data", type=Path, help="dataset root")
    parser.add_argument("--train-list", type=Path, help="list file of training frames")
    parser.add_argument("--val-list", type=Path, help="list file of validation frames")
    parser.add_argument("--out", type=Path, help="run folder")
    parser.add_argument("--resume", type=Path, help="continue the run in this folder")
    parser.add_argument("--epochs", type=int, default=0, help="epochs (default 10)")
    parser.add_argument("--batch-size", type=int, default=8)
    parser.add_argument("--lr", type=float, default=1e-4)
    parser.add_argument("--workers", type=int, default=0, help="DataLoader workers")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--points", type=int, default=1000, help="points per object")
    parser.add_argument("--max-val", type=int, default=200, help="validation objects per epoch")
    parser.add_argument("--device", default="auto", choices=("auto", "cpu", "cuda"))


def run(
    parser: argparse.ArgumentParser,
    argv: Sequence[str] | None,
    user_errors: tuple[type[BaseException], ...] = (ValueError, OSError),
) -> int:
    """Parse ``argv``, set up logging (``-v``), call ``args.run(args)``; an error of
    ``user_errors`` prints ``PROG COMMAND: error: MESSAGE`` and returns 2."""
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING)
    try:
        return args.run(args)
    except user_errors as e:
        print(f"{parser.prog} {args.command}: error: {e}", file=sys.stderr)
        return 2
