"""The log formatters of :mod:`rhodec_mav.logs` (``text`` and ``json``, formats described
there), in their own module so that ``rhodec_mav.logs`` loads no :mod:`logging` until a
process logs (start-up time, issue #18)."""

from __future__ import annotations

import json
import logging
import re
import time
from typing import Any

#: LogRecord attributes that are not structured fields.
_STANDARD = frozenset(vars(logging.LogRecord("", 0, "", 0, "", None, None))) | {
    "message", "asctime", "taskName", "view"}


#: The start of a line either formatter writes (text: ``TIME LEVEL``; json: ``{``), to tell a
#: process's log records from other output on the same stream (``rhodec-gcs demo``).
RECORD_LINE = re.compile(
    r"^(\{|\d{4}-\d\d-\d\dT\d\d:\d\d:\d\d\.\d{3}Z (DEBUG|INFO|WARNING|ERROR|CRITICAL) )")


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


class NotView(logging.Filter):
    """Drops the records logged with ``extra={"view": True}`` (the console has them)."""

    def filter(self, record: logging.LogRecord) -> bool:
        return not getattr(record, "view", False)
