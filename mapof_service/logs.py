"""Structured, journald-friendly logging: one line per event, ``key=value`` fields.

Use ``log_event(logger, "event_name", key=value, ...)``; the formatter prints
``LEVEL logger event=event_name key=value ...`` on one line (no timestamp by default: journald and
the systemd unit add their own). Values with spaces or quotes are JSON-quoted so a line always
parses back with ``shlex.split``.
"""

from __future__ import annotations

import json
import logging
import sys
from collections.abc import Mapping
from typing import Any

_FIELDS_ATTR = "mapof_fields"


def _format_value(value: object) -> str:
    if isinstance(value, float):
        text = f"{value:.6g}"
    elif isinstance(value, str):
        text = value
    else:
        text = str(value)
    if text == "" or any(ch in text for ch in ' "=\n\t'):
        return json.dumps(text)
    return text


def format_fields(fields: Mapping[str, object]) -> str:
    """Render ``fields`` as space-separated ``key=value`` pairs, quoting where needed."""
    return " ".join(f"{key}={_format_value(value)}" for key, value in fields.items())


def log_event(
    logger: logging.Logger, event: str, level: int = logging.INFO, **fields: object
) -> None:
    """Log one structured event: ``event=<event>`` followed by the fields."""
    if not logger.isEnabledFor(level):
        return
    all_fields = {"event": event, **fields}
    extra: dict[str, Any] = {_FIELDS_ATTR: all_fields}
    logger.log(level, "%s", format_fields(all_fields), extra=extra)


class StructuredFormatter(logging.Formatter):
    """Format records as ``LEVEL logger key=value ...``; plain records become ``msg="..."``."""

    def __init__(self, *, with_time: bool = False) -> None:
        super().__init__()
        self._with_time = with_time

    def format(self, record: logging.LogRecord) -> str:
        """Return the one-line rendering of ``record`` (exceptions appended as a quoted field)."""
        fields: dict[str, object] = getattr(record, _FIELDS_ATTR, None) or {
            "msg": record.getMessage()
        }
        head = f"{record.levelname} {record.name}"
        if self._with_time:
            head = f"{self.formatTime(record)} {head}"
        line = f"{head} {format_fields(fields)}"
        if record.exc_info:
            line += " exc=" + json.dumps(self.formatException(record.exc_info))
        return line


def configure_logging(level: str = "INFO", *, with_time: bool = False) -> None:
    """Install the structured formatter on the root logger (stderr), replacing other handlers."""
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(StructuredFormatter(with_time=with_time))
    root = logging.getLogger()
    for old in list(root.handlers):
        root.removeHandler(old)
    root.addHandler(handler)
    root.setLevel(level.upper())
