"""Deterministic parallel map over independent tasks, with a one-line progress bar on stderr.

Every task is a pure function of its arguments (the model is rebuilt in each worker from the
same settings; every random draw is keyed by (seed, step, agent)), and results are returned in
task order, so the output does not depend on the number of workers, on completion order or on
the executor: a local process pool (``Executor("local")``, the default) or a Dask cluster
(``Executor("dask", address)``, :mod:`rhodec_mav.experiments.dask_executor`).
"""

from __future__ import annotations

import os
import sys
import time
from collections.abc import Callable, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from dataclasses import dataclass
from typing import Any, TextIO, TypeVar

T = TypeVar("T")
R = TypeVar("R")


def default_workers() -> int:
    """All cores this process may use."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


EXECUTORS = ("local", "dask")


@dataclass(frozen=True)
class Executor:
    """Where :func:`parallel_map` runs its tasks.

    Parameters
    ----------
    kind:
        ``"local"``: a process pool on this machine; ``"dask"``: Dask distributed workers.
    address:
        With ``"dask"``: the scheduler's ``tcp://HOST:PORT``, or ``None`` for a local cluster
        on 127.0.0.1 started and closed by each map (``workers`` processes, default 2).
    """

    kind: str = "local"
    address: str | None = None

    def __post_init__(self) -> None:
        if self.kind not in EXECUTORS:
            raise ValueError(f"executor must be one of {', '.join(EXECUTORS)}, got {self.kind!r}")
        if self.address is not None and self.kind != "dask":
            raise ValueError("a scheduler address needs the dask executor")


class Progress:
    """``label  [#####-----]  k/n  12.3 s  eta 4 s`` rewritten in place on ``stream``.

    ``weights`` (one per task) make the bar track work rather than task count.
    """

    def __init__(
        self,
        label: str,
        total: float,
        stream: TextIO | None = None,
        enabled: bool = True,
        width: int = 30,
    ) -> None:
        self.label = label
        self.total = float(total)
        self.stream = stream if stream is not None else sys.stderr
        self.enabled = enabled
        self.width = width
        self.done = 0.0
        self.count = 0
        self.start = time.perf_counter()
        self._last = 0.0
        isatty = getattr(self.stream, "isatty", None)
        self._tty = bool(isatty and isatty())

    def advance(self, weight: float = 1.0) -> None:
        self.done += weight
        self.count += 1
        if not self.enabled:
            return
        now = time.perf_counter()
        if self._tty:
            if now - self._last > 0.1 or self.done >= self.total:
                self._last = now
                self._draw(now)
        elif self.total > 0 and int(10 * self.done / self.total) > int(10 * self._last):
            self._last = self.done / self.total  # not a terminal: a line per tenth
            self._draw(now)

    def _draw(self, now: float) -> None:
        frac = 1.0 if self.total <= 0 else min(1.0, self.done / self.total)
        filled = int(round(frac * self.width))
        elapsed = now - self.start
        eta = elapsed * (1.0 - frac) / frac if frac > 0 else float("nan")
        bar = "#" * filled + "-" * (self.width - filled)
        line = (
            ("\r" if self._tty else "")
            + f"{self.label}  [{bar}] {frac * 100:5.1f}%  {elapsed:6.1f} s  eta {eta:5.0f} s "
        )
        self.stream.write(line if self._tty else line.rstrip() + "\n")
        self.stream.flush()

    def close(self) -> None:
        """Draw the final state and end the line (terminal only)."""
        if self.enabled and self._tty:
            self._draw(time.perf_counter())
            self.stream.write("\n")
            self.stream.flush()


def parallel_map(
    fn: Callable[[T], R],
    tasks: Sequence[T],
    *,
    workers: int | None = None,
    initializer: Callable[..., Any] | None = None,
    initargs: tuple[Any, ...] = (),
    progress: Progress | None = None,
    weights: Sequence[float] | None = None,
    executor: Executor | None = None,
    stats: dict[str, Any] | None = None,
) -> list[R]:
    """``[fn(t) for t in tasks]``, on ``workers`` processes (default all cores).

    ``initializer(*initargs)`` runs once per worker (and once in-process when workers = 1,
    which runs everything in this process without a pool). Tasks are submitted in the given
    order (put the expensive ones first for load balance); results come back in task order.

    ``executor`` (default local) picks the process pool or Dask; with a local Dask cluster
    ``workers`` is its number of worker processes (default 2), with a scheduler address it
    is not used (that cluster has its own workers). ``stats``, if given, receives
    ``stats["workers"]``: the number of workers the tasks ran on.
    """
    if executor is not None and executor.kind == "dask":
        from rhodec_mav.experiments.dask_executor import dask_map

        return dask_map(fn, tasks, address=executor.address, n_workers=workers,
                        initializer=initializer, initargs=initargs, progress=progress,
                        weights=weights, stats=stats)
    workers = default_workers() if workers is None else int(workers)
    if stats is not None:
        stats["workers"] = workers
    if workers < 1:
        raise ValueError(f"workers must be ≥ 1, got {workers}")
    weights = [1.0] * len(tasks) if weights is None else list(weights)
    results: list[Any] = [None] * len(tasks)
    if workers == 1 or len(tasks) <= 1:
        if initializer is not None:
            initializer(*initargs)
        for k, task in enumerate(tasks):
            results[k] = fn(task)
            if progress is not None:
                progress.advance(weights[k])
        return results
    with ProcessPoolExecutor(
        max_workers=min(workers, len(tasks)), initializer=initializer, initargs=initargs
    ) as pool:
        pending: dict[Future[R], int] = {pool.submit(fn, task): k for k, task in enumerate(tasks)}
        try:
            while pending:
                done, _ = wait(pending, return_when=FIRST_COMPLETED)
                for fut in done:
                    k = pending.pop(fut)
                    results[k] = fut.result()
                    if progress is not None:
                        progress.advance(weights[k])
        except BaseException:
            for fut in pending:
                fut.cancel()
            raise
    return results
