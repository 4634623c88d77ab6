"""Logging for every process (``rhodec-gcs …``, ``rhodec-agent``, ``rhodec-sitl``): the stdlib
:mod:`logging` module with timestamps and levels, as text or JSON Lines.

Every entry point calls :func:`setup_logging` once, from the options :func:`add_log_options`
adds (``--log-level debug|info|warning|error``, ``--log-format text|json``, ``--log-file``).
Records go to stderr and, with a file, to that file too (appended; the file handler keeps every
record of the level, including the ground station's live-view lines, which the stderr handler
leaves to stdout). Loggers are named after their module (``rhodec_mav.runtime.agent``,
``rhodec_mav.runtime.ground_station``, ``rhodec_mav.runtime.world_check``, ``sitl_mock.cli`` …)
so operators can filter by component.

Formats:

* ``text``: ``2026-12-17T10:00:00.123Z INFO rhodec_mav.runtime.agent: agent 1: step 3 …``
  (UTC, ISO 8601 with milliseconds);
* ``json``: one JSON object per line, ``{"time": "2026-12-17T10:00:00.123Z", "level": "INFO",
  "logger": "rhodec_mav.runtime.agent", "message": "…", "agent": 1, "step": 3, "epoch": 1}`` —
  the structured fields are whatever the call passed in ``extra`` (``agent``, ``step``,
  ``epoch``, ``period`` …), plus ``exc`` with the traceback text when there is one.

The live per-step view of ``rhodec-gcs run`` / ``demo`` is not logging: it stays on stdout.
A record with ``extra={"view": True}`` (the ground station's view lines, logged as well) goes
to the log file only.
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
import time
from pathlib import Path
from typing import Any, TextIO

#: The --log-level choices.
LEVELS = ("debug", "info", "warning", "error")
#: The --log-format choices.
FORMATS = ("text", "json")

#: LogRecord attributes that are not structured fields.
_STANDARD = frozenset(vars(logging.LogRecord("", 0, "", 0, "", None, None))) | {
    "message", "asctime", "taskName", "view"}

#: Handlers installed by :func:`setup_logging` (removed by the next call).
_OURS: list[logging.Handler] = []


def _iso(created: float) -> str:
    t = time.gmtime(created)
    return time.strftime("%Y-%m-%dT%H:%M:%S", t) + f".{int(created * 1000) % 1000:03d}Z"


class TextFormatter(logging.Formatter):
    """``TIME LEVEL logger: message`` (UTC, ISO 8601, milliseconds)."""

    def format(self, record: logging.LogRecord) -> str:
        line = f"{_iso(record.created)} {record.levelname} {record.name}: {record.getMessage()}"
        if record.exc_info:
            line += "\n" + self.formatException(record.exc_info)
        return line


class JsonFormatter(logging.Formatter):
    """One JSON object per record: time, level, logger, message and the structured fields
    passed in ``extra`` (values that are not JSON become their ``str``)."""

    def format(self, record: logging.LogRecord) -> str:
        d: dict[str, Any] = {"time": _iso(record.created), "level": record.levelname,
                             "logger": record.name, "message": record.getMessage()}
        for k, v in vars(record).items():
            if k not in _STANDARD and not k.startswith("_"):
                d[k] = v
        if record.exc_info:
            d["exc"] = self.formatException(record.exc_info)
        return json.dumps(d, default=str, ensure_ascii=False)


class _NotView(logging.Filter):
    def filter(self, record: logging.LogRecord) -> bool:
        return not getattr(record, "view", False)


def make_formatter(fmt: str) -> logging.Formatter:
    """The formatter of ``fmt`` ("text" or "json")."""
    if fmt not in FORMATS:
        raise ValueError(f"log format {fmt!r} is not one of {', '.join(FORMATS)}")
    return JsonFormatter() if fmt == "json" else TextFormatter()


def setup_logging(level: str = "info", fmt: str = "text", file: str | Path | None = None,
                  *, stream: TextIO | None = None) -> logging.Logger:
    """Configure the root logger for this process; returns it.

    Parameters
    ----------
    level: "debug", "info", "warning" or "error" (records below it are dropped everywhere).
    fmt: "text" or "json" (module docstring), for stderr and the file alike.
    file: also append the records to this file (its directory is created); None: stderr only.
    stream: the console stream (default ``sys.stderr`` at the time of the call).

    A second call replaces the handlers of the first (tests call the entry points repeatedly).
    Raises ``ValueError`` for an unknown level or format and ``OSError`` when the file cannot be
    opened.
    """
    if level not in LEVELS:
        raise ValueError(f"log level {level!r} is not one of {', '.join(LEVELS)}")
    formatter = make_formatter(fmt)
    root = logging.getLogger()
    for h in _OURS:
        root.removeHandler(h)
        h.close()
    _OURS.clear()
    console = logging.StreamHandler(stream if stream is not None else sys.stderr)
    console.setFormatter(formatter)
    console.addFilter(_NotView())
    handlers: list[logging.Handler] = [console]
    if file is not None:
        path = Path(file)
        path.parent.mkdir(parents=True, exist_ok=True)
        fh = logging.FileHandler(path, encoding="utf-8")
        fh.setFormatter(formatter)
        handlers.append(fh)
    for h in handlers:
        root.addHandler(h)
        _OURS.append(h)
    root.setLevel(getattr(logging, level.upper()))
    logging.captureWarnings(True)
    return root


def add_log_options(p: argparse.ArgumentParser, file_option: bool = True) -> None:
    """Add ``--log-level``, ``--log-format`` and (``file_option``) ``--log-file`` to ``p``."""
    g = p.add_argument_group("logging")
    g.add_argument("--log-level", choices=LEVELS, default="info",
                   help="drop log records below this level (default info)")
    g.add_argument("--log-format", choices=FORMATS, default="text",
                   help="text: 'TIME LEVEL logger: message'; json: one JSON object per line "
                        "with time, level, logger, message and structured fields (default "
                        "text)")
    if file_option:
        g.add_argument("--log-file", metavar="FILE", default=None,
                       help="also append the log records to FILE")


def setup_from_args(args: argparse.Namespace, default_file: str | Path | None = None
                    ) -> logging.Logger:
    """:func:`setup_logging` from the options of :func:`add_log_options` (``--log-file``, else
    ``default_file``)."""
    file = getattr(args, "log_file", None) or default_file
    return setup_logging(getattr(args, "log_level", "info"), getattr(args, "log_format", "text"),
                         file)
