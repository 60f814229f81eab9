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
from collections import OrderedDict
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
    ``interval_s``; info and debug pass untouched. It remembers at most ``max_keys`` sources,
    forgetting the least recently seen (with its count of dropped events) first, so one-off
    events cannot grow it without bound."""

    def __init__(self, interval_s: float, clock: Callable[[], float] = time.monotonic,
                 max_keys: int = 4096) -> None:
        self.interval_s = interval_s
        self.max_keys = max_keys
        self._clock = clock
        # key -> (time let through, events dropped since), least recently seen first
        self._seen: OrderedDict[tuple[object, ...], tuple[float, int]] = OrderedDict()

    def __len__(self) -> int:
        return len(self._seen)

    def __call__(
        self, _logger: object, method: str, event: MutableMapping[str, Any]
    ) -> MutableMapping[str, Any]:
        if self.interval_s <= 0 or method not in ("warning", "error", "exception", "critical"):
            return event
        key = (event.get("event"), *(event.get(k) for k in _KEYS))
        now = self._clock()
        seen = self._seen.get(key)
        if seen is not None:
            self._seen.move_to_end(key)
            last, dropped = seen
            if now - last < self.interval_s:
                self._seen[key] = (last, dropped + 1)
                raise structlog.DropEvent
            if dropped:
                event["suppressed"] = dropped
        self._seen[key] = (now, 0)
        while len(self._seen) > self.max_keys:
            self._seen.popitem(last=False)
        return event


def configure(
    stream: TextIO | None = None,
    *,
    fmt: str = "json",
    level: int = logging.INFO,
    rate_limit_s: float = 0.0,
    cache: bool = False,
) -> None:
    """Send events to ``stream`` (the current stderr by default; the service passes stdout so
    the journal gets them) as JSON lines or in the console form. ``cache``: each logger keeps
    the configuration it was first used with (the vehicle process, configured once before its
    frame loop, so that a log call there does not build its logger afresh); a later
    :func:`configure` then no longer reaches loggers already used."""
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
        cache_logger_on_first_use=cache,
    )


def stdout() -> TextIO:
    """The current stdout as a stream for :func:`configure`."""
    return _CurrentStream("stdout")  # type: ignore[return-value]
