"""``augv bench recovery``: how long a CoLa scanner's scans stop after a fault of its link.

The real :class:`~drivers.cola.ColaDriver` with its shipped configuration against the simulated
scanner (:class:`~drivers.sim.cola.ColaSim`, CoLa B, 50 Hz, TCP on 127.0.0.1), in this process:

- **reset storm**: every connection is reset (RST) as soon as it is accepted, for 1, 2 or 4 s,
  the connection that streamed included; recovery is from the end of the storm to the first
  scan the driver hands on again;
- **junk in the framing**: bytes that are no telegram written into the stream between two
  telegrams — a CoLa B header announcing 60 KiB, a header announcing a scan's length followed by
  half a scan, random bytes holding the magic; recovery is from the junk to the first scan read
  after it that the driver hands on, and ``gap_ms`` the longest silence between scans around it.

Each case runs ``runs`` times; rows give the median and the maximum in milliseconds and what the
driver counted (reconnects, timeouts). Nothing here is asserted by a test.
"""

from __future__ import annotations

import asyncio
import contextlib
import itertools
import statistics
import struct
import time
from collections.abc import Iterator
from typing import Any

import numpy as np

from augv.app.benchmarks import Progress, silent
from augv.core.protocols import cola as C

TARGET = "recovery"


class _Watch:
    """The scans the driver hands on: (time handed on, receive time)."""

    def __init__(self) -> None:
        self.scans: list[tuple[float, float]] = []

    def __call__(self, scan: Any) -> None:
        self.scans.append((time.monotonic(), float(scan.host_time)))

    async def first_after(self, t: float, timeout_s: float) -> float | None:
        """When the first scan read after ``t`` was handed on."""
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            for handed, rx in self.scans:
                if rx >= t:
                    return handed
            await asyncio.sleep(0.002)
        return None

    def gap(self, t0: float, t1: float) -> float:
        times = [h for h, _ in self.scans if t0 <= h <= t1]
        return max((b - a for a, b in itertools.pairwise(times)), default=t1 - t0)


async def _session() -> tuple[Any, Any, _Watch, asyncio.Task[None]]:
    from drivers.cola import ColaConfig, ColaDriver
    from drivers.sim.cola import ColaSim

    sim = ColaSim("b", scan_hz=50.0)
    await sim.start()
    watch = _Watch()
    drv = ColaDriver(ColaConfig(host="127.0.0.1", port=sim.port, name="bench"),
                     on_message=watch)
    task = asyncio.create_task(drv.run())
    if await watch.first_after(0.0, 20.0) is None:
        raise RuntimeError("the driver never streamed")
    return sim, drv, watch, task


def _junk(kind: str, rng: np.random.Generator) -> bytes:
    if kind == "header announcing 60 KiB":
        return C.B_MAGIC + struct.pack(">I", 60_000) + bytes(rng.integers(0, 256, 40, np.uint8))
    if kind == "half a scan":
        from drivers.sim.cola import ColaSim

        tel = ColaSim("b")._scan({})
        return tel[: len(tel) // 2]
    data = bytearray(rng.integers(0, 256, 600, np.uint8).tobytes())
    data[100:104] = C.B_MAGIC  # random bytes that hold the magic
    return bytes(data)


async def _storm(storm_s: float) -> dict[str, float]:
    sim, drv, watch, task = await _session()
    try:
        await asyncio.sleep(0.5)
        gone0 = drv.counts["device_gone"] + drv.counts["open_failures"]
        sim.reset_connections = 1 << 30
        for w in list(sim._writers):  # the streaming connection goes first
            with contextlib.suppress(Exception):
                w.transport.abort()
        await asyncio.sleep(storm_s)
        sim.reset_connections = 0
        t_end = time.monotonic()
        back = await watch.first_after(t_end, 30.0)
        return {"recovery_s": (back - t_end) if back is not None else float("nan"),
                "losses": drv.counts["device_gone"] + drv.counts["open_failures"] - gone0}
    finally:
        task.cancel()
        with contextlib.suppress(asyncio.CancelledError):
            await task
        await sim.stop()


async def _junk_case(kind: str, seed: int) -> dict[str, float]:
    sim, drv, watch, task = await _session()
    try:
        await asyncio.sleep(0.5)
        gone0 = drv.counts["device_gone"] + drv.counts["timeouts"]
        await asyncio.sleep(0.003)  # between two telegrams of the 50 Hz stream
        t = time.monotonic()
        sim.inject(_junk(kind, np.random.default_rng(seed)))
        back = await watch.first_after(t, 30.0)
        await asyncio.sleep(0.3)
        return {"recovery_s": (back - t) if back is not None else float("nan"),
                "gap_s": watch.gap(t - 0.2, time.monotonic()),
                "losses": drv.counts["device_gone"] + drv.counts["timeouts"] - gone0}
    finally:
        task.cancel()
        with contextlib.suppress(asyncio.CancelledError):
            await task
        await sim.stop()


def _row(name: str, results: list[dict[str, float]]) -> dict[str, object]:
    rec = [r["recovery_s"] * 1000 for r in results]
    row: dict[str, object] = {"name": name, "runs": len(results),
                              "recovery_median_ms": statistics.median(rec),
                              "recovery_max_ms": max(rec)}
    if "gap_s" in results[0]:
        row["gap_max_ms"] = max(r["gap_s"] * 1000 for r in results)
    row["reconnects_or_timeouts"] = sum(r["losses"] for r in results)
    return row


def _quiet_cancelled(loop: asyncio.AbstractEventLoop, ctx: dict[str, Any]) -> None:
    # Python 3.11 reports a served connection's task cancelled by the simulator's stop as an
    # error in a callback (fixed in 3.12): not news here
    if not isinstance(ctx.get("exception"), asyncio.CancelledError):
        loop.default_exception_handler(ctx)


async def _all(runs: int, progress: Progress) -> list[dict[str, object]]:
    asyncio.get_running_loop().set_exception_handler(_quiet_cancelled)
    rows = []
    for storm_s in (1.0, 2.0, 4.0):
        progress(f"reset storm of {storm_s:g} s, {runs} runs")
        rows.append(_row(f"CoLa B reset storm {storm_s:g} s",
                         [await _storm(storm_s) for _ in range(runs)]))
    for kind in ("header announcing 60 KiB", "half a scan", "random bytes with the magic"):
        progress(f"junk in the framing: {kind}, {runs} runs")
        rows.append(_row(f"CoLa B junk: {kind}",
                         [await _junk_case(kind, k) for k in range(runs)]))
    return rows


def run(quick: bool, progress: Progress = silent) -> Iterator[dict[str, object]]:
    from augv.app import log

    log.configure(level=40)  # the driver's reconnect warnings are the expected ones here
    yield from asyncio.run(_all(2 if quick else 5, progress))
