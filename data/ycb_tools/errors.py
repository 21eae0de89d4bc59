"""Errors raised by the data layer."""

from __future__ import annotations

from pathlib import Path


class YCBFormatError(ValueError):
    """A dataset file is missing, unreadable or not in the YCB-Video format.

    The message always names the file (or frame) and the problem.
    """

    def __init__(self, path: str | Path, problem: str):
        self.path = str(path)
        self.problem = problem
        super().__init__(f"{self.path}: {problem}")
