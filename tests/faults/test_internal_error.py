"""Issue 21 (10): a bug in the frame, or in the work after its send.

The recorder call, the status publish and ``NAV_Status`` used to run outside the frame's
protection, and internal errors were counted nowhere anyone could see. Each is made to raise
once in the real ``augv run`` (``tests/faults/launch.py``) while it drives: the frame step (that
frame sends STOP ``INTERNAL_ERROR``), the status publish, ``NAV_Status``, the recorder (each after
the send: the next frame sends STOP ``INTERNAL_ERROR``). The process lives on and drives again
after each, and ``NAV_Diag`` and the status socket count all four.
"""

from __future__ import annotations

import asyncio
import time
from pathlib import Path
from typing import Any

import pytest

from tests.faults.process_harness import Harness, frames_until, run_in_netns

FAULTS = ("step-raise", "publish-raise", "status-raise", "recorder-raise")
# frames from the trigger to the fault: the next frame, but NAV_Status goes out once a second,
# so its fault fires up to a status period after the trigger
FIRES_WITHIN = {"step-raise": 1, "publish-raise": 1, "status-raise": 10, "recorder-raise": 1}


@pytest.mark.slow
def test_an_internal_error_stops_and_the_process_goes_on(tmp_path: Path) -> None:
    v = run_in_netns("tests.faults.test_internal_error", tmp_path)
    assert v["first_drive"]
    for fault in FAULTS:
        r = v["faults"][fault]
        # the frame that raised (the step), or the one after it (the work after the send)
        assert r["frames_to_stop"] is not None, (fault, r)
        assert r["frames_to_stop"] <= FIRES_WITHIN[fault] + 1, (fault, r)
        assert r["drive_again"], (fault, r)
    assert v["diag"]["InternalErrors"] == len(FAULTS)
    faults = v["status_faults"]
    assert faults["internal_errors"] == len(FAULTS)
    assert faults["internal_errors_by_place"] == {
        "step": 1, "publish": 1, "status": 1, "recorder": 1}
    assert v["logged"] == {"frame_failed": 1, "frame_publish_failed": 1,
                           "frame_status_failed": 1, "frame_recorder_failed": 1}
    assert v["exit"] == 0 and v["leftover_children"] == []


async def scenario(h: Harness) -> dict[str, Any]:
    await h.start()
    run = await h.augv_run("run", "--record", str(h.folder / "run.mcap"))
    v: dict[str, Any] = {"first_drive": await h.first_drive(run) is not None, "faults": {}}
    for fault in FAULTS:
        await asyncio.sleep(1.0)
        t0 = time.monotonic()
        run.trigger(fault)
        stop = await h.tap.wait(lambda f: f.reason == "INTERNAL_ERROR", t0, 10.0)
        after = h.tap.commands(t0)
        v["faults"][fault] = {
            "frames_to_stop": frames_until(after, lambda f: f.reason == "INTERNAL_ERROR"),
            "drive_again": stop is not None and await h.tap.wait(
                lambda f: f.mode == "DRIVE", stop.t, 20.0) is not None,
        }
    await asyncio.sleep(1.5)  # a NAV_Diag of the status period
    diags = h.tap.diags()
    v["diag"] = diags[-1].signals if diags else {}
    frame = await run.apoll()
    v["status_faults"] = (frame or {}).get("faults") or {}
    v["exit"] = await h.stop_run(run)
    events = [e.get("event") for e in run.events()]
    v["logged"] = {k: events.count(k) for k in ("frame_failed", "frame_publish_failed",
                                                 "frame_status_failed", "frame_recorder_failed")}
    return v
