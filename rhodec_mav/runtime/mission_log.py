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
from collections import deque
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path
from typing import Any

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
        if all(type(v) is int for v in value):  # fast path: a decision rule (8 MAVs: 37 k ints)
            return list(value)
        return [_clean(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):  # NaN, ±inf: not JSON
        return None
    return value


#: The system calls the log writes with (tests replace them to inject ENOSPC / EIO).
_os_write = os.write
_os_fsync = os.fsync
#: Seconds between two attempts to write the backlog while the log cannot be written.
RETRY_INTERVAL = 0.25
#: Most bytes of records kept in memory while the log cannot be written; beyond it new records
#: are counted as dropped (the ones already in the file are never touched).
MAX_BACKLOG_BYTES = 256 * 1024 * 1024


def _warn(line: str) -> None:
    import sys

    print(line, file=sys.stderr, flush=True)


class MissionLog:
    """Append-only JSON Lines writer (see module docstring for ``sync``).

    A write the operating system refuses (``ENOSPC``, ``EIO``, ``EDQUOT``, … — any OSError)
    does not raise: the record stays in an in-memory backlog, in order, with its seq; the log
    is *degraded* (:attr:`degraded`, :meth:`state`), one line says so on ``report``
    (default: stderr), and every later :meth:`write` / :meth:`sync` retries the backlog at
    most every :data:`RETRY_INTERVAL` s, resuming a partly written line where it stopped, so
    the file gets every record exactly once once the disk takes writes again (one more line
    says so). What is already in the file is never rewritten. The backlog is bounded by
    :data:`MAX_BACKLOG_BYTES` (records beyond it are counted in :attr:`dropped`).
    :func:`iter_records` on a degraded log yields the file's records and then the backlog's,
    so the ground station keeps planning and summarising from memory.

    Parameters
    ----------
    path: the log file (created, with its parent directories).
    sync: ``always`` | ``batch`` | ``never`` (module docstring).
    exist_ok: append to a non-empty file (a restart) instead of refusing it.
    report: where the one-line degraded / recovered notices go (default: stderr).
    """

    def __init__(self, path: str | Path, *, sync: str = "always", exist_ok: bool = False,
                 report: Callable[[str], None] | None = None) -> None:
        if sync not in ("always", "batch", "never"):
            raise MissionLogError(f"sync must be always, batch or never, got {sync!r}")
        self.path = Path(path)
        if self.path.exists() and self.path.stat().st_size > 0 and not exist_ok:
            raise MissionLogError(f"mission log {self.path} already exists; choose a new path")
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._fd: int | None = os.open(self.path, os.O_WRONLY | os.O_APPEND | os.O_CREAT,
                                           0o644)
        except OSError as exc:
            raise MissionLogError(f"mission log {self.path}: {exc.strerror or exc}") from None
        self._sync = sync
        self._dirty = False
        self._seq = 0
        self._lock = threading.RLock()
        self._report = report or _warn
        #: (seq, line) of the records not (completely) in the file yet, oldest first
        self._backlog: deque[tuple[int, bytes]] = deque()
        self._backlog_bytes = 0
        self._written = 0  # bytes of _backlog[0] already in the file
        self._next_try = 0.0
        #: the OSError text while the log cannot be written (None: healthy)
        self.degraded: str | None = None
        self.failures = 0  # write / fsync calls that failed
        self.dropped = 0  # records not kept (backlog full)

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

    def state(self) -> dict[str, Any]:
        """``{"degraded": bool, "pending": records not in the file, "dropped": n, "error":
        the OSError text or None}`` (the ground station's status and policy packets carry
        ``degraded``)."""
        with self._lock:
            return {"degraded": self.degraded is not None, "pending": len(self._backlog),
                    "dropped": self.dropped, "error": self.degraded}

    def write(self, kind: str, **fields: Any) -> int:  # noqa: ANN401
        """Append one record; returns its seq. Durable once this returns unless the log is
        degraded (then it is in the backlog, written by a later retry)."""
        with self._lock:
            if self._fd is None:
                raise MissionLogError(f"mission log {self.path} is closed")
            seq = self._seq
            self._seq += 1
            rec = {"seq": seq, "t": time.time(), "kind": kind} | _clean(fields)
            line = (json.dumps(rec, separators=(",", ":"), allow_nan=False) + "\n").encode()
            if self._backlog_bytes + len(line) > MAX_BACKLOG_BYTES:
                self.dropped += 1
                return seq
            self._backlog.append((seq, line))
            self._backlog_bytes += len(line)
            if self.degraded is None or time.monotonic() >= self._next_try:
                if self._drain() and self._sync == "always":
                    self._fsync()
                elif self._sync != "always":
                    self._dirty = True
            return seq

    def _drain(self) -> bool:
        """Write the backlog (lock held); True when it is empty afterwards."""
        assert self._fd is not None
        while self._backlog:
            seq, line = self._backlog[0]
            try:
                n = _os_write(self._fd, line[self._written:])
            except OSError as exc:
                self._failed(exc)
                return False
            self._written += n
            if self._written == len(line):
                self._backlog.popleft()
                self._backlog_bytes -= len(line)
                self._written = 0
        if self.degraded is not None and not self._failed_fsync:
            self._recovered()
        return True

    _failed_fsync = False

    def _fsync(self) -> None:
        assert self._fd is not None
        try:
            _os_fsync(self._fd)
        except OSError as exc:
            self._failed_fsync = True
            self._failed(exc)
            return
        if self._failed_fsync:
            self._failed_fsync = False
            if not self._backlog:
                self._recovered()

    def _failed(self, exc: OSError) -> None:
        self.failures += 1
        self._next_try = time.monotonic() + RETRY_INTERVAL
        if self.degraded is None:
            self.degraded = exc.strerror or str(exc)
            self._report(f"rhodec-gcs: warning: mission log {self.path}: write failed "
                         f"({self.degraded}); planning continues from memory, retrying every "
                         f"{RETRY_INTERVAL:g} s ({len(self._backlog)} record(s) pending)")

    def _recovered(self) -> None:
        self._report(f"rhodec-gcs: mission log {self.path}: writable again after "
                     f"{self.failures} failed attempt(s); every pending record written"
                     + (f", {self.dropped} dropped (backlog full)" if self.dropped else ""))
        self.degraded = None

    def sync(self) -> None:
        """Retry the backlog if due, then fsync what was written since the last sync (no-op
        if nothing was)."""
        with self._lock:
            if self._fd is None:
                return
            if self._backlog and time.monotonic() >= self._next_try:
                self._dirty |= self._drain()
            if self._dirty and self._sync != "never" and not self._backlog:
                self._fsync()
            self._dirty = False

    def pending_records(self) -> list[dict[str, Any]]:
        """The records not (completely) in the file yet, oldest first."""
        with self._lock:
            return [json.loads(line) for _, line in self._backlog]

    def close(self, wait: float = 5.0) -> None:
        """Write what is pending (retrying up to ``wait`` s while the log is degraded), fsync
        and close; records still not written are reported in one line."""
        deadline = time.monotonic() + wait
        while True:
            self.sync()
            with self._lock:
                left = len(self._backlog)
            if not left or time.monotonic() >= deadline:
                break
            time.sleep(RETRY_INTERVAL)
        with self._lock:
            fd, self._fd = self._fd, None
        if left:
            self._report(f"rhodec-gcs: error: mission log {self.path}: {left} record(s) could "
                         f"not be written ({self.degraded}); the log is incomplete")
        if fd is not None:
            os.close(fd)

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
    if isinstance(log, MissionLog) and log.degraded is not None:
        # the file's records up to the backlog, then the backlog's (the file is append-only)
        pending = log.pending_records()
        first = pending[0]["seq"] if pending else None
        for rec in iter_records(path, kinds):
            if first is None or rec["seq"] < first:
                yield rec
        yield from (r for r in pending if wanted is None or r["kind"] in wanted)
        return
    # MissionLog writes "seq", "t", "kind" first: a line whose first 120 bytes do not name a
    # wanted kind is skipped without parsing it.
    needles = None if wanted is None else [f'"{k}"'.encode() for k in wanted]
    if path.exists() and not path.is_file():
        return  # a device (--log /dev/full, /dev/null) or FIFO holds no records to read back
    try:
        fh = open(path, "rb")  # noqa: SIM115 - closed below (generator)
    except OSError as exc:
        raise MissionLogError(f"{path}: cannot read ({exc.strerror})") from None
    with fh:
        for raw in fh:
            if needles is not None and not any(n in raw[:120] for n in needles):
                continue
            try:
                rec = _parse_line(raw)
            except (UnicodeDecodeError, ValueError, RecursionError):
                continue
            if (wanted is None or rec.get("kind") in wanted) and not check_record(rec):
                yield rec


class _NonFinite(ValueError):
    pass


def _no_constant(name: str) -> float:
    raise _NonFinite(name)


def _finite_float(text: str) -> float:
    v = float(text)
    if not math.isfinite(v):
        raise _NonFinite(text[:20])
    return v


def _parse_line(raw: bytes) -> dict[str, Any]:
    """One log line: a JSON object with a ``kind``; NaN, Infinity and overflowing numbers
    (``1e999``) raise :class:`_NonFinite`."""
    rec = json.loads(raw.decode("utf-8"), parse_constant=_no_constant,
                     parse_float=_finite_float)
    if not isinstance(rec, dict) or "kind" not in rec:
        raise ValueError("not a record")
    return rec


def _is_int(v: object) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _is_num(v: object) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool)


def _numbers(v: object) -> bool:
    return isinstance(v, list) and all(_is_num(x) for x in v)


#: Per record kind: field → check, for the fields replay and a restart compute with.
_RECORD_CHECKS: dict[str, dict[str, Any]] = {
    "step": {"step": _is_int, "belief": _numbers, "rho": _is_num, "used": dict.__instancecheck__},
    "period": {"period": _is_int, "belief": _numbers, "used": dict.__instancecheck__},
    "policy": {"epoch": _is_int, "start_step": _is_int, "belief": _numbers,
               "policy": dict.__instancecheck__},
    "packet": {"key": str.__instancecheck__, "accepted": bool.__instancecheck__},
    "header": {"mission": str.__instancecheck__, "b0": _numbers},
}


def check_record(rec: dict[str, Any]) -> str:
    """'' when ``rec`` has a valid seq and kind and the fields of its kind that it has are of
    the right type (a step written as a string, a belief holding null are refused); else
    what is wrong."""
    if not _is_int(rec.get("seq")) or not isinstance(rec.get("kind"), str):
        return "seq must be an integer and kind a string"
    for key, ok in _RECORD_CHECKS.get(rec["kind"], {}).items():
        if key in rec and not ok(rec[key]):
            return f"field {key!r} = {json.dumps(rec[key])[:40]} has the wrong type"
    return ""  # (a missing field is for the reader to report: replay names it)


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
            rec = _parse_line(raw)
        except _NonFinite as exc:
            raise MissionLogError(f"{p}:{n}: {exc} in a record (a mission log never holds "
                                  "NaN or infinity)") from None
        except (UnicodeDecodeError, ValueError, RecursionError):
            torn = n == len(lines) and not data.endswith(b"\n")
            what = "torn last line (killed mid-write)" if torn else "unreadable line"
            problems.append(f"{p}:{n}: {what}")
            continue
        bad = check_record(rec)
        if bad:
            raise MissionLogError(f"{p}:{n}: malformed {rec.get('kind')!r:.20} record: {bad}")
        records.append(rec)
    if not records or records[0].get("kind") != "header":
        raise MissionLogError(f"{p}: not a rhodec-mav mission log (no header record)")
    if records[0].get("log_version") != LOG_VERSION:
        raise MissionLogError(f"{p}: log version {records[0].get('log_version')!r}, this "
                              f"version reads {LOG_VERSION}")
    return records, problems
