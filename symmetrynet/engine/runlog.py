"""The run's ``log.jsonl``: one JSON record per epoch, trimmed when a run resumes."""

from __future__ import annotations

import json
import math
from pathlib import Path

from ycb_tools.files import write_bytes_atomic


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
