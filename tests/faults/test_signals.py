"""Issue 21 (7): every catchable terminating signal ends in STOP SHUTDOWN.

SIGHUP, SIGQUIT and SIGUSR1 used to end ``augv run`` with the default action: no SHUTDOWN STOP,
the VCU left to notice the silence. Each of SIGHUP, SIGINT, SIGTERM, SIGQUIT, SIGUSR1 and SIGUSR2
is sent to the real process while it drives: the first of its frames after the signal (beside
at most one already on its way) is STOP ``SHUTDOWN``, nothing follows it, the process exits 0.
"""

from __future__ import annotations

import asyncio
import signal
import time
from pathlib import Path
from typing import Any

import pytest

from augv.app.vehicle.process import TERMINATING_SIGNALS
from tests.faults.process_harness import Harness, frames_until, run_in_netns

SIGNALS = ("SIGHUP", "SIGINT", "SIGTERM", "SIGQUIT", "SIGUSR1", "SIGUSR2")


def test_every_signal_of_the_issue_is_handled() -> None:
    assert {getattr(signal, s) for s in SIGNALS} <= set(TERMINATING_SIGNALS)
    # the ones that cannot be caught, or that are a bug of the process itself, are not
    assert not {signal.SIGKILL, signal.SIGSTOP, signal.SIGSEGV} & set(TERMINATING_SIGNALS)


@pytest.mark.slow
def test_each_terminating_signal_ends_in_a_shutdown_stop(tmp_path: Path) -> None:
    v = run_in_netns("tests.faults.test_signals", tmp_path, timeout_s=600.0)
    for r in v["runs"].values():
        assert r["drove"], r
    assert sorted(v["runs"]) == sorted(SIGNALS)
    for name, r in v["runs"].items():
        # the first frame after the signal, or the one after a frame already on its way
        assert r["frames_to_shutdown"] is not None and r["frames_to_shutdown"] <= 1, (name, r)
        assert r["after_shutdown"] == [] and r["last"] == ["STOP", "SHUTDOWN"], (name, r)
        assert r["exit"] == 0 and r["logged"] == name, (name, r)
    # a signal in the warm-up (before the bus is open) ends it where it is: no frame, exit 0
    w = v["in_warm_up"]
    assert w["exit"] == 0 and w["logged"] == "SIGTERM" and w["frames"] == 0, w
    assert not w["ready_logged"], w
    assert v["leftover_children"] == []


async def scenario(h: Harness) -> dict[str, Any]:
    await h.start()
    runs: dict[str, Any] = {}
    for name in SIGNALS:
        t_start = time.monotonic()
        run = await h.augv_run(f"run-{name}")
        drove = await h.tap.wait(lambda f: f.mode == "DRIVE", t_start, 90.0)
        if drove is None:  # no point in the others: the verdict says which never drove
            runs[name] = {"drove": False, "events": [e.get("event") for e in run.events()][-20:]}
            break
        await asyncio.sleep(0.5)
        t_sig = time.monotonic()
        run.proc.send_signal(getattr(signal, name))
        code = await asyncio.wait_for(run.proc.wait(), 60.0)
        await asyncio.sleep(0.3)  # the last frames reach the tap
        after = h.tap.commands(t_sig)
        k = frames_until(after, lambda f: f.reason == "SHUTDOWN")
        logged = next((e.get("signal") for e in run.events()
                       if e.get("event") == "signal_received"), None)
        runs[name] = {
            "drove": drove is not None, "exit": code, "logged": logged,
            "frames_to_shutdown": k,
            "after_shutdown": [] if k is None else [(f.mode, f.reason) for f in after[k + 1:]],
            "last": [after[-1].mode, after[-1].reason] if after else None,
            "before": [(f.mode, f.reason) for f in after[:3]],
        }
    # SIGTERM while it warms up: its handlers are in place once the socket listens. On an empty
    # Numba cache the warm-up compiles every kernel (many seconds), so the signal lands in it;
    # on the warm cache it took 1.4 s and a loaded machine's test saw READY before its signal
    t_start = time.monotonic()
    cold = h.folder / "cold-numba-cache"
    cold.mkdir(exist_ok=True)
    run = await h.augv_run("run-warm-up", env={"NUMBA_CACHE_DIR": str(cold)})
    await run.wait_event("status_listening", 120.0)
    run.proc.send_signal(signal.SIGTERM)
    code = await asyncio.wait_for(run.proc.wait(), 120.0)
    await asyncio.sleep(0.3)
    frames = h.tap.commands(t_start)
    logged = next((e.get("signal") for e in run.events()
                   if e.get("event") == "shutdown"), None)
    return {"runs": runs, "in_warm_up": {
        "exit": code, "logged": logged, "frames": len(frames),
        "reasons": sorted({f.reason for f in frames}),
        "ready_logged": any(e.get("event") == "ready" for e in run.events())}}
