"""The ground station's durable mission log: JSON Lines, append-only, flushed and fsync'd.

Every record is one line ``{"seq": n, "t": unix_time, "kind": ..., ...}`` written with a single
``write`` of the whole line and flushed to the operating system before the call returns, so a
record that was logged survives a kill of the process. ``os.fsync`` makes it survive a crash of
the machine too: with ``sync="always"`` after every record; with ``sync="batch"`` (the ground
station's choice) when :meth:`MissionLog.sync` is called, which the ground station does once per
batch of events it has handled (every poll, ≤ 20 ms) — so the fsyncs are not on the
history-in → policy-out path. A kill in the middle of a write can leave at most one torn last
line, which :func:`read_log` reports and skips.

Record kinds (fields besides seq, t, kind):

* ``header`` — mission (name, file, horizon, c, steps, seed, objective), the model description,
  b0, the runtime settings and the log version;
* ``packet`` — every packet received: ``key``, ``packet`` (its JSON text), ``accepted`` and, for
  rejected ones, ``reason`` and ``error`` (the payload is kept as ``raw``, escaped and cut to
  1 KiB);
* ``alive`` — a liveliness change of an agent;
* ``period`` — a communication period closed: ``period``, ``start_step``, ``used`` (agent id →
  log seq of the history packet used, or null when the history was missing and marginalised),
  ``reason`` (all | deadline), the prior and posterior ``belief``, ``probability``;
* ``policy`` — a policy published: ``epoch``, ``start_step``, ``belief`` it was planned from,
  ``policy`` (policy.py's JSON), ``value``, ``upper_bound``, ``stats`` (planner statistics,
  solve seconds, latency);
* ``step`` — a step closed for the monitor: ``step``, ``used`` (agent id → log seq of the status
  packet, or null: the agent did not report and counts as camera without an observation),
  ``actions``, ``observations``, ``belief`` b_t, ``entropy_bits``, ``rho``;
* ``restart`` — the ground station was restarted and rebuilt its state from this log
  (:meth:`MissionLog.resume`, ``GroundStation.resume``): ``epoch``, ``next_period``,
  ``next_step``; the records before it are not repeated after it;
* ``summary`` — the final summary printed by ``rhodec-gcs run`` (and recomputed by replay).

The log is the ground station's only record of the mission's history: the running process
keeps just its current state (``GroundStation``), and whatever needs the whole history — the
final summary, ``rhodec-gcs replay``, a restart — reads it back from here (:func:`iter_records`
streams a log without holding it in memory). :class:`MemoryLog` is the stand-in of a ground
station that runs without a log file (unit tests): it keeps every record in memory.
"""

from __future__ import annotations

import json
import math
import os
import threading
import time
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import IO, Any

LOG_VERSION = 1


class MissionLogError(ValueError):
    """The log file cannot be written or read."""


def _clean(value: Any) -> Any:  # noqa: ANN401
    import numpy as np

    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, dict):
        return {str(k): _clean(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_clean(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):  # NaN, ±inf: not JSON
        return None
    return value


class MissionLog:
    """Append-only JSON Lines writer (see module docstring for ``sync``)."""

    def __init__(self, path: str | Path, *, sync: str = "always", exist_ok: bool = False
                 ) -> None:
        if sync not in ("always", "batch", "never"):
            raise MissionLogError(f"sync must be always, batch or never, got {sync!r}")
        self.path = Path(path)
        if self.path.exists() and self.path.stat().st_size > 0 and not exist_ok:
            raise MissionLogError(f"mission log {self.path} already exists; choose a new path")
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._fh: IO[bytes] | None = open(self.path, "ab")  # noqa: SIM115 - closed in close()
        except OSError as exc:
            raise MissionLogError(f"mission log {self.path}: {exc.strerror or exc}") from None
        self._sync = sync
        self._dirty = False
        self._seq = 0
        self._lock = threading.Lock()

    @classmethod
    def resume(cls, path: str | Path, *, sync: str = "batch"
               ) -> tuple[MissionLog, list[dict[str, Any]], list[str]]:
        """Reopen an existing log to append to it: (log, its records, problems).

        A torn last line (the writer was killed mid-write) is cut off first, so the next
        record starts on a line of its own; numbering continues after the last record."""
        p = Path(path)
        records, problems = read_log(p)
        data = p.read_bytes()
        if data and not data.endswith(b"\n"):
            cut = data.rfind(b"\n") + 1
            with open(p, "r+b") as fh:
                fh.truncate(cut)
                fh.flush()
                os.fsync(fh.fileno())
        log = cls(p, sync=sync, exist_ok=True)
        log._seq = max(int(r.get("seq", -1)) for r in records) + 1
        return log, records, problems

    def write(self, kind: str, **fields: Any) -> int:  # noqa: ANN401
        """Append one record; returns its seq (durable once this returns)."""
        with self._lock:
            if self._fh is None:
                raise MissionLogError(f"mission log {self.path} is closed")
            seq = self._seq
            self._seq += 1
            rec = {"seq": seq, "t": time.time(), "kind": kind} | _clean(fields)
            line = json.dumps(rec, separators=(",", ":"), allow_nan=False) + "\n"
            self._fh.write(line.encode())
            self._fh.flush()
            if self._sync == "always":
                os.fsync(self._fh.fileno())
            else:
                self._dirty = True
            return seq

    def sync(self) -> None:
        """fsync what was written since the last sync (no-op if nothing was)."""
        with self._lock:
            if self._fh is not None and self._dirty and self._sync != "never":
                os.fsync(self._fh.fileno())
            self._dirty = False

    def close(self) -> None:
        self.sync()
        with self._lock:
            fh, self._fh = self._fh, None
        if fh is not None:
            fh.close()

    def __enter__(self) -> MissionLog:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class MemoryLog:
    """A mission log kept in memory (a ground station without a log file): the same
    :meth:`write` / :meth:`sync` / :meth:`close` as :class:`MissionLog`, the records in
    :attr:`records`. It grows with the mission; meant for unit tests."""

    path: Path | None = None

    def __init__(self) -> None:
        self.records: list[dict[str, Any]] = []
        self._lock = threading.Lock()

    def write(self, kind: str, **fields: Any) -> int:  # noqa: ANN401
        """Append one record (JSON-clean, as the file log would store it); returns its seq."""
        with self._lock:
            seq = len(self.records)
            self.records.append(json.loads(json.dumps(
                {"seq": seq, "t": time.time(), "kind": kind} | _clean(fields),
                allow_nan=False)))
            return seq

    def sync(self) -> None:
        """Nothing to make durable."""

    def close(self) -> None:
        """Nothing to close."""


def iter_records(log: str | Path | MissionLog | MemoryLog, kinds: Iterable[str] | None = None
                 ) -> Iterator[dict[str, Any]]:
    """The complete records of a log, in order, optionally only those of some ``kinds``,
    streamed line by line (a file log is never held in memory as a whole). Torn or
    unreadable lines are skipped (:func:`read_log` reports them). A :class:`MissionLog` is
    read from its file: every record it wrote is there (each write is flushed)."""
    wanted = None if kinds is None else frozenset(kinds)
    if isinstance(log, MemoryLog):
        with log._lock:
            records = list(log.records)
        yield from (r for r in records if wanted is None or r["kind"] in wanted)
        return
    path = log.path if isinstance(log, MissionLog) else Path(log)
    if path is None:
        return
    # MissionLog writes "seq", "t", "kind" first: a line whose first 120 bytes do not name a
    # wanted kind is skipped without parsing it.
    needles = None if wanted is None else [f'"{k}"'.encode() for k in wanted]
    try:
        fh = open(path, "rb")  # noqa: SIM115 - closed below (generator)
    except OSError as exc:
        raise MissionLogError(f"{path}: cannot read ({exc.strerror})") from None
    with fh:
        for raw in fh:
            if needles is not None and not any(n in raw[:120] for n in needles):
                continue
            try:
                rec = json.loads(raw.decode("utf-8"))
            except (UnicodeDecodeError, ValueError):
                continue
            if isinstance(rec, dict) and (wanted is None or rec.get("kind") in wanted):
                yield rec


def read_log(path: str | Path) -> tuple[list[dict[str, Any]], list[str]]:
    """(records, problems): every complete record in order; ``problems`` names torn or
    unparsable lines (at most the last line of a killed run)."""
    p = Path(path)
    try:
        data = p.read_bytes()
    except FileNotFoundError:
        raise MissionLogError(f"{p}: no such mission log") from None
    except OSError as exc:
        raise MissionLogError(f"{p}: cannot read ({exc.strerror})") from None
    records: list[dict[str, Any]] = []
    problems: list[str] = []
    lines = data.split(b"\n")
    for n, raw in enumerate(lines, 1):
        if not raw.strip():
            continue
        try:
            rec = json.loads(raw.decode("utf-8"))
            if not isinstance(rec, dict) or "kind" not in rec:
                raise ValueError("not a record")
        except (UnicodeDecodeError, ValueError):
            torn = n == len(lines) and not data.endswith(b"\n")
            what = "torn last line (killed mid-write)" if torn else "unreadable line"
            problems.append(f"{p}:{n}: {what}")
            continue
        records.append(rec)
    if not records or records[0].get("kind") != "header":
        raise MissionLogError(f"{p}: not a rhodec-mav mission log (no header record)")
    if records[0].get("log_version") != LOG_VERSION:
        raise MissionLogError(f"{p}: log version {records[0].get('log_version')!r}, this "
                              f"version reads {LOG_VERSION}")
    return records, problems
