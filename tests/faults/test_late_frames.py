"""Issue 21 (8): a starved frame loop.

A process the kernel does not run for a while (here: stopped with SIGSTOP for 0.35 s, longer
than the VCU's 300 ms, as a starved one is) wakes late, past deadlines that got no frame. Only
frames whose computation overran used to be counted; the late wake itself was not, and the first
command after the gap was DRIVE. Now the frame that wakes later than ``[process] late_fraction``
of the period (or after skipped deadlines) sends STOP ``OVERRUN`` at once, the late frames and
skipped deadlines are counted on ``NAV_Diag`` and the status socket, and the next frame on time
drives again. A frame whose computation overruns its budget (``step-slow``: 0.12 s) sends STOP
``OVERRUN`` too. How long the bus goes without a frame under real starvation (two busy loops)
is measured by ``augv bench starved``, not here.
"""

from __future__ import annotations

import asyncio
import signal
import time
from pathlib import Path
from typing import Any

import pytest

from tests.faults.process_harness import Harness, frames_until, run_in_netns

STALL_S = 0.35


@pytest.mark.slow
def test_a_late_frame_stops_at_once_and_is_counted(tmp_path: Path) -> None:
    v = run_in_netns("tests.faults.test_late_frames", tmp_path)
    assert v["first_drive"]
    late = v["late"]
    # the first frame after the stall is STOP OVERRUN: no DRIVE after the gap
    assert late["frames_to_stop"] == 0, late["after"]
    assert late["gap_frames"] == 0  # nothing on the bus while the process was stopped
    assert late["diag"]["LateFrames"] >= 1 and late["diag"]["SkippedDeadlines"] >= 2
    # it woke up to 350 ms after the first deadline it missed (the stall began mid-period)
    assert late["diag"]["MaxLateness"] >= 200
    assert late["faults"]["late_frames"] >= 1 and late["faults"]["skipped_deadlines"] >= 2
    assert late["drive_again"]
    slow = v["slow"]
    # the frame that computed 0.12 s: its command went out as STOP OVERRUN
    assert slow["overrun_stop"] and slow["overrun_logged"] and slow["drive_again"]
    assert v["exit"] == 0 and v["leftover_children"] == []


async def scenario(h: Harness) -> dict[str, Any]:
    await h.start()
    run = await h.augv_run()
    v: dict[str, Any] = {"first_drive": await h.first_drive(run) is not None}
    await asyncio.sleep(1.0)
    # the kernel does not run the process for STALL_S
    run.proc.send_signal(signal.SIGSTOP)
    t_stop = time.monotonic()
    await asyncio.sleep(STALL_S)
    t_cont = time.monotonic()
    run.proc.send_signal(signal.SIGCONT)
    await asyncio.sleep(1.5)
    gap = [f for f in h.tap.commands(t_stop + 0.02) if f.t < t_cont]
    after = h.tap.commands(t_cont)
    diag = next((d for d in h.tap.diags(t_cont) if d.signals.get("LateFrames")), None)
    frame = await run.apoll()
    v["late"] = {
        "gap_frames": len(gap),
        "after": [(f.mode, f.reason) for f in after[:4]],
        "frames_to_stop": frames_until(after, lambda f: f.reason == "OVERRUN"),
        "diag": diag.signals if diag else {},
        "faults": (frame or {}).get("faults") or {},
        "drive_again": await h.tap.wait(lambda f: f.mode == "DRIVE", t_cont, 20.0) is not None,
    }
    t_slow = time.monotonic()
    run.trigger("step-slow")
    stop = await h.tap.wait(lambda f: f.reason == "OVERRUN", t_slow, 10.0)
    v["slow"] = {
        "overrun_stop": stop is not None,
        "drive_again": stop is not None and await h.tap.wait(
            lambda f: f.mode == "DRIVE", stop.t, 20.0) is not None,
        "overrun_logged": await run.wait_event("frame_overrun", 5.0) is not None,
    }
    v["exit"] = await h.stop_run(run)
    return v
