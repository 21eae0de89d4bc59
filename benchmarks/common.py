"""What every benchmark script does with its result: name the machine, print JSON, save it."""

from __future__ import annotations

import json
import os
import platform
from pathlib import Path


def machine() -> str:
    return f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores"


def emit(result: dict, json_path: Path | None = None) -> None:
    """Print ``result`` (with the machine added) as JSON, and write it to ``json_path``."""
    result = {**result, "machine": machine()}
    text = json.dumps(result, indent=2)
    print(text)
    if json_path:
        Path(json_path).write_text(text + "\n")
