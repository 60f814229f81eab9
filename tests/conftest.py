"""Fixtures and helpers shared by the tests.

No asyncio plugin is used: a test that needs an event loop calls the ``run`` fixture, which runs
one coroutine on a fresh loop under a bound (a bound on a hang, not a measurement: a test that
exceeds it fails with the traceback of where it was stuck)."""

from __future__ import annotations

import asyncio
from collections.abc import Callable, Coroutine
from typing import Any, TypeVar

import pytest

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
