"""The frame clock on a simulated clock: absolute deadlines, overruns, skipped frames."""

from __future__ import annotations

import asyncio

import pytest

from augv.app.vehicle.clock import FrameClock, Window


class FakeTime:
    """A clock that advances only when slept on, or when a frame 'works'."""

    def __init__(self) -> None:
        self.t = 100.0
        self.slept: list[float] = []

    def now(self) -> float:
        return self.t

    async def sleep(self, s: float) -> None:
        self.slept.append(s)
        self.t += s


def test_deadlines_are_absolute_and_do_not_drift(run) -> None:
    ft = FakeTime()
    clock = FrameClock(0.1, clock=ft.now, sleep=ft.sleep)

    async def body() -> list[float]:
        deadlines = []
        for _ in range(50):
            tick = await clock.tick()
            deadlines.append(tick.deadline)
            ft.t += 0.03  # the frame's work
        return deadlines

    deadlines = run(body())
    assert deadlines == pytest.approx([100.0 + 0.1 * k for k in range(50)])
    assert clock.overruns == 0 and clock.skipped == 0
    assert ft.slept == pytest.approx([0.07] * 49)  # the period minus the work, every frame


def test_an_overrun_skips_to_the_next_deadline_and_is_counted(run) -> None:
    ft = FakeTime()
    clock = FrameClock(0.1, clock=ft.now, sleep=ft.sleep)

    async def body() -> list[tuple[int, float, int]]:
        out = []
        for work in (0.01, 0.25, 0.01, 0.105, 0.01):
            tick = await clock.tick()
            out.append((tick.seq, tick.deadline, tick.skipped))
            ft.t += work
        out.append(((t := await clock.tick()).seq, t.deadline, t.skipped))
        return out

    ticks = run(body())
    # frame 2 worked 0.25 s from 100.1: deadlines 100.2 and 100.3 passed, frame 3 runs at 100.4
    assert [d for _, d, _ in ticks] == pytest.approx([100.0, 100.1, 100.4, 100.5, 100.7, 100.8])
    assert [s for *_, s in ticks] == [0, 0, 2, 0, 1, 0]
    assert clock.overruns == 2 and clock.skipped == 3


def test_lateness_is_measured_from_the_deadline(run) -> None:
    ft = FakeTime()

    async def late_sleep(s: float) -> None:
        ft.t += s + 0.002  # the loop wakes 2 ms late

    clock = FrameClock(0.1, clock=ft.now, sleep=late_sleep)

    async def body() -> None:
        await clock.tick()
        for _ in range(10):
            await clock.tick()

    run(body())
    summary = clock.lateness.summary(1000.0)
    assert summary["max"] == pytest.approx(2.0) and summary["median"] == pytest.approx(2.0)


def test_window_summary() -> None:
    w = Window(size=100)
    assert w.summary()["median"] is None
    for v in range(1, 201):
        w.add(float(v))
    s = w.summary()
    assert s == {"last": 200.0, "median": 150.5, "p99": pytest.approx(199.01), "max": 200.0}


def test_bad_period_refused() -> None:
    for bad in (0.0, -1.0, float("nan")):
        with pytest.raises(ValueError):
            FrameClock(bad)
    assert asyncio.iscoroutinefunction(FrameClock.tick)
