"""Where log events go: JSON lines (for the journal) or a console form for a person.

structlog key-value events, one per line. The service writes JSON lines to stdout, which
systemd's journal keeps; ``--log-format console`` is for a person at a terminal. Repeated
warnings and errors are rate-limited: the same event from the same device is let through at
most once per ``rate_limit_s``; the next one that passes carries ``suppressed=N``, the count of
those dropped in between, so a flapping device neither floods the journal nor goes unnoticed.

**The journal.** Where the stream is the one systemd connected to the journal (``JOURNAL_STREAM``
names its device and inode, as ``sd_journal_stream_fd`` sets it), each line starts with the
kernel-style ``<N>`` priority of its level, which the journal takes as the entry's ``PRIORITY``
(``SyslogLevelPrefix=``, on by default) and strips: ``journalctl -p warning`` then shows the
warnings and worse. Anywhere else there is no prefix.

**Nothing else on the streams.** With ``capture=True`` (the vehicle process) every other writer
of text goes through the same renderer: records of the standard ``logging`` module (asyncio's
exception handler, python-can, foxglove-sdk's server, Numba), ``warnings``, and the uncaught
exceptions of the main thread, of other threads and of finalizers, so each line is one JSON
object and a strict JSON reader of the journal never stops on a plain-text line.
"""

from __future__ import annotations

import logging
import os
import sys
import threading
import time
from collections import OrderedDict
from collections.abc import Callable, Mapping, MutableMapping
from typing import Any, TextIO

import structlog

FORMATS = ("json", "console")
_KEYS = ("device", "bus", "scanner", "input")  # what tells one source of an event from another


# Priorities of syslog(3), which the journal keeps as PRIORITY.
PRIORITY = {"debug": 7, "info": 6, "warning": 4, "warn": 4, "error": 3, "exception": 3,
            "critical": 2, "fatal": 2}


class _CurrentStream:
    """Writes to whatever ``sys.stderr``/``sys.stdout`` is at the time of the write (pytest
    swaps them); one line per call, under a lock, so that loggers of two threads (structlog's
    and the standard library's) never interleave within a line."""

    _lock = threading.Lock()

    def __init__(self, name: str) -> None:
        self.name = name

    def write(self, text: str) -> int:
        with self._lock:
            return getattr(sys, self.name).write(text)  # type: ignore[no-any-return]

    def flush(self) -> None:
        getattr(sys, self.name).flush()

    def fileno(self) -> int:
        return getattr(sys, self.name).fileno()  # type: ignore[no-any-return]


def on_journal(stream: object, environ: Mapping[str, str] | None = None) -> bool:
    """Whether ``stream`` is the journal's: ``JOURNAL_STREAM=<dev>:<inode>`` names the stream
    systemd connected, and it counts only while this stream is still that file (a redirected
    stream is not the journal, though the variable is inherited)."""
    value = (os.environ if environ is None else environ).get("JOURNAL_STREAM", "")
    dev, sep, ino = value.partition(":")
    if not (sep and dev.isdigit() and ino.isdigit()):
        return False
    try:
        st = os.fstat(stream.fileno())  # type: ignore[attr-defined]
    except (AttributeError, OSError, ValueError):
        return False
    return (st.st_dev, st.st_ino) == (int(dev), int(ino))


class _Priority:
    """A renderer with the line's journal priority in front: ``<4>{"event": ...}``."""

    def __init__(self, renderer: Callable[..., str]) -> None:
        self.renderer = renderer

    def __call__(self, logger: object, method: str, event: MutableMapping[str, Any]) -> str:
        level = str(event.get("level", method))
        return f"<{PRIORITY.get(level, 6)}>{self.renderer(logger, method, event)}"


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
    capture: bool = False,
    journal: bool | None = None,
) -> None:
    """Send events to ``stream`` (the current stderr by default; the service passes stdout so
    the journal gets them) as JSON lines or in the console form. ``cache``: each logger keeps
    the configuration it was first used with (the vehicle process, configured once before its
    frame loop, so that a log call there does not build its logger afresh); a later
    :func:`configure` then no longer reaches loggers already used. ``capture``: the standard
    library's logging, warnings and uncaught exceptions are rendered the same way, to the same
    stream (module docstring). ``journal``: the ``<N>`` priority prefix; None: where the stream
    is the journal's (:func:`on_journal`)."""
    if fmt not in FORMATS:
        raise ValueError(f"log format {fmt!r}: allowed are {', '.join(FORMATS)}")
    out: Any = stream or _CurrentStream("stderr")
    renderer: Any = (
        structlog.processors.JSONRenderer()
        if fmt == "json"
        else structlog.dev.ConsoleRenderer(colors=False)
    )
    if on_journal(out) if journal is None else journal:
        renderer = _Priority(renderer)
    timestamper = structlog.processors.TimeStamper(fmt="iso", utc=True)
    exc_info = structlog.processors.format_exc_info if fmt == "json" else structlog.dev.set_exc_info
    processors: list[Any] = [structlog.processors.add_log_level]
    if rate_limit_s > 0:
        processors.append(RateLimiter(rate_limit_s))
    processors += [timestamper, exc_info, renderer]
    structlog.configure(
        processors=processors,
        wrapper_class=structlog.make_filtering_bound_logger(level),
        # one write per line (message and newline together): see _CurrentStream
        logger_factory=structlog.WriteLoggerFactory(file=out),
        cache_logger_on_first_use=cache,
    )
    if capture:
        _capture(out, level, [timestamper, exc_info, renderer])


def _capture(out: TextIO, level: int, tail: list[Any]) -> None:
    """The standard library's log records, warnings and uncaught exceptions as events."""
    handler = logging.StreamHandler(out)
    handler.setFormatter(structlog.stdlib.ProcessorFormatter(
        foreign_pre_chain=[structlog.stdlib.add_logger_name, structlog.stdlib.add_log_level],
        processors=[structlog.stdlib.ProcessorFormatter.remove_processors_meta, *tail],
    ))
    root = logging.getLogger()
    root.handlers[:] = [handler]
    root.setLevel(level)
    logging.captureWarnings(True)  # warnings.warn -> the "py.warnings" logger
    log = structlog.get_logger("augv")

    def excepthook(kind: type[BaseException], exc: BaseException, tb: Any) -> None:
        log.critical("uncaught_exception", exc_info=(kind, exc, tb))

    def thread_excepthook(args: threading.ExceptHookArgs) -> None:
        if args.exc_type is SystemExit:
            return
        log.error("thread_exception", thread=getattr(args.thread, "name", None),
                  exc_info=(args.exc_type, args.exc_value, args.exc_traceback))

    def unraisablehook(u: Any) -> None:
        log.error("unraisable_exception", message=u.err_msg or "Exception ignored in",
                  object=repr(u.object),
                  exc_info=(u.exc_type, u.exc_value, u.exc_traceback))

    sys.excepthook = excepthook
    threading.excepthook = thread_excepthook
    sys.unraisablehook = unraisablehook


def priority_prefix(stream: object, level: str) -> str:
    """``<N>`` for a line written straight to ``stream`` at ``level`` where the stream is the
    journal's, else nothing (the command line's error message)."""
    return f"<{PRIORITY[level]}>" if on_journal(stream) else ""


def stdout() -> TextIO:
    """The current stdout as a stream for :func:`configure`."""
    return _CurrentStream("stdout")  # type: ignore[return-value]
