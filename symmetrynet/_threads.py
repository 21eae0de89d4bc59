"""Thread limits for small numeric kernels (BLAS and OpenMP pools, via threadpoolctl)."""

from __future__ import annotations

import contextlib
from collections.abc import Iterator

_controller = None


@contextlib.contextmanager
def single_threaded(enabled: bool = True) -> Iterator[None]:
    """Limit the BLAS and OpenMP pools loaded so far to one thread inside the block (at the
    sizes of one object, thread start-up costs more than it saves)."""
    global _controller
    if not enabled:
        yield
        return
    if _controller is None:
        from threadpoolctl import ThreadpoolController

        _controller = ThreadpoolController()
    with _controller.limit(limits=1):
        yield
