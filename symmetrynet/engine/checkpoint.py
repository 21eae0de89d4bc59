"""Checkpoints: written atomically, read with ``torch.load(weights_only=True)``, checked for
the kind of model they hold."""

from __future__ import annotations

import io
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import fields
from pathlib import Path

import torch

from ycb_tools.files import write_bytes_atomic


class CheckpointError(ValueError):
    """A checkpoint file is missing, corrupt, or holds another kind of model."""


def save_checkpoint(path: str | Path, kind: str, payload: dict) -> Path:
    """Write ``{"kind": kind, **payload}`` to ``path`` (temporary file, fsync, rename).

    The payload may hold tensors, state dicts and plain Python values (dicts, lists, numbers,
    strings), so that it loads with ``weights_only=True``.
    """
    path = Path(path)
    buf = io.BytesIO()
    torch.save({"kind": kind, **payload}, buf)
    path.parent.mkdir(parents=True, exist_ok=True)
    write_bytes_atomic(path, buf.getvalue())
    return path


def load_checkpoint(path: str | Path, kind: str, map_location: str | torch.device = "cpu"):
    """Read a checkpoint of ``kind``; a clear :class:`CheckpointError` otherwise."""
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"{path}: checkpoint file not found")
    try:
        data = torch.load(path, map_location=map_location, weights_only=True)
    except Exception as e:  # torch raises several types for truncated or foreign files
        raise CheckpointError(f"{path}: not a readable checkpoint ({type(e).__name__})") from None
    if not isinstance(data, dict) or "kind" not in data:
        raise CheckpointError(f"{path}: not a densefusion-sym checkpoint")
    if data["kind"] != kind:
        raise CheckpointError(f"{path}: holds a {data['kind']!r} model, expected {kind!r}")
    return data


@contextmanager
def checkpoint_contents(path: str | Path) -> Iterator[None]:
    """Turn what goes wrong while building a model from a checkpoint of the right kind
    (missing entries, a config of another version, weights of other shapes) into one
    :class:`CheckpointError` line naming the file."""
    try:
        yield
    except KeyError as e:
        raise CheckpointError(f"{path}: incomplete checkpoint (no {e} entry)") from None
    except RuntimeError:
        raise CheckpointError(
            f"{path}: the weights do not fit the model configuration saved with them"
        ) from None
    except (TypeError, ValueError) as e:
        raise CheckpointError(f"{path}: unusable checkpoint configuration ({e})") from None


def shipped_weights(path: Path, what: str, instead: str) -> Path:
    """``path`` when it is a file, else a CheckpointError saying that this installation ships
    no ``what`` and to pass ``instead``."""
    if not path.is_file():
        raise CheckpointError(f"{path}: this installation ships no {what}; pass {instead}")
    return path


def export_weights(
    src: str | Path, dst: str | Path, kind: str, half: bool = True, config: dict | None = None
) -> Path:
    """Write the inference part of a training checkpoint ``src`` of ``kind`` to ``dst``: the
    model weights (float16 when ``half``; they load back into float32 models) and the config
    (``config`` replaces it when given), without optimiser, RNG or position state.

    Keeps ``val`` (the validation summary at the time of saving) and ``epoch`` for the record.
    """
    data = load_checkpoint(src, kind)
    with checkpoint_contents(src):
        weights = data["model"]
        saved_config = data["config"]
    if half:
        weights = {
            k: v.half() if isinstance(v, torch.Tensor) and v.is_floating_point() else v
            for k, v in weights.items()
        }
    payload = {
        "config": saved_config if config is None else config,
        "model": weights,
        "val": data.get("val", {}),
        "epoch": data.get("epoch", -1),
    }
    return save_checkpoint(dst, kind, payload)


def dataclass_from_dict(cls, values: dict):
    """``cls(**values)``, with a clear error for keys that are not fields of ``cls``."""
    known = {f.name for f in fields(cls)}
    unknown = sorted(set(values) - known)
    if unknown:
        raise ValueError(f"unknown {cls.__name__} fields {unknown}")
    return cls(**values)
