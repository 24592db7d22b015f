"""structlog set-up: JSON lines for journald and files, readable console output on a TTY.

Flight context (mode, phase, vehicle id) is bound once with `bind_flight_context` and then
carried by every log line, from every task, through contextvars.
"""

from __future__ import annotations

import logging
import sys
from typing import Any, TextIO

import structlog

_LEVELS = {
    "debug": logging.DEBUG,
    "info": logging.INFO,
    "warning": logging.WARNING,
    "error": logging.ERROR,
}


class _Stderr:
    """Whatever sys.stderr is when a line is written (test runners and daemons swap it; a
    stream captured at configuration time may be closed by then)."""

    def write(self, text: str) -> int:
        return sys.stderr.write(text)

    def flush(self) -> None:
        sys.stderr.flush()

    def isatty(self) -> bool:
        return sys.stderr.isatty()


def configure_logging(
    level: str = "info", json_output: bool | None = None, stream: TextIO | None = None
) -> None:
    """JSON lines unless `stream` (stderr by default) is a terminal, or as forced."""
    out: Any = stream or _Stderr()
    if json_output is None:
        json_output = not out.isatty()
    processors: list[Any] = [
        structlog.contextvars.merge_contextvars,
        structlog.processors.add_log_level,
        structlog.processors.TimeStamper(fmt="iso", utc=True),
        structlog.processors.StackInfoRenderer(),
    ]
    if json_output:
        processors += [structlog.processors.format_exc_info, structlog.processors.JSONRenderer()]
    else:
        processors.append(structlog.dev.ConsoleRenderer(colors=out.isatty()))
    structlog.configure(
        processors=processors,
        wrapper_class=structlog.make_filtering_bound_logger(_LEVELS[level]),
        logger_factory=structlog.PrintLoggerFactory(file=out),
        cache_logger_on_first_use=False,
    )


def bind_flight_context(**values: Any) -> None:
    """Bind e.g. mode=..., phase=..., vehicle_id=... to every later log line."""
    structlog.contextvars.bind_contextvars(**values)


def clear_flight_context() -> None:
    structlog.contextvars.clear_contextvars()


def get_logger(name: str) -> Any:
    return structlog.get_logger(name)
