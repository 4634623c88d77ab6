"""The BLAS thread pool during a solve.

The planners' matrix products are small (tens of states, beliefs in batches of hundreds), and
a multi-threaded BLAS spins its threads for each of them: on a 2-core machine shared with
other processes, the sector model's h = 3 solve measured 5–10× slower in wall-clock time
with OpenBLAS's default pool than with one thread (``benchmarks/sector_solve.py``). A solve
therefore limits the pool to ``threads`` (threadpoolctl, of the ``gcs`` extra; without it
the pool is left as it is).
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator
from typing import Any

_CONTROLLER: Any = None


def _controller() -> Any:
    global _CONTROLLER
    if _CONTROLLER is None:
        try:
            from threadpoolctl import ThreadpoolController
        except ImportError:  # pragma: no cover - the gcs extra is not installed
            _CONTROLLER = False
        else:
            _CONTROLLER = ThreadpoolController()
    return _CONTROLLER


@contextlib.contextmanager
def blas_threads(threads: int | None) -> Iterator[None]:
    """Limit the BLAS pool to ``threads`` inside the block (None: leave it as it is).

    Parameters
    ----------
    threads
        Number of BLAS threads, ≥ 1, or None.
    """
    ctl = _controller() if threads is not None else False
    if not ctl:
        yield
        return
    with ctl.limit(limits=int(threads), user_api="blas"):
        yield
