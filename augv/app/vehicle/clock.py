"""The frame clock: absolute deadlines, overruns counted, lateness measured.

Frames are scheduled on absolute deadlines, ``next += period``, never ``sleep(period)`` after
the work (which drifts by the work's time every frame). A frame that ends after the next
deadline is an overrun: the clock skips to the first deadline still ahead and counts the
deadlines it skipped, so a slow frame never makes the following ones run late in a burst.
Lateness is how long after its deadline a frame actually woke: the event loop's and the
kernel's scheduling delay, which ``SCHED_FIFO`` makes small.
"""

from __future__ import annotations

import asyncio
import math
import time
from collections import deque
from collections.abc import Awaitable, Callable
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Tick:
    seq: int  # frames run so far, this one included
    deadline: float  # when this frame was due (monotonic seconds)
    woke: float  # when it woke
    skipped: int  # deadlines skipped just before this frame (an overrun)

    @property
    def lateness_s(self) -> float:
        return self.woke - self.deadline


class Window:
    """The last ``size`` samples of a measurement, for median, p99 and max."""

    def __init__(self, size: int = 600) -> None:
        self._values: deque[float] = deque(maxlen=size)
        self.last: float | None = None

    def add(self, value: float) -> None:
        self._values.append(value)
        self.last = value

    def __len__(self) -> int:
        return len(self._values)

    def summary(self, scale: float = 1.0) -> dict[str, float | None]:
        """``last``, ``median``, ``p99``, ``max``, times ``scale`` (1000 for milliseconds)."""
        if not self._values:
            return {"last": None, "median": None, "p99": None, "max": None}
        a = np.fromiter(self._values, dtype=np.float64, count=len(self._values))
        med, p99 = np.percentile(a, [50, 99])
        last = self.last if self.last is not None else math.nan
        return {
            "last": round(last * scale, 4),
            "median": round(float(med) * scale, 4),
            "p99": round(float(p99) * scale, 4),
            "max": round(float(a.max()) * scale, 4),
        }


class FrameClock:
    """Waits for each frame's absolute deadline; ``overruns`` and ``skipped`` count the frames
    that missed theirs. ``clock`` and ``sleep`` are injectable for tests."""

    def __init__(
        self,
        period_s: float,
        *,
        clock: Callable[[], float] = time.monotonic,
        sleep: Callable[[float], Awaitable[None]] = asyncio.sleep,
        window: int = 600,
    ) -> None:
        if not (math.isfinite(period_s) and period_s > 0):
            raise ValueError(f"period must be a positive number of seconds, not {period_s!r}")
        self.period_s = period_s
        self._clock = clock
        self._sleep = sleep
        self._next: float | None = None
        self.seq = 0
        self.overruns = 0
        self.skipped = 0
        self.lateness = Window(window)

    async def tick(self) -> Tick:
        """Sleep until the next deadline (the first call: now) and return the frame's tick."""
        now = self._clock()
        if self._next is None:
            self._next = now
        skipped = 0
        if now > self._next:
            # the last frame ran past this frame's deadline: skip to the first one still ahead
            skipped = math.floor((now - self._next) / self.period_s) + 1
            self._next += skipped * self.period_s
            self.overruns += 1
            self.skipped += skipped
        delay = self._next - now
        if delay > 0:
            await self._sleep(delay)
        woke = self._clock()
        self.seq += 1
        tick = Tick(self.seq, self._next, woke, skipped)
        self.lateness.add(max(0.0, tick.lateness_s))
        self._next += self.period_s
        return tick
