"""The supervisor restarts a task that dies, with back-off, while the others go on."""

from __future__ import annotations

import asyncio

import structlog

from augv.app.vehicle.supervisor import Supervisor


def test_a_dying_task_is_restarted_and_the_others_go_on(run) -> None:
    starts = {"flaky": 0, "steady": 0}
    steady_ticks = 0

    async def flaky() -> None:
        starts["flaky"] += 1
        await asyncio.sleep(0.01)
        if starts["flaky"] < 4:
            raise RuntimeError(f"bug {starts['flaky']}")
        await asyncio.sleep(3600)

    async def steady() -> None:
        nonlocal steady_ticks
        starts["steady"] += 1
        while True:
            steady_ticks += 1
            await asyncio.sleep(0.005)

    async def body() -> tuple[dict[str, dict[str, object]], list[dict[str, object]]]:
        sup = Supervisor(backoff_initial_s=0.01, backoff_cap_s=0.04)
        sup.add("flaky", flaky)
        sup.add("steady", steady)
        with structlog.testing.capture_logs() as events:
            sup.start()
            while starts["flaky"] < 4:
                await asyncio.sleep(0.01)
            await asyncio.sleep(0.05)
            snap = sup.snapshot()
            await sup.stop()
        assert all(e.task is not None and e.task.done() for e in sup.tasks.values())
        return snap, events

    snap, events = run(body())
    assert snap["flaky"]["starts"] == 4 and snap["flaky"]["failures"] == 3
    assert snap["flaky"]["running"] and "bug 3" in str(snap["flaky"]["last_error"])
    assert snap["steady"] == {
        "name": "steady", "running": True, "starts": 1, "failures": 0, "last_error": None,
    }
    failed = [e for e in events if e["event"] == "task_failed"]
    assert [e["restart_in_s"] for e in failed] == [0.01, 0.02, 0.04]
    assert steady_ticks > 10


def test_a_task_that_returns_is_restarted_too(run) -> None:
    runs = 0

    async def once() -> None:
        nonlocal runs
        runs += 1
        if runs > 2:
            await asyncio.sleep(3600)

    async def body() -> None:
        sup = Supervisor(backoff_initial_s=0.01, backoff_cap_s=0.01)
        sup.add("once", once)
        sup.start()
        while runs < 3:
            await asyncio.sleep(0.01)
        await sup.stop()
        assert sup.tasks["once"].failures == 2 and sup.tasks["once"].last_error == "returned"

    run(body())
