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

Start-up (issue #18): importing this module loads no :mod:`logging` (the formatters are in
:mod:`rhodec_mav.log_formats`). ``rhodec-gcs`` calls :func:`setup_from_args` with
``defer=True``: in a process that has not imported :mod:`logging` and logs to no file, the
setup then happens when :mod:`logging` is first imported (right after its import, before
anything can log) or when a Python warning is first shown, whichever comes first — the
records and warnings come out exactly as with the setup done at once, and a command that
never logs (``solve`` of a benchmark) never loads :mod:`logging` at all.
"""

from __future__ import annotations

import sys
from typing import TYPE_CHECKING, Any, TextIO

if TYPE_CHECKING:
    import argparse
    import logging
    from pathlib import Path

#: The --log-level choices.
LEVELS = ("debug", "info", "warning", "error")
#: The --log-format choices.
FORMATS = ("text", "json")

#: Handlers installed by :func:`setup_logging` (removed by the next call).
_OURS: list[Any] = []


def make_formatter(fmt: str) -> logging.Formatter:
    """The formatter of ``fmt`` ("text" or "json")."""
    if fmt not in FORMATS:
        raise ValueError(f"log format {fmt!r} is not one of {', '.join(FORMATS)}")
    from rhodec_mav.log_formats import JsonFormatter, TextFormatter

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

    A second call replaces the handlers of the first (tests call the entry points repeatedly),
    and a setup still deferred by :func:`setup_from_args` is dropped.
    Raises ``ValueError`` for an unknown level or format and ``OSError`` when the file cannot be
    opened.
    """
    _cancel_deferred()
    if level not in LEVELS:
        raise ValueError(f"log level {level!r} is not one of {', '.join(LEVELS)}")
    formatter = make_formatter(fmt)
    import logging
    from pathlib import Path

    from rhodec_mav.log_formats import NotView

    root = logging.getLogger()
    for h in _OURS:
        root.removeHandler(h)
        h.close()
    _OURS.clear()
    console = logging.StreamHandler(stream if stream is not None else sys.stderr)
    console.setFormatter(formatter)
    console.addFilter(NotView())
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


def setup_from_args(args: argparse.Namespace, default_file: str | Path | None = None,
                    *, defer: bool = False) -> logging.Logger | None:
    """:func:`setup_logging` from the options of :func:`add_log_options` (``--log-file``, else
    ``default_file``).

    With ``defer``, no file and :mod:`logging` not imported yet, the setup waits for the first
    import of :mod:`logging` or the first warning shown (module docstring) and None is
    returned.
    """
    file = getattr(args, "log_file", None) or default_file
    level, fmt = getattr(args, "log_level", "info"), getattr(args, "log_format", "text")
    if defer and file is None and "logging" not in sys.modules:
        if level not in LEVELS:  # the errors of setup_logging, at once
            raise ValueError(f"log level {level!r} is not one of {', '.join(LEVELS)}")
        if fmt not in FORMATS:
            raise ValueError(f"log format {fmt!r} is not one of {', '.join(FORMATS)}")
        _defer(level, fmt)
        return None
    return setup_logging(level, fmt, file)


# ---- the deferred setup ------------------------------------------------------------------------

#: (level, format) of the setup waiting for logging's first import; None: none waits.
_DEFERRED: tuple[str, str] | None = None
#: warnings.showwarning as it was when the setup was deferred.
_SHOWWARNING: Any = None


class _SetUpOnImport:
    """A ``sys.meta_path`` finder that runs the deferred setup right after :mod:`logging`'s
    first import (its spec is the next finders'; only its loader's ``exec_module`` is
    wrapped)."""

    def find_spec(self, name: str, path: object = None, target: object = None) -> Any:
        if name != "logging" or _DEFERRED is None:
            return None
        _remove_finder()
        import importlib.util

        spec = importlib.util.find_spec(name)
        loader = spec.loader if spec is not None else None
        if loader is None or not hasattr(loader, "exec_module"):
            _run_deferred()  # (no loader to wrap: set up now; logging is imported meanwhile)
            return spec
        exec_module = loader.exec_module

        def exec_then_set_up(module: object) -> None:
            exec_module(module)
            _run_deferred()

        loader.exec_module = exec_then_set_up  # type: ignore[method-assign]
        return spec


_FINDER = _SetUpOnImport()


def _showwarning_deferred(message: Any, category: Any, filename: str, lineno: int,
                          file: Any = None, line: str | None = None) -> None:
    """warnings.showwarning while the setup waits: set up (import logging), then show the
    warning as the setup's ``captureWarnings`` does."""
    import logging  # (runs the deferred setup, which restores the original showwarning)

    show = getattr(logging, "_showwarning", None) or _SHOWWARNING
    show(message, category, filename, lineno, file, line)


def _defer(level: str, fmt: str) -> None:
    global _DEFERRED, _SHOWWARNING
    import warnings

    _DEFERRED = (level, fmt)
    if warnings.showwarning is not _showwarning_deferred:
        _SHOWWARNING = warnings.showwarning
        warnings.showwarning = _showwarning_deferred
    if _FINDER not in sys.meta_path:
        sys.meta_path.insert(0, _FINDER)


def _remove_finder() -> None:
    while _FINDER in sys.meta_path:
        sys.meta_path.remove(_FINDER)


def _cancel_deferred() -> None:
    """Drop a deferred setup: the finder, and warnings.showwarning back as it was."""
    global _DEFERRED
    _DEFERRED = None
    _remove_finder()
    import warnings

    if warnings.showwarning is _showwarning_deferred:
        warnings.showwarning = _SHOWWARNING


def _run_deferred() -> None:
    if _DEFERRED is not None:
        level, fmt = _DEFERRED
        setup_logging(level, fmt)  # (cancels the deferral first)


def __getattr__(name: str) -> Any:  # the formatters' old home (rhodec_mav.log_formats)
    if name in ("TextFormatter", "JsonFormatter"):
        from rhodec_mav import log_formats

        return getattr(log_formats, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
