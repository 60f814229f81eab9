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


def test_an_overrun_runs_the_late_frame_at_once_and_counts_the_skipped(run) -> None:
    ft = FakeTime()
    clock = FrameClock(0.1, clock=ft.now, sleep=ft.sleep)

    async def body() -> list[tuple[float, float, int]]:
        out = []
        for work in (0.01, 0.25, 0.01, 0.105, 0.01):
            tick = await clock.tick()
            out.append((tick.deadline, tick.woke, tick.skipped))
            ft.t += work
        out.append(((t := await clock.tick()).deadline, t.woke, t.skipped))
        return out

    ticks = run(body())
    # frame 2 worked 0.25 s from 100.1: 100.2 passed with no frame, frame 3 runs at once at
    # 100.35 as the frame of 100.3 (late by 0.05 s); the grid goes on from there
    assert [d for d, _, _ in ticks] == pytest.approx([100.0, 100.1, 100.3, 100.4, 100.5, 100.6])
    assert [w for _, w, _ in ticks] == pytest.approx(
        [100.0, 100.1, 100.35, 100.4, 100.505, 100.6])
    assert [s for *_, s in ticks] == [0, 0, 1, 0, 0, 0]
    assert clock.overruns == 2 and clock.skipped == 1
    assert clock.lateness.summary(1000.0)["max"] == pytest.approx(50.0)


def test_a_stalled_wake_counts_the_deadlines_it_slept_through(run) -> None:
    ft = FakeTime()
    stall = [0.0, 0.263, 0.0]

    async def stalled_sleep(s: float) -> None:
        ft.t += s + stall.pop(0)  # the second wake comes 263 ms late (a starved process)

    clock = FrameClock(0.1, clock=ft.now, sleep=stalled_sleep)

    async def body() -> list[tuple[float, int]]:
        out = []
        for _ in range(4):
            t = await clock.tick()
            out.append((t.lateness_s, t.skipped))
        return out

    ticks = run(body())
    # woke at 100.463 for 100.2: 100.2 and 100.3 passed with no frame; it serves 100.4
    assert [s for _, s in ticks] == [0, 0, 2, 0]
    assert ticks[2][0] == pytest.approx(0.063)
    assert clock.skipped == 2 and clock.overruns == 0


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
