"""``--executor local|dask`` and ``--dask-address`` of the experiment commands (issue #18).

``experiment fig2``, ``table2`` and ``sectors`` run their independent tasks on a local process
pool (``--workers`` processes, the default) or on Dask distributed workers: a local cluster
of ``--workers`` processes (default 2) on 127.0.0.1 started and closed by the command, or the
workers of a running scheduler (``--dask-address tcp://HOST:PORT``). The results are the same
bit for bit on every executor (timings aside).
"""

from __future__ import annotations

import argparse
import re
import sys
from typing import Any

_ADDRESS = re.compile(r"^(tcp|tls)://(\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9._-]+):(\d{1,5})$")


def scheduler_address(text: str) -> str:
    """An argparse ``type``: a Dask scheduler address ``tcp://HOST:PORT`` (or ``tls://``)."""
    m = _ADDRESS.match(text.strip())
    if m is None or not 1 <= int(m.group(3)) <= 65535:
        raise argparse.ArgumentTypeError(
            f"expected a scheduler address like tcp://10.0.0.5:8786, got {text!r}")
    return text.strip()


def add_executor_options(p: argparse.ArgumentParser) -> None:
    """Add ``--executor`` and ``--dask-address`` to an experiment subcommand's parser."""
    p.add_argument("--executor", choices=["local", "dask"], default=None,
                   help="where the tasks run: local (a process pool of --workers processes, "
                        "the default) or dask (Dask distributed, the 'dask' extra: a local "
                        "cluster of --workers processes, default 2, on 127.0.0.1, or the "
                        "scheduler of --dask-address); results do not depend on it")
    p.add_argument("--dask-address", type=scheduler_address, default=None,
                   metavar="tcp://HOST:PORT",
                   help="a running Dask scheduler to send the tasks to (implies "
                        "--executor dask; its workers need rhodec-mav and the mission file)")


def _usage_error(message: str) -> None:
    print(f"rhodec-gcs: error: {message}", file=sys.stderr)
    raise SystemExit(2)


def executor_from_args(args: argparse.Namespace) -> Any:
    """The :class:`~rhodec_mav.experiments.parallel.Executor` the options describe; a
    contradiction (``--executor local`` with an address, ``--workers`` with an address) is a
    one-line error, exit status 2; so is ``dask`` without the ``dask`` extra
    (:class:`~rhodec_mav.extras.MissingExtra`)."""
    from rhodec_mav.experiments.parallel import Executor

    address = getattr(args, "dask_address", None)
    kind = getattr(args, "executor", None) or ("dask" if address else "local")
    if address is not None and kind != "dask":
        _usage_error("--dask-address needs --executor dask")
    if address is not None and getattr(args, "workers", None) is not None:
        _usage_error("--workers sets the size of a local pool or cluster; a scheduler given "
                     "by --dask-address has its own workers")
    if kind == "dask":
        from rhodec_mav.extras import require_extra

        require_extra("dask", "distributed", "--executor dask")
    return Executor(kind, address)
