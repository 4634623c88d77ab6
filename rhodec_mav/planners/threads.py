"""The BLAS thread pool during a solve.

The planners' matrix products are small (tens of states, beliefs in batches of hundreds), and
a multi-threaded BLAS spins its threads for each of them: on a 2-core machine shared with
other processes, the sector model's h = 3 solve measured 5–10× slower in wall-clock time
with OpenBLAS's default pool than with one thread (``benchmarks/sector_solve.py``). A solve
therefore limits the pool to ``threads`` (threadpoolctl, of the ``gcs`` extra; without it
the pool is left as it is).

A process that knows before importing numpy that it will solve with one BLAS thread
(``rhodec-gcs solve`` with MAA*) calls :func:`preset_blas_threads` first: OpenBLAS then starts
with that pool (``OPENBLAS_NUM_THREADS``), numpy's import is cheaper (no worker threads to
start: the ``1 BLAS thread`` row of ``benchmarks/startup.py``) and
:func:`blas_threads` has nothing to change, so neither threadpoolctl nor its scan of the
loaded libraries is needed (issue #18: start-up).
"""

from __future__ import annotations

import contextlib
import os
import sys
from collections.abc import Iterator
from typing import Any

_CONTROLLER: Any = None
#: Environment variables that size OpenBLAS's pool (OPENBLAS_NUM_THREADS first).
_POOL_VARIABLES = ("OPENBLAS_NUM_THREADS", "GOTO_NUM_THREADS", "OMP_NUM_THREADS")
#: The pool size :func:`preset_blas_threads` set before numpy was imported (None: not set).
_PRESET: int | None = None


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


def preset_blas_threads(threads: int) -> bool:
    """Start OpenBLAS with ``threads`` threads (``OPENBLAS_NUM_THREADS``), if numpy is not
    imported yet and no pool variable (``OPENBLAS_NUM_THREADS``, ``GOTO_NUM_THREADS``,
    ``OMP_NUM_THREADS``) is set: the user's setting stands, and :func:`blas_threads` then
    limits the pool as before. Returns whether the variable was set.

    Parameters
    ----------
    threads
        Pool size, ≥ 1 (the ``blas_threads`` of the solves to come).
    """
    global _PRESET
    if threads < 1 or "numpy" in sys.modules or any(v in os.environ for v in _POOL_VARIABLES):
        return False
    os.environ["OPENBLAS_NUM_THREADS"] = str(int(threads))
    _PRESET = int(threads)
    return True


def _preset_holds(threads: int) -> bool:
    """Whether the pool already has ``threads`` threads: :func:`preset_blas_threads` set it
    before numpy was imported, and numpy's BLAS is OpenBLAS (its build record says so)."""
    if _PRESET is None or _PRESET != threads or "numpy" not in sys.modules:
        return False
    try:
        blas = sys.modules["numpy"].__config__.CONFIG["Build Dependencies"]["blas"]["name"]
    except (AttributeError, KeyError, TypeError):
        return False
    return "openblas" in str(blas).lower()


@contextlib.contextmanager
def blas_threads(threads: int | None) -> Iterator[None]:
    """Limit the BLAS pool to ``threads`` inside the block (None: leave it as it is; nothing
    to do when :func:`preset_blas_threads` started the pool with ``threads``).

    Parameters
    ----------
    threads
        Number of BLAS threads, ≥ 1, or None.
    """
    ctl = _controller() if threads is not None and not _preset_holds(threads) else False
    if not ctl:
        yield
        return
    with ctl.limit(limits=int(threads), user_api="blas"):
        yield
