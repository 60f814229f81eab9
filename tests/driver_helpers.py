"""Helpers shared by the end-to-end driver tests."""

from __future__ import annotations

import asyncio
import contextlib
import signal
from collections.abc import AsyncIterator, Awaitable, Callable
from typing import Any


class ListTap:
    """What a recorder's device tap (:class:`drivers.lifecycle.Tap`) hears, kept in order:
    ``("chunk", t, data)`` and ``("event", t, kind, value)``."""

    def __init__(self) -> None:
        self.records: list[tuple[Any, ...]] = []

    def chunk(self, t: float, data: bytes) -> None:
        self.records.append(("chunk", t, data))

    def event(self, t: float, kind: str, value: str) -> None:
        self.records.append(("event", t, kind, value))

    def events(self, kind: str) -> list[str]:
        """The values of the session events of ``kind``, in order."""
        return [r[3] for r in self.records if r[0] == "event" and r[2] == kind]


def record_backoff(drv: Any) -> list[float]:
    """The back-off delays the driver sleeps, in order (patched before its task runs)."""
    delays: list[float] = []
    nxt = drv.backoff.next_delay

    def recorded() -> float:
        d = nxt()
        delays.append(d)
        return d

    drv.backoff.next_delay = recorded
    return delays


def losses(drv: Any) -> int:
    """Sessions lost plus opens that failed: each one is followed by one back-off delay."""
    return int(drv.counts["device_gone"] + drv.counts["open_failures"])


async def wait_for(cond: Callable[[], bool], timeout_s: float, what: str) -> None:
    """Poll ``cond`` until true; fail the test after ``timeout_s`` (a bound, not a measurement)."""
    loop = asyncio.get_running_loop()
    end = loop.time() + timeout_s
    while not cond():
        if loop.time() > end:
            raise AssertionError(f"timed out waiting for {what}")
        await asyncio.sleep(0.01)


async def run_driver(
    sim: Any, drv: Any, scans: list[Any], body: Callable[..., Any], timeout_s: float
) -> None:
    """Run ``drv`` against the started ``sim`` while ``body(sim, drv, scans)`` runs; stop both
    whatever happens, and check the driver let its device go."""
    task = asyncio.create_task(drv.run())
    try:
        async with asyncio.timeout(timeout_s):
            await body(sim, drv, scans)
    finally:
        task.cancel()
        with contextlib.suppress(asyncio.CancelledError):
            await task
        await sim.stop()
    assert not drv.transport.is_open


@contextlib.asynccontextmanager
async def running(coro: Awaitable[Any]) -> AsyncIterator[asyncio.Future[Any]]:
    """Run ``coro`` as a task for the body of the ``async with``; cancel and await it after,
    whatever happens."""
    task = asyncio.ensure_future(coro)
    try:
        yield task
    finally:
        task.cancel()
        with contextlib.suppress(asyncio.CancelledError):
            await task


async def end_processes(*procs: asyncio.subprocess.Process, grace_s: float = 20.0) -> None:
    """Each process still running: SIGCONT (one a test stopped) and SIGTERM, ``grace_s`` to
    end, then SIGKILL; it is waited for either way."""
    for p in procs:
        if p.returncode is None:
            with contextlib.suppress(ProcessLookupError):
                p.send_signal(signal.SIGCONT)
                p.send_signal(signal.SIGTERM)
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(p.wait(), grace_s)
            if p.returncode is None:
                p.kill()
                await p.wait()


async def end_run(
    run: asyncio.subprocess.Process, vcu: asyncio.subprocess.Process, log: Any,
    listening: asyncio.Task[Any], tap: Any, devices: Any,
) -> None:
    """The end of a test's ``augv run`` against simulated devices, whatever happened: both
    processes ended, the log closed, the bus tap stopped, the devices stopped."""
    await end_processes(run, vcu)
    log.close()
    listening.cancel()
    with contextlib.suppress(asyncio.CancelledError):
        await listening
    tap.bus.shutdown()
    await devices.stop()
