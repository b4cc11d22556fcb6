"""Structured logging: one structlog configuration for every process.

Logs go to stderr, as key=value lines by default or JSON lines when
``MINIBUS_LOG_FORMAT=json``; ``MINIBUS_LOG_LEVEL`` (default ``info``) sets the level.
Tests use :func:`structlog.testing.capture_logs` to assert on events.
"""

from __future__ import annotations

import logging
import os
import sys
from typing import Any, TextIO, cast

import structlog

#: what :func:`get_logger` returns (and what the bus takes as its ``log``)
Logger = structlog.typing.FilteringBoundLogger

_configured = False


class _Stderr:
    """Whatever ``sys.stderr`` is when a line is written, not when logging was configured
    (a host that swaps it, such as pytest's capture, would leave structlog a closed file)."""

    def write(self, text: str) -> int:
        return sys.stderr.write(text)

    def flush(self) -> None:
        sys.stderr.flush()


def configure(level: str | None = None, fmt: str | None = None) -> None:
    """Configure structlog once per process (idempotent)."""
    global _configured
    if _configured:
        return
    level = (level or os.environ.get("MINIBUS_LOG_LEVEL", "info")).upper()
    fmt = fmt or os.environ.get("MINIBUS_LOG_FORMAT", "console")
    renderer = (
        structlog.processors.JSONRenderer()
        if fmt == "json"
        else structlog.dev.ConsoleRenderer(colors=False, exception_formatter=structlog.dev.plain_traceback)
    )
    structlog.configure(
        processors=[
            structlog.contextvars.merge_contextvars,
            structlog.processors.add_log_level,
            structlog.processors.TimeStamper(fmt="iso", utc=True),
            structlog.processors.StackInfoRenderer(),
            structlog.processors.format_exc_info if fmt == "json" else (lambda _l, _m, e: e),
            renderer,
        ],
        wrapper_class=structlog.make_filtering_bound_logger(getattr(logging, level, logging.INFO)),
        # structlog calls only write() and flush() of its file
        logger_factory=structlog.PrintLoggerFactory(cast(TextIO, _Stderr())),
        cache_logger_on_first_use=False,
    )
    _configured = True


def get_logger(**bound: Any) -> Logger:
    """A structlog logger with ``bound`` keys (e.g. ``service=..., robot_id=...``)."""
    logger: Logger = structlog.get_logger().bind(**bound)
    return logger
