"""The supervisor: one asyncio task per device (and per input socket), restarted when it dies.

A device's ``run()`` recovers from every device failure itself (:mod:`drivers.lifecycle`); a task
that still ends — an exception that escaped, a ``run()`` that returned — is a bug or a lost
resource. The supervisor logs it with its traceback, counts it, and starts the task again after a
capped exponential back-off, while every other task goes on. Stopping cancels every task and
waits for each to finish closing its device.
"""

from __future__ import annotations

import asyncio
import contextlib
from collections.abc import Awaitable, Callable
from dataclasses import dataclass, field

from augv.core.log import get_logger
from drivers.lifecycle import Backoff

log = get_logger(__name__)


@dataclass
class Supervised:
    name: str
    factory: Callable[[], Awaitable[None]]
    backoff: Backoff
    task: asyncio.Task[None] | None = None
    starts: int = 0
    failures: int = 0
    last_error: str | None = None
    restart_handle: asyncio.TimerHandle | None = field(default=None, repr=False)

    def snapshot(self) -> dict[str, object]:
        return {
            "name": self.name,
            "running": self.task is not None and not self.task.done(),
            "starts": self.starts,
            "failures": self.failures,
            "last_error": self.last_error,
        }


class Supervisor:
    """Starts, watches and restarts named tasks. ``add`` before or after ``start``."""

    def __init__(self, backoff_initial_s: float = 0.5, backoff_cap_s: float = 10.0) -> None:
        self._initial = backoff_initial_s
        self._cap = backoff_cap_s
        self.tasks: dict[str, Supervised] = {}
        self._running = False

    def add(self, name: str, factory: Callable[[], Awaitable[None]]) -> None:
        if name in self.tasks:
            raise ValueError(f"a task named {name!r} is already supervised")
        entry = Supervised(name, factory, Backoff(self._initial, 2.0, self._cap))
        self.tasks[name] = entry
        if self._running:
            self._launch(entry)

    def start(self) -> None:
        self._running = True
        for entry in self.tasks.values():
            if entry.task is None:
                self._launch(entry)

    def _launch(self, entry: Supervised) -> None:
        entry.restart_handle = None
        entry.starts += 1
        entry.task = asyncio.ensure_future(entry.factory())
        entry.task.add_done_callback(lambda t, e=entry: self._ended(e, t))

    def _ended(self, entry: Supervised, task: asyncio.Task[None]) -> None:
        if not self._running or task.cancelled():
            return
        exc = task.exception()
        entry.failures += 1
        entry.last_error = repr(exc) if exc is not None else "returned"
        delay = entry.backoff.next_delay()
        if exc is not None:
            log.error(
                "task_failed", task=entry.name, error=repr(exc), restart_in_s=delay,
                exc_info=exc,
            )
        else:
            log.error("task_ended", task=entry.name, restart_in_s=delay)
        loop = asyncio.get_running_loop()
        entry.restart_handle = loop.call_later(delay, self._launch, entry)

    async def stop(self) -> None:
        """Cancel every task and wait for each (its ``finally`` closes its device)."""
        self._running = False
        tasks = []
        for entry in self.tasks.values():
            if entry.restart_handle is not None:
                entry.restart_handle.cancel()
                entry.restart_handle = None
            if entry.task is not None and not entry.task.done():
                entry.task.cancel()
                tasks.append(entry.task)
        for task in tasks:
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await task

    def snapshot(self) -> dict[str, dict[str, object]]:
        return {name: entry.snapshot() for name, entry in self.tasks.items()}
