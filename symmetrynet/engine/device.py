"""Which torch device a run or a command uses: the one place that turns a device name into a
``torch.device`` and refuses CUDA where this machine has none."""

from __future__ import annotations

import torch

DEVICE_NAMES = ("auto", "cpu", "cuda")


def resolve_device(name: str) -> torch.device:
    """``"auto"`` (CUDA when available, else the CPU), ``"cpu"`` or ``"cuda"`` as a device.

    Raises:
        ValueError: another name, or ``"cuda"`` on a machine without CUDA.
    """
    if name not in DEVICE_NAMES:
        raise ValueError(f"device must be auto, cpu or cuda, got {name!r}")
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if name == "cuda" and not torch.cuda.is_available():
        raise ValueError("device 'cuda' requested but CUDA is not available")
    return torch.device(name)
