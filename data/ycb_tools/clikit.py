"""What every console script of the package shares: the parser with ``-v`` and one-line usage
errors, the raw RGB-D input flags, the output checks made before any work, and running a
subcommand with user errors as one line on stderr and exit status 2."""

from __future__ import annotations

import argparse
import logging
import os
import sys
from collections.abc import Sequence
from pathlib import Path


class OneLineErrorParser(argparse.ArgumentParser):
    """An ArgumentParser whose usage errors are one line on stderr, ``PROG COMMAND: error:
    MESSAGE``, like the commands' own errors (exit status 2); ``--help`` shows the usage."""

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def new_parser(prog: str, description: str | None):
    """A parser with ``-v/--verbose`` and its required subcommands: (parser, subparsers)."""
    parser = OneLineErrorParser(prog=prog, description=description)
    parser.add_argument("-v", "--verbose", action="store_true", help="log progress")
    return parser, parser.add_subparsers(dest="command", required=True)


def add_rgbd_arguments(parser: argparse.ArgumentParser) -> None:
    """``--rgb --depth --intrinsics --depth-scale``: one image from one's own camera."""
    parser.add_argument("--rgb", type=Path, help="colour image")
    parser.add_argument("--depth", type=Path, help="16-bit depth PNG")
    parser.add_argument("--intrinsics", type=Path, help='JSON {"fx","fy","cx","cy"} or {"K"}')
    parser.add_argument("--depth-scale", type=float, default=1000.0, help="depth units per metre")


def read_rgbd(args: argparse.Namespace):
    """(rgb (H, W, 3) uint8, depth (H, W) metres, K (3, 3)) of the flags of
    :func:`add_rgbd_arguments`; a ``YCBFormatError`` naming the file that cannot be read."""
    from ycb_tools.reader import read_color, read_depth, read_intrinsics

    rgb = read_color(args.rgb)
    depth = read_depth(args.depth, args.depth_scale)
    return rgb, depth, read_intrinsics(args.intrinsics)


def check_output_file(path: str | Path | None, flag: str) -> None:
    """Refuse, before any work, an output file that cannot be written: ValueError naming
    ``flag`` unless ``path``'s folder exists and is writable and ``path`` is not a folder.
    None (the flag not given) passes."""
    if path is None:
        return
    path, folder = Path(path), Path(path).parent
    if path.is_dir():
        problem = "it is a folder"
    elif not folder.exists():
        problem = f"folder {folder} does not exist"
    elif not folder.is_dir():
        problem = f"{folder} is not a folder"
    elif not os.access(folder, os.W_OK | os.X_OK):
        problem = f"folder {folder} is not writable"
    else:
        return
    raise ValueError(f"{flag} {path}: cannot write the file ({problem})")


def check_output_folder(path: str | Path, flag: str) -> None:
    """Refuse, before any work, an output folder that cannot be created or written: ValueError
    naming ``flag`` unless ``path`` is a writable folder or its nearest existing ancestor is.
    Nothing is created (a failing command leaves no empty folder behind)."""
    path = Path(path)
    existing = path
    while not existing.exists() and existing != existing.parent:
        existing = existing.parent
    if not existing.is_dir():
        problem = f"{'it' if existing == path else existing} is a file, so not writable"
    elif not os.access(existing, os.W_OK | os.X_OK):
        problem = f"{existing} is not writable"
    else:
        return
    raise ValueError(f"{flag} {path}: cannot create the folder ({problem})")


def run(
    parser: argparse.ArgumentParser,
    argv: Sequence[str] | None,
    user_errors: tuple[type[BaseException], ...] = (ValueError, OSError),
) -> int:
    """Parse ``argv``, set up logging (``-v``), call ``args.run(args)``; an error of
    ``user_errors`` prints ``PROG COMMAND: error: MESSAGE`` (on one line) and returns 2."""
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING)
    try:
        return args.run(args)
    except user_errors as e:
        message = "; ".join(line.strip() for line in str(e).splitlines() if line.strip())
        print(f"{parser.prog} {args.command}: error: {message}", file=sys.stderr)
        return 2
