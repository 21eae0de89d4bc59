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

    def __reduce__(self):
        # rebuilt from (path, problem), so that it crosses process boundaries (a worker's
        # error reaches the parent whole, instead of breaking the process pool)
        return type(self), (self.path, self.problem)
