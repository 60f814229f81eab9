"""Fixtures and helpers shared by the tests.

No asyncio plugin is used: a test that needs an event loop calls the ``run`` fixture, which runs
one coroutine on a fresh loop under a bound (a bound on a hang, not a measurement: a test that
exceeds it fails with the traceback of where it was stuck)."""

from __future__ import annotations

import asyncio
import os
from collections.abc import Callable, Coroutine, Iterator
from pathlib import Path
from typing import Any, TypeVar

import pytest
import structlog
from hypothesis import settings

from tests.terminal import Tmux

# In CI the property tests run the same examples every time (a red main must be reproducible);
# elsewhere each run explores new ones.
settings.register_profile("ci", derandomize=True, print_blob=True)
settings.register_profile("dev", print_blob=True)
settings.load_profile("ci" if os.environ.get("CI") else "dev")

T = TypeVar("T")

RUN_BOUND_S = 60.0


def run_bounded(coro: Coroutine[Any, Any, T], timeout_s: float = RUN_BOUND_S) -> T:
    """Run ``coro`` on a new event loop; fail with TimeoutError after ``timeout_s``."""

    async def bounded() -> T:
        async with asyncio.timeout(timeout_s):
            return await coro

    return asyncio.run(bounded())


@pytest.fixture
def run() -> Callable[..., Any]:
    """``run(coro, timeout_s=60)``: the coroutine's result, on a fresh loop, bounded."""
    return run_bounded


@pytest.fixture
def restore_logging() -> Iterator[None]:
    """``augv.app.cli.main`` points structlog at the ``sys.stderr`` of the moment, which pytest's
    capture closes after the test: later tests must not log into it. A test module that calls
    ``main`` uses this (``pytestmark = pytest.mark.usefixtures("restore_logging")``)."""
    yield
    structlog.reset_defaults()


@pytest.fixture
def tmux(tmp_path: Path) -> Iterator[Tmux]:
    """A private tmux server for a terminal program's test (tests/terminal.py), killed after."""
    t = Tmux(tmp_path)
    try:
        yield t
    finally:
        t.kill()
