"""Log events: JSON lines or console text, and repeated warnings rate-limited with a count."""

from __future__ import annotations

import contextlib
import io
import json

import pytest
import structlog

from augv.app import log as applog
from augv.core.log import get_logger


class Clock:
    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


def test_repeated_warnings_pass_once_per_interval_with_the_suppressed_count() -> None:
    clock = Clock()
    limit = applog.RateLimiter(10.0, clock)
    passed = []
    for k in range(25):
        clock.t = k  # one a second
        for device in ("front", "terrain"):
            event = {"event": "laser_scan_stale", "device": device}
            with contextlib.suppress(structlog.DropEvent):
                passed.append(dict(limit(None, "warning", event)))
    front = [e for e in passed if e["device"] == "front"]
    assert len(front) == 3  # at 0, 10 and 20 s: each source on its own
    assert "suppressed" not in front[0] and front[1]["suppressed"] == 9
    assert front[2]["suppressed"] == 9 and len(passed) == 6
    info = {"event": "laser_scan_stale", "device": "front"}
    assert limit(None, "info", dict(info)) == info  # info is never limited


def test_the_limiter_forgets_the_least_recently_seen_source_first() -> None:
    clock = Clock()
    limit = applog.RateLimiter(10.0, clock, max_keys=3)

    def warn(device: str) -> bool:
        with contextlib.suppress(structlog.DropEvent):
            limit(None, "warning", {"event": "stale", "device": device})
            return True
        return False

    assert warn("a") and warn("b") and warn("c")
    clock.t = 1.0
    assert not warn("a")  # a is seen again (dropped): now the most recent of the three
    assert warn("d")  # a fourth source: b, the least recently seen, is forgotten
    assert len(limit) == 3
    assert not warn("a") and not warn("c") and not warn("d")  # still remembered
    assert warn("b")  # forgotten, so it passes at once
    for k in range(10_000):  # one-off events do not grow it
        warn(f"once-{k}")
    assert len(limit) == 3


def test_json_lines_and_console_form() -> None:
    buf = io.StringIO()
    applog.configure(buf, fmt="json")
    get_logger("t").info("laser_reconnected", device="front", after_s=1.2)
    record = json.loads(buf.getvalue())
    assert record["event"] == "laser_reconnected" and record["after_s"] == 1.2
    assert record["level"] == "info" and record["timestamp"].endswith("Z")
    buf = io.StringIO()
    applog.configure(buf, fmt="console")
    get_logger("t").warning("laser_reconnected", device="front")
    text = buf.getvalue()
    assert "laser_reconnected" in text and "device=front" in text and not text.startswith("{")
    with pytest.raises(ValueError, match="allowed"):
        applog.configure(buf, fmt="xml")
    applog.configure()
