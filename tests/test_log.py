"""Log events: JSON lines or console text, and repeated warnings rate-limited with a count."""

from __future__ import annotations

import contextlib
import io
import json
import logging
import os
import subprocess
import sys
from pathlib import Path

import pytest
import structlog

from augv.app import log as applog
from augv.core.log import get_logger

ROOT = Path(__file__).resolve().parent.parent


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


# --- the journal -------------------------------------------------------------------------------

LEVELS = [("debug", 7), ("info", 6), ("warning", 4), ("error", 3), ("critical", 2),
          ("exception", 3)]


def _journal_of(path: Path) -> str:
    st = path.stat()
    return f"{st.st_dev}:{st.st_ino}"


def _lines_at_each_level(path: Path) -> list[str]:
    with path.open("w") as stream:
        applog.configure(stream, level=logging.DEBUG)
        log = get_logger("t")
        for method, _ in LEVELS:
            getattr(log, method)("level_check", method=method)
    return path.read_text().splitlines()


def test_on_the_journal_each_line_starts_with_its_priority(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    out = tmp_path / "stdout"
    out.touch()
    monkeypatch.setenv("JOURNAL_STREAM", _journal_of(out))
    lines = _lines_at_each_level(out)
    assert len(lines) == len(LEVELS)
    for line, (method, priority) in zip(lines, LEVELS, strict=True):
        prefix = f"<{priority}>"
        assert line.startswith(prefix), line
        assert json.loads(line[len(prefix):])["method"] == method  # the rest is the JSON
    applog.configure()


def test_elsewhere_no_prefix(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    out = tmp_path / "stdout"
    out.touch()
    monkeypatch.delenv("JOURNAL_STREAM", raising=False)
    assert all(line.startswith("{") for line in _lines_at_each_level(out))
    # inherited by a process whose stream is now another file: not the journal
    other = tmp_path / "other"
    other.touch()
    monkeypatch.setenv("JOURNAL_STREAM", _journal_of(other))
    assert all(line.startswith("{") for line in _lines_at_each_level(out))
    for bad in ("", "12", "a:b", ":"):
        monkeypatch.setenv("JOURNAL_STREAM", bad)
        assert not applog.on_journal(out.open())
    applog.configure()


# Everything a process writes besides its own events: records of the logging module from a
# library, a warning, asyncio's handler for a task whose exception nobody retrieved, a thread
# that dies, a finalizer that raises, and last the main thread's uncaught exception.
_FOREIGN = r"""
import asyncio, gc, logging, sys, threading, warnings
from augv.app import log as applog
from augv.core.log import get_logger
applog.configure(applog.stdout(), capture=True)
get_logger("augv.test").info("own_event", n=1)
logging.getLogger("can.interfaces.udp_multicast").warning("a library's %s", "record")
logging.getLogger("numba.core").debug("below the level: not shown")
warnings.warn("something is deprecated", DeprecationWarning, stacklevel=1)

async def fails():
    raise ValueError("nobody awaited me")

async def main():
    task = asyncio.get_running_loop().create_task(fails())
    await asyncio.sleep(0.01)
    del task
    gc.collect()

asyncio.run(main())
thread = threading.Thread(target=lambda: 1 / 0, name="worker")
thread.start()
thread.join()

class Finalizer:
    def __del__(self):
        raise RuntimeError("in a finalizer")

Finalizer()
gc.collect()
raise KeyError("uncaught")
"""


def _run_foreign(tmp_path: Path, journal: bool) -> tuple[list[str], list[str], int]:
    out, err = tmp_path / "out", tmp_path / "err"
    with out.open("w") as o, err.open("w") as e:
        env = dict(os.environ, PYTHONPATH=str(ROOT))
        env.pop("JOURNAL_STREAM", None)
        if journal:
            env["JOURNAL_STREAM"] = _journal_of(out)
        code = subprocess.run([sys.executable, "-c", _FOREIGN], stdout=o, stderr=e, env=env,
                              timeout=120, check=False).returncode
    return out.read_text().splitlines(), err.read_text().splitlines(), code


def test_libraries_warnings_and_uncaught_exceptions_are_json_lines(tmp_path: Path) -> None:
    out, err, code = _run_foreign(tmp_path, journal=False)
    assert code == 1 and err == []  # nothing on stderr: all of it went to the events' stream
    events = [json.loads(line) for line in out]  # every line is JSON, or this raises
    by_event = {e["event"]: e for e in events}
    assert events[0]["event"] == "own_event"
    lib = by_event["a library's record"]
    assert lib["level"] == "warning" and lib["logger"] == "can.interfaces.udp_multicast"
    assert not any("below the level" in e["event"] for e in events)
    warning = next(e for e in events if e.get("logger") == "py.warnings")
    assert "something is deprecated" in warning["event"] and warning["level"] == "warning"
    task = next(e for e in events if e.get("logger") == "asyncio")
    assert task["level"] == "error" and "nobody awaited me" in task["exception"]
    thread = by_event["thread_exception"]
    assert thread["thread"] == "worker" and "ZeroDivisionError" in thread["exception"]
    assert "in a finalizer" in by_event["unraisable_exception"]["exception"]
    last = events[-1]
    assert last["event"] == "uncaught_exception" and last["level"] == "critical"
    assert "KeyError: 'uncaught'" in last["exception"]


def test_the_journal_gets_the_libraries_priorities_too(tmp_path: Path) -> None:
    out, err, code = _run_foreign(tmp_path, journal=True)
    assert code == 1 and err == []
    priorities = {}
    for line in out:
        assert line.startswith("<") and line[2] == ">", line
        priorities[json.loads(line[3:])["event"]] = int(line[1])
    assert priorities["own_event"] == 6 and priorities["a library's record"] == 4
    assert priorities["thread_exception"] == 3 and priorities["uncaught_exception"] == 2
