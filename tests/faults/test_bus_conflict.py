"""Issue 21 (5): a second ``NAV_Command`` sender on the bus.

Another node sends ``NAV_Command`` frames — DRIVE at 15 m/s, 100 Hz, with a valid CRC and alive
counter (the worst case: a second navigation process, or a node that learnt the data ID) — while
the real ``augv run`` drives. The process must say STOP ``BUS_CONFLICT`` within two of its frames,
send no DRIVE while the other sender is on the bus, raise the alarm on ``NAV_Diag`` and the
status socket, and drive again once the bus is its own (after ``[can] conflict_hold_s``).
With ``socketcan`` this also proves the kernel filter lets NAV's own IDs through.
"""

from __future__ import annotations

import asyncio
import time
import uuid
from pathlib import Path
from typing import Any

import can
import pytest

from augv.core.frame import Command, Mode
from augv.core.protocols.can import COMMAND, DIAG, STATUS, CanCodec
from drivers.can_bus import CanConfig, open_bus
from drivers.vehicle_link import VehicleLink
from tests.faults.process_harness import (
    COMMAND_ID,
    Harness,
    counters_advance,
    frames_until,
    protect,
    run_in_netns,
)

INJECT_S = 1.5


def test_the_link_tells_a_foreign_nav_frame_from_its_own(run: Any) -> None:
    """On a virtual bus: the link's own frames never count; another node's NAV_Command,
    NAV_Status or NAV_Diag each do, and the conflict holds for conflict_hold_s after the last
    (the link's clock is the test's)."""
    cfg = CanConfig(interface="virtual", channel=f"conflict-{uuid.uuid4().hex}",
                    conflict_hold_s=1.0)
    now = [100.0]
    codec = CanCodec()

    async def body() -> VehicleLink:
        other = open_bus(cfg)
        try:
            async with VehicleLink(cfg, clock=lambda: now[0]) as link:
                await link.wait_open(5.0)
                for _ in range(5):
                    link.send_command(Command(Mode.DRIVE, 0.0, 2.0))
                link.send_diag({"BusConflict": "CLEAR", "LateFrames": 300, "SkippedDeadlines": 0,
                                "InternalErrors": 0, "BusConflicts": 0, "MaxLateness": 999.0})
                await asyncio.sleep(0.2)
                assert link.conflicts == 0 and not link.conflict_active()
                for name in (COMMAND, STATUS, DIAG):
                    other.send(can.Message(arbitration_id=codec.frame_id(name), data=bytes(8),
                                           is_extended_id=False))
                deadline = asyncio.get_running_loop().time() + 5.0
                while link.conflicts < 3 and asyncio.get_running_loop().time() < deadline:
                    await asyncio.sleep(0.01)
                return link
        finally:
            other.shutdown()

    link = run(body())
    assert link.conflicts == 3 and link.counts["bus_conflicts"] == 3
    assert link.counts["internal_errors"] == 0  # each handled (and logged) without a fault
    assert link.last_conflict_s is not None
    assert link.conflict_active(link.last_conflict_s + 1.0)
    assert not link.conflict_active(link.last_conflict_s + 1.01)


@pytest.mark.slow
@pytest.mark.parametrize("interface", ["udp_multicast", "socketcan"])
def test_a_second_command_sender_stops_the_vehicle(interface: str, tmp_path: Path) -> None:
    v = run_in_netns("tests.faults.test_bus_conflict", tmp_path, interface)
    assert v["first_drive"], "the process drives before the conflict"
    # STOP BUS_CONFLICT in the first or second frame after the foreign sender started
    assert v["frames_to_stop"] is not None and v["frames_to_stop"] <= 1, v["during"][:5]
    # and no DRIVE from the process for as long as the other sender was there
    assert v["drive_during"] == [], v["drive_during"][:5]
    assert set(v["reasons_during"]) == {"BUS_CONFLICT"}, v["reasons_during"]
    # the alarm: NAV_Diag at once (its counter moved), the status socket, the log
    assert v["diag_first"]["BusConflict"] == "ACTIVE" and v["diag_first"]["BusConflicts"] > 0
    assert v["status_faults"]["bus_conflict"] is True
    assert v["status_faults"]["bus_conflicts"] > 0
    assert v["logged_conflict"]
    # every foreign frame was counted (NAV_Diag's counter wraps at 256)
    assert v["diag_last"]["BusConflicts"] == v["injected"] % 256
    # the bus is its own again: it drives, the alarm clears
    assert v["drive_again"] and v["diag_last"]["BusConflict"] == "CLEAR"
    assert v["own_frames_valid"] and v["counter_ok"]
    assert v["exit"] == 0 and v["leftover_children"] == []


async def _inject(h: Harness, seconds: float) -> int:
    """NAV_Command DRIVE 15 m/s every 10 ms, protected as the process's are."""
    import can

    bus = can.Bus(**h.tap.kwargs)
    sent = 0
    try:
        end = time.monotonic() + seconds
        counter = 0
        while time.monotonic() < end:
            raw = bytearray(8)
            raw[1] = (counter & 0x0F) | (1 << 4)  # Mode DRIVE in bits 12-13
            speed = 1500  # 15 m/s at 0.01
            raw[4], raw[5] = speed & 0xFF, speed >> 8
            data = protect(COMMAND_ID, raw)
            h.tap.injected.add(data)
            bus.send(can.Message(arbitration_id=COMMAND_ID, data=data, is_extended_id=False))
            sent += 1
            counter = (counter + 1) % 16
            await asyncio.sleep(0.01)
    finally:
        bus.shutdown()
    return sent


async def scenario(h: Harness) -> dict[str, Any]:
    await h.start()
    run = await h.augv_run()
    v: dict[str, Any] = {"first_drive": await h.first_drive(run) is not None}
    await asyncio.sleep(1.0)
    t0 = time.monotonic()
    injecting = asyncio.create_task(_inject(h, INJECT_S))
    await asyncio.sleep(INJECT_S * 0.6)
    frame = await run.apoll()
    v["status_faults"] = (frame or {}).get("faults")
    v["injected"] = await injecting
    t_end = time.monotonic()
    during = h.tap.commands(t0)
    v["during"] = [(f.mode, f.reason) for f in during[:10]]
    v["frames_to_stop"] = frames_until(during, lambda f: f.reason == "BUS_CONFLICT")
    inside = [f for f in during[2:] if f.t <= t_end]
    v["drive_during"] = [(f.t - t0, f.mode) for f in inside if f.mode == "DRIVE"]
    v["reasons_during"] = sorted({f.reason for f in inside})
    diags = h.tap.diags(t0)
    v["diag_first"] = diags[0].signals if diags else {}
    v["drive_again"] = await h.tap.wait(lambda f: f.mode == "DRIVE", t_end, 20.0) is not None
    await asyncio.sleep(1.2)  # a NAV_Diag after the hold
    v["diag_last"] = h.tap.diags()[-1].signals
    v["exit"] = await h.stop_run(run)
    own = h.tap.commands()
    v["own_frames_valid"] = all(f.crc_ok for f in own)
    v["counter_ok"] = counters_advance(own)
    v["logged_conflict"] = any(e.get("event") == "bus_conflict" for e in run.events())
    return v
