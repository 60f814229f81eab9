"""Where log events go: JSON lines (for the journal) or a console form for a person.

structlog key-value events, one per line. The service writes JSON lines to stdout, which
systemd's journal keeps; ``--log-format console`` is for a person at a terminal. Repeated
warnings and errors are rate-limited: the same event from the same device is let through at
most once per ``rate_limit_s``; the next one that passes carries ``suppressed=N``, the count of
those dropped in between, so a flapping device neither floods the journal nor goes unnoticed.
"""

from __future__ import annotations

import logging
import sys
import time
from collections.abc import Callable, MutableMapping
from typing import Any, TextIO

import structlog

FORMATS = ("json", "console")
_KEYS = ("device", "bus", "scanner", "input")  # what tells one source of an event from another


class _CurrentStream:
    """Writes to whatever ``sys.stderr``/``sys.stdout`` is at the time of the write (pytest
    swaps them)."""

    def __init__(self, name: str) -> None:
        self.name = name

    def write(self, text: str) -> int:
        return getattr(sys, self.name).write(text)  # type: ignore[no-any-return]

    def flush(self) -> None:
        getattr(sys, self.name).flush()


class RateLimiter:
    """A structlog processor: warnings and errors of one (event, source) at most once per
    ``interval_s``; info and debug pass untouched."""

    def __init__(self, interval_s: float, clock: Callable[[], float] = time.monotonic) -> None:
        self.interval_s = interval_s
        self._clock = clock
        self._last: dict[tuple[object, ...], float] = {}
        self._dropped: dict[tuple[object, ...], int] = {}

    def __call__(
        self, _logger: object, method: str, event: MutableMapping[str, Any]
    ) -> MutableMapping[str, Any]:
        if self.interval_s <= 0 or method not in ("warning", "error", "exception", "critical"):
            return event
        key = (event.get("event"), *(event.get(k) for k in _KEYS))
        now = self._clock()
        last = self._last.get(key)
        if last is not None and now - last < self.interval_s:
            self._dropped[key] = self._dropped.get(key, 0) + 1
            raise structlog.DropEvent
        self._last[key] = now
        dropped = self._dropped.pop(key, 0)
        if dropped:
            event["suppressed"] = dropped
        if len(self._last) > 4096:  # many one-off events: forget the oldest
            self._last.pop(next(iter(self._last)))
        return event


def configure(
    stream: TextIO | None = None,
    *,
    fmt: str = "json",
    level: int = logging.INFO,
    rate_limit_s: float = 0.0,
) -> None:
    """Send events to ``stream`` (the current stderr by default; the service passes stdout so
    the journal gets them) as JSON lines or in the console form."""
    if fmt not in FORMATS:
        raise ValueError(f"log format {fmt!r}: allowed are {', '.join(FORMATS)}")
    renderer: Any = (
        structlog.processors.JSONRenderer()
        if fmt == "json"
        else structlog.dev.ConsoleRenderer(colors=False)
    )
    processors: list[Any] = [structlog.processors.add_log_level]
    if rate_limit_s > 0:
        processors.append(RateLimiter(rate_limit_s))
    processors += [
        structlog.processors.TimeStamper(fmt="iso", utc=True),
        structlog.processors.format_exc_info if fmt == "json" else structlog.dev.set_exc_info,
        renderer,
    ]
    structlog.configure(
        processors=processors,
        wrapper_class=structlog.make_filtering_bound_logger(level),
        logger_factory=structlog.PrintLoggerFactory(file=stream or _CurrentStream("stderr")),
        cache_logger_on_first_use=False,
    )


def stdout() -> TextIO:
    """The current stdout as a stream for :func:`configure`."""
    return _CurrentStream("stdout")  # type: ignore[return-value]
