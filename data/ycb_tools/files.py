"""Atomic file writes: the one place that writes a file through a temporary name, fsync and a
rename, so that a reader (or a resumed run) never sees half a file. Datasets, checkpoints, logs
and reports all write through it."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path


def _naming(e: OSError, path: Path) -> OSError:
    """The same error about ``path`` (not the temporary file that failed)."""
    return type(e)(e.errno, e.strerror, str(path)) if e.errno is not None else e


def write_bytes_atomic(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` through a temporary file in the same folder, fsync and a
    rename, so that ``path`` is either absent, the old file, or complete.

    Raises:
        OSError: naming ``path`` (the temporary file is removed).
    """
    path = Path(path)
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    except OSError as e:
        raise _naming(e, path) from None
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
        _sync_folder(path.parent)
    except OSError as e:
        Path(tmp).unlink(missing_ok=True)
        raise _naming(e, path) from None
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def _sync_folder(folder: Path) -> None:
    """fsync a folder, so that a rename in it survives a power loss (where folders open)."""
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def remove_stale_temporaries(path: Path) -> list[Path]:
    """Delete the temporary files that :func:`write_bytes_atomic` left beside ``path`` when
    its process was killed mid-write (call it only where no other process writes ``path``);
    returns what was removed."""
    path = Path(path)
    stale = sorted(path.parent.glob(f".{path.name}.*.tmp"))
    for tmp in stale:
        tmp.unlink(missing_ok=True)
    return stale
