"""Mixed precision of the training forwards: the modes, their autocast context, fp16 loss
scaling, and the cast back to float32 before the losses."""

from __future__ import annotations

import contextlib
import dataclasses
import logging

import torch

logger = logging.getLogger(__name__)

AMP_MODES = ("none", "bf16", "fp16")


def cpu_has_native_bf16() -> bool:
    """Whether this CPU computes bfloat16 matrix products natively (AVX-512 BF16 or AMX, as
    oneDNN reports it). Without, bfloat16 autocast is emulated: measured on a 2-core AVX2
    AMD EPYC, one joint training step took 15.8 s in bfloat16 against 1.36 s in float32."""
    probe = getattr(torch.ops.mkldnn, "_is_mkldnn_bf16_supported", None)
    return bool(probe()) if probe is not None else False


def check_amp(amp: str, device: torch.device) -> None:
    """``amp`` is one of :data:`AMP_MODES` and runs on ``device`` (fp16 needs CUDA); bf16 on
    a CPU without native bfloat16 runs, with a warning (:func:`cpu_has_native_bf16`)."""
    if amp not in AMP_MODES:
        raise ValueError(f"amp must be one of {AMP_MODES}, got {amp!r}")
    if amp == "fp16" and device.type != "cuda":
        raise ValueError("amp 'fp16' needs CUDA (use 'bf16' on CPU)")
    if amp == "bf16" and device.type == "cpu" and not cpu_has_native_bf16():
        logger.warning(
            "amp 'bf16' on a CPU without native bfloat16 (%s): emulated, about 10x slower "
            "than float32; use amp 'none' here",
            torch.backends.cpu.get_cpu_capability(),
        )


def autocast(amp: str, device: torch.device):
    """The ``torch.autocast`` context of a mixed-precision mode ("none": no change)."""
    if amp == "none":
        return contextlib.nullcontext()
    dtype = torch.bfloat16 if amp == "bf16" else torch.float16
    return torch.autocast(device.type, dtype=dtype)


def grad_scaler(amp: str, device: torch.device) -> torch.amp.GradScaler:
    """Loss scaling for fp16 (a pass-through for the other modes)."""
    return torch.amp.GradScaler(device.type, enabled=amp == "fp16")


def float32(value):
    """``value`` with every floating tensor in float32, through dataclasses, dicts, lists and
    tuples (what leaves an autocast region before the losses)."""
    if isinstance(value, torch.Tensor):
        return value.float() if value.is_floating_point() else value
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        fields = [f for f in dataclasses.fields(value) if f.init]  # replace() takes these
        changes = {f.name: float32(getattr(value, f.name)) for f in fields}
        return dataclasses.replace(value, **changes)
    if isinstance(value, dict):
        return {k: float32(v) for k, v in value.items()}
    if isinstance(value, tuple) and hasattr(value, "_fields"):  # a namedtuple
        return type(value)(*(float32(v) for v in value))
    if isinstance(value, (list, tuple)):
        return type(value)(float32(v) for v in value)
    return value
