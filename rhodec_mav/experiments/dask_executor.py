"""The experiment sweeps on a Dask distributed cluster (``--executor dask``, issue #18).

:func:`dask_map` is :func:`rhodec_mav.experiments.parallel.parallel_map` with the tasks run by
Dask workers instead of a local process pool: on a ``distributed.LocalCluster`` it starts on
the loopback interface (``n_workers`` processes of one thread each, no dashboard; closed when
the map returns or fails), or on an existing scheduler given by its address
(``tcp://HOST:PORT``). Results are returned in task order and every task is a pure function of
its arguments (each random draw keyed by its task's seed), so the output is the same, bit for
bit, as on the process pool, whatever worker runs which task.

The per-worker ``initializer(*initargs)`` of the process pool (it rebuilds the model from the
mission file once per process) runs in a Dask worker before the first task that needs it,
and again whenever a later sweep on the same long-lived cluster brings other ``initargs``.
Workers need this package installed and every mission file at the path given to the command.
"""

from __future__ import annotations

import contextlib
import functools
import logging
import threading
from collections.abc import Callable, Iterator, Sequence
from typing import Any

from rhodec_mav.errors import ExecutorUnavailable
from rhodec_mav.extras import require_extra

__all__ = ["CONNECT_TIMEOUT_S", "DEFAULT_LOCAL_WORKERS", "dask_map"]

#: Worker processes of the local cluster started when no scheduler address is given.
DEFAULT_LOCAL_WORKERS = 2
#: Seconds to reach the scheduler and for a first worker to be there; the local cluster's
#: workers also end themselves this long after their scheduler is gone (the command killed).
CONNECT_TIMEOUT_S = 30.0

# ---- worker side ----------------------------------------------------------------------------
_INIT_LOCK = threading.Lock()
_INIT_DONE: dict[str, Any] = {}


def _run_task(
    fn: Callable[[Any], Any],
    initializer: Callable[..., Any] | None,
    initargs: tuple[Any, ...],
    task: Any,
) -> Any:
    """``fn(task)`` in a Dask worker, after ``initializer(*initargs)`` if this worker process
    has not run it with these arguments yet (the process pool's per-worker initializer)."""
    if initializer is not None:
        key = (initializer, initargs)
        with _INIT_LOCK:
            if _INIT_DONE.get("key") != key:
                _INIT_DONE.clear()
                initializer(*initargs)
                _INIT_DONE["key"] = key
    return fn(task)


def _probe() -> str:
    """Run on every worker before the sweep: fails there if the package is missing."""
    import importlib

    return str(importlib.import_module("rhodec_mav").__file__)


# ---- client side ----------------------------------------------------------------------------
@contextlib.contextmanager
def _quiet_logs() -> Iterator[None]:
    """Dask's own INFO lines (scheduler start, worker registration) kept off the command's
    log while the map runs; warnings and errors still show."""
    logger = logging.getLogger("distributed")
    level = logger.level
    logger.setLevel(max(logging.WARNING, level))
    try:
        yield
    finally:
        logger.setLevel(level)


def dask_map(
    fn: Callable[[Any], Any],
    tasks: Sequence[Any],
    *,
    address: str | None = None,
    n_workers: int | None = None,
    initializer: Callable[..., Any] | None = None,
    initargs: tuple[Any, ...] = (),
    progress: Any | None = None,
    weights: Sequence[float] | None = None,
    stats: dict[str, Any] | None = None,
) -> list[Any]:
    """``[fn(t) for t in tasks]`` on Dask workers, in task order.

    Parameters
    ----------
    fn, tasks, initializer, initargs, progress, weights:
        As for :func:`rhodec_mav.experiments.parallel.parallel_map`: ``fn`` and
        ``initializer`` module-level functions, ``tasks`` and ``initargs`` picklable; tasks
        get decreasing priority in the given order (put the expensive ones first).
    address:
        ``tcp://HOST:PORT`` of a running scheduler; ``None`` starts a local cluster on
        127.0.0.1 for the duration of the call.
    n_workers:
        Worker processes of that local cluster (default :data:`DEFAULT_LOCAL_WORKERS`);
        not used with ``address`` (that cluster has the workers it has).
    stats:
        If given, ``stats["workers"]`` is set to the number of worker threads the sweep
        started with.

    Raises :class:`~rhodec_mav.extras.MissingExtra` without the ``dask`` extra and
    :class:`~rhodec_mav.errors.ExecutorUnavailable` when no scheduler answers within
    :data:`CONNECT_TIMEOUT_S` or it has no worker that can import this package. A task's own
    exception is raised here, with the other tasks cancelled.
    """
    distributed = require_extra("dask", "distributed", "--executor dask")
    import dask

    weights = [1.0] * len(tasks) if weights is None else list(weights)
    results: list[Any] = [None] * len(tasks)
    timeout = f"{CONNECT_TIMEOUT_S:g}s"
    with dask.config.set({"distributed.comm.timeouts.connect": timeout}), _quiet_logs():
        cluster = None
        try:
            if address is None:
                n = DEFAULT_LOCAL_WORKERS if n_workers is None else int(n_workers)
                if n < 1:
                    raise ValueError(f"n_workers must be ≥ 1, got {n}")
                # Every socket on the loopback interface: scheduler, nannies, workers and
                # their HTTP endpoints (no dashboard; the scheduler's health/metrics
                # server on a free port, not 8787). A worker whose scheduler is gone
                # (this process killed) ends itself after death_timeout.
                cluster = distributed.LocalCluster(
                    n_workers=n, threads_per_worker=1, processes=True, host="127.0.0.1",
                    dashboard_address=None, silence_logs=logging.WARNING,
                    scheduler_kwargs={"dashboard_address": "127.0.0.1:0"},
                    death_timeout=CONNECT_TIMEOUT_S,
                )
                client = distributed.Client(cluster, timeout=timeout)
            else:
                try:
                    client = distributed.Client(address, timeout=timeout)
                except (OSError, TimeoutError) as exc:
                    raise ExecutorUnavailable(
                        f"no Dask scheduler answered at {address} within "
                        f"{CONNECT_TIMEOUT_S:g} s ({type(exc).__name__})") from None
        except BaseException:
            if cluster is not None:
                cluster.close()
            raise
        try:
            return _run(distributed, client, fn, tasks, initializer, initargs, progress,
                        weights, results, address, stats)
        finally:
            client.close()
            if cluster is not None:
                cluster.close()


def _run(
    distributed: Any,
    client: Any,
    fn: Callable[[Any], Any],
    tasks: Sequence[Any],
    initializer: Callable[..., Any] | None,
    initargs: tuple[Any, ...],
    progress: Any | None,
    weights: list[float],
    results: list[Any],
    address: str | None,
    stats: dict[str, Any] | None,
) -> list[Any]:
    where = address or "the local cluster"
    try:
        client.wait_for_workers(1, timeout=CONNECT_TIMEOUT_S)
    except TimeoutError:
        raise ExecutorUnavailable(
            f"the Dask scheduler at {where} has no worker after {CONNECT_TIMEOUT_S:g} s"
        ) from None
    try:
        client.run(_probe)
    except Exception as exc:
        raise ExecutorUnavailable(
            f"a Dask worker at {where} cannot import rhodec_mav (install this package on "
            f"every worker): {type(exc).__name__}: {exc}") from None
    if stats is not None:
        stats["workers"] = int(sum(client.nthreads().values()))
    call = functools.partial(_run_task, fn, initializer, initargs)
    n = len(tasks)
    futures = [client.submit(call, task, pure=False, priority=n - k)
               for k, task in enumerate(tasks)]
    index = {fut.key: k for k, fut in enumerate(futures)}
    try:
        for fut in distributed.as_completed(futures):
            k = index[fut.key]
            results[k] = fut.result()
            if progress is not None:
                progress.advance(weights[k])
    except BaseException:
        client.cancel(futures)
        raise
    return results
