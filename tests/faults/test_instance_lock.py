"""Issue 21 (6): a second ``augv run`` beside the first.

On the same bus a second navigation process would send its own ``NAV_Command`` stream beside the
first one's (the VCU sees two alive counters interleaved). ``augv run`` takes the bus's instance
lock before anything else — before the warm-up, the bus, the status socket, a recording — so a
second one is refused at once, naming the first one's PID, exit 1, without a traceback; one on
another bus but given the same status socket is refused by the socket, also before the warm-up.
"""

from __future__ import annotations

import asyncio
import os
from pathlib import Path
from typing import Any

import pytest

from augv.app.vehicle.lock import InstanceLock, InstanceRefused, lock_path
from drivers.can_bus import CanConfig
from tests.faults.process_harness import Harness, counters_advance, run_in_netns

BUS = CanConfig(interface="udp_multicast", channel="239.74.163.2")


def test_a_second_holder_is_refused_with_the_first_ones_pid(tmp_path: Path) -> None:
    first = InstanceLock.for_bus(BUS, tmp_path)
    assert first is not None
    first.acquire()
    try:
        second = InstanceLock.for_bus(BUS, tmp_path)
        assert second is not None
        with pytest.raises(InstanceRefused, match=f"PID {os.getpid()}"):
            second.acquire()
        # another bus is another lock
        other = InstanceLock.for_bus(CanConfig(interface="udp_multicast",
                                               channel="239.74.163.3"), tmp_path)
        assert other is not None and other.path != first.path
        other.acquire()
        other.release()
    finally:
        first.release()
    again = InstanceLock.for_bus(BUS, tmp_path)
    assert again is not None
    again.acquire()  # the lock goes with its holder
    again.release()
    assert first.path.read_text().strip() == str(os.getpid())


def test_the_lock_names_the_bus_and_its_network_namespace(tmp_path: Path) -> None:
    path = lock_path(CanConfig(interface="socketcan", channel="can0"), tmp_path)
    netns = os.stat("/proc/self/ns/net").st_ino
    assert path == tmp_path / f"bus-socketcan-can0-net{netns}.lock"
    # python-can's virtual bus lives inside one process: nothing to share, no lock
    assert InstanceLock.for_bus(CanConfig(interface="virtual", channel="x"), tmp_path) is None


def test_a_run_by_hand_respects_the_service_lock(tmp_path: Path) -> None:
    service, mine = tmp_path / "service", tmp_path / "mine"
    held = InstanceLock.for_bus(BUS, service, service_dir=service)
    assert held is not None
    held.acquire()
    try:
        by_hand = InstanceLock.for_bus(BUS, mine, service_dir=service)
        assert by_hand is not None and by_hand.path.parent == mine
        with pytest.raises(InstanceRefused, match="already drives this bus"):
            by_hand.acquire()
    finally:
        held.release()
    by_hand.acquire()  # the service gone: the run by hand may have the bus
    by_hand.release()


@pytest.mark.slow
def test_a_second_augv_run_is_refused_at_once(tmp_path: Path) -> None:
    v = run_in_netns("tests.faults.test_instance_lock", tmp_path)
    same_bus = v["same_bus"]
    assert same_bus["exit"] == 1, same_bus
    assert f"PID {v['first_pid']}" in same_bus["error"] and "already drives this bus" in (
        same_bus["error"])
    assert not same_bus["traceback"] and not same_bus["warmed_up"]
    same_socket = v["same_socket"]
    assert same_socket["exit"] == 1 and "another process is serving it" in same_socket["error"]
    assert not same_socket["traceback"] and not same_socket["warmed_up"]
    # only the first one's frames were on the bus: one unbroken alive counter
    assert v["frames"] > 0 and v["counter_ok"]
    assert v["first_exit"] == 0 and v["after_first"]["locked"] and v["after_first"]["exit"] == 0
    assert v["leftover_children"] == []


async def _refused(h: Harness, name: str, **kw: Any) -> dict[str, Any]:
    run = await h.augv_run(name, **kw)
    code = await asyncio.wait_for(run.proc.wait(), 120.0)
    text = run.log_path.read_text(errors="replace")
    errors = [line for line in text.splitlines() if "augv run: error:" in line]
    return {"exit": code, "error": errors[-1] if errors else text[-500:],
            "traceback": "Traceback" in text,
            "warmed_up": any(e.get("event") == "ready" for e in run.events())}


async def scenario(h: Harness) -> dict[str, Any]:
    await h.start(devices=False, vcu=False)  # STARTUP frames are frames enough
    first = await h.augv_run("first")
    v: dict[str, Any] = {"first_pid": first.proc.pid}
    assert await first.wait_event("status_listening", 120.0) is not None
    v["same_bus"] = await _refused(h, "second")
    other = h.config_with("other-bus.toml", '[can]\nchannel = "239.74.163.3"\n')
    v["same_socket"] = await _refused(h, "third", config=other, socket=first.socket)
    await first.wait_event("ready", 120.0)
    await h.tap.wait(lambda f: True, 0.0, 30.0)
    await asyncio.sleep(1.0)
    v["first_exit"] = await h.stop_run(first)
    own = h.tap.commands()
    v["frames"], v["counter_ok"] = len(own), counters_advance(own)
    after = await h.augv_run("after")
    # listening: its signal handlers are in place (a SIGTERM in the warm-up waits for its end)
    await after.wait_event("status_listening", 120.0)
    locked = await after.wait_event("instance_lock_taken", 1.0)
    v["after_first"] = {"locked": locked is not None, "exit": await h.stop_run(after)}
    return v
