"""A GPS that keeps sending but whose own clock stands or runs back: STOP ``GPS_FROZEN``.

Pure checks of :func:`augv.core.gps_checks.clock_update` (healthy receivers, real receivers'
logs, a frozen clock, a clock running back, a step back, a slow clock, a date that jumps), the
frame's decision over a closed loop, and the real ``augv run`` against a simulated receiver
that freezes and one whose time runs backwards (tests/faults/harness.py)."""

from __future__ import annotations

import dataclasses
import datetime as dt
from pathlib import Path

import pytest

from augv.core.gps_checks import ClockState, GpsCheckConfig, clock_update
from augv.core.protocols.nmea import GpsFix, NmeaDecoder
from tests.faults.gps_fixes import epoch, healthy

CFG = GpsCheckConfig()
DATA = Path(__file__).resolve().parent.parent / "data" / "gps"


def _run(fixes: list[GpsFix], state: ClockState | None = None) -> tuple[ClockState, list[str]]:
    state = state or ClockState()
    whys = []
    for f in fixes:
        state, verdict = clock_update(state, f, CFG)
        whys.append("" if verdict.fresh else verdict.why)
    return state, whys


@pytest.mark.parametrize("rate_hz", [1.0, 5.0, 10.0, 20.0])
def test_a_healthy_receiver_is_fresh_at_every_epoch(rate_hz: float) -> None:
    """Latency up to 80 ms and host stalls of a quarter of a second now and then, over ten
    minutes, across midnight: every epoch fresh."""
    fixes = list(healthy(600.0, rate_hz, utc0=86_400.0 - 300.0))
    state, whys = _run(fixes)
    assert not any(whys) and state.trusted and state.refused == 0


def test_real_receivers_are_fresh_but_where_their_clock_jumps() -> None:
    """Every gpsd regression log, each epoch received when the receiver's own pace says (its
    time's step, over the log's gaps too; a step back or of more than an hour is no step of the
    host's clock: the host moves on by a second). The receivers' own ways (refinements at 1 Hz
    after 10 Hz GGAs, date-less epochs, midnight) are fresh throughout; only the two logs whose
    clock really jumps are caught: bt451's spliced segments (its time goes back 52 minutes)
    and the cold boot of gp-320fw, whose dates wander between 2006, 2010 and 2019."""
    caught = {}
    for path in sorted(DATA.glob("*.log")):
        dec = NmeaDecoder(comments=True)
        fixes: list[GpsFix] = []
        for line in path.read_bytes().splitlines(keepends=True):
            fixes += dec.feed(line, 0.0)
        fixes += dec.flush()
        host, last, state, bad = 1000.0, None, ClockState(), 0
        for fix in fixes:
            if fix.time_us is None or fix.revision:
                continue
            t = fix.time_us / 1e6
            step = None if last is None else (t - last) % 86_400.0
            host += 1.0 if step is None or not 0.0 < step < 3600.0 else step
            last = t
            state, verdict = clock_update(state, dataclasses.replace(fix, host_time=host), CFG)
            bad += not verdict.fresh
        caught[path.stem] = bad
    assert {k for k, v in caught.items() if v} == {"bt451", "gp-320fw-2019-04-07-coldboot"}, caught


def test_a_frozen_receiver_is_not_fresh_from_its_first_repeated_epoch_and_then_settles() -> None:
    fixes = list(healthy(10.0))
    frozen = fixes[-1]
    repeats = [dataclasses.replace(frozen, host_time=frozen.host_time + 0.1 * k)
               for k in range(1, 31)]
    state, _ = _run(fixes)
    state, frozen_whys = _run(repeats, state)
    assert all(w.startswith("frozen") for w in frozen_whys) and not state.trusted
    # it comes back, on its real time: not fresh until in step for time_settle_s
    back = list(healthy(3.0, utc0=30_013.1, host0=113.1, seed=2))
    state, back_whys = _run(back, state)
    settled = back_whys.index("")
    first, last = back[1].host_time, back[settled].host_time
    assert last - first >= CFG.time_settle_s and last - first <= CFG.time_settle_s + 0.2
    assert not any(back_whys[settled:]) and state.trusted


def test_a_clock_running_backwards_and_a_single_step_back() -> None:
    fixes = list(healthy(5.0))
    h, u = fixes[-1].host_time, 30_004.9
    backwards = [epoch(h + 0.1 * k, u - 0.1 * k) for k in range(1, 21)]
    state, whys = _run(fixes)
    state, back = _run(backwards, state)
    assert all(w.startswith("backwards") for w in back)
    # one step back of an hour, then a receiver advancing as it should: a new time line,
    # trusted after time_settle_s of it
    state, _ = _run(list(healthy(5.0, utc0=40_000.0)))
    h2 = 105.0
    after = [epoch(h2 + 0.1 * k, 36_400.0 + 0.1 * k) for k in range(30)]
    state, whys = _run(after, state)
    assert whys[0].startswith("backwards") and whys[1] and not any(whys[12:])
    assert state.trusted


def test_a_slow_clock_is_late_and_a_jump_forward_untrusted() -> None:
    fixes = list(healthy(5.0))
    h, u = fixes[-1].host_time, 30_004.9
    slow = [epoch(h + 0.1 * k, u + 0.05 * k) for k in range(1, 40)]  # half the host's pace
    state, _ = _run(fixes)
    state, slow_whys = _run(slow, state)
    late = [w for w in slow_whys if w]
    assert late and all(w.startswith("late") for w in late) and state.trusted
    assert slow_whys.index(late[0]) <= 12  # behind by the tolerance after ten epochs
    state, _ = _run(list(healthy(2.0)))
    state, jumped = _run([epoch(102.1, 30_000.0 + 3600.0)], state)
    assert jumped[0].startswith("jumped forward") and not state.trusted


def test_a_date_that_changes_without_midnight_is_a_jump_and_midnight_is_none() -> None:
    fixes = list(healthy(2.0, utc0=86_399.0))  # across midnight: the date rolls with it
    state, whys = _run(fixes)
    assert not any(whys)
    h = fixes[-1].host_time
    week = epoch(h + 0.1, 1.1, date=dt.date(2006, 10, 17))  # a week rollover, mid-run
    state, whys = _run([week], state)
    assert whys[0].startswith("date 2006-10-17") and not state.trusted
    # epochs without a date take the line's: no jump
    state, whys = _run([epoch(100.0 + 0.1 * k, 500.0 + 0.1 * k, date=None) for k in range(5)])
    assert not any(whys)


# --- the frame ----------------------------------------------------------------------------------


def test_the_frame_stops_with_gps_frozen_within_two_frames_and_drives_on() -> None:
    from tests.frame_world import Loop
    from tests.fusion_world import World

    loop = Loop(World(), route=[(0.0, 0.0), (200.0, 0.0)])
    loop.run(40)
    assert loop.commands[-1].mode == "DRIVE"
    frozen = loop.inputs().fix
    assert frozen is not None
    limit = loop.cfg.limits.gps_timeout_s
    last_fresh = frozen.host_time
    during = []
    for _ in range(20):  # two seconds: the receiver repeats its last epoch
        inputs = loop.inputs()
        fix = dataclasses.replace(frozen, host_time=loop.t - 0.05)
        during.append((loop.t, loop.frame(fix=fix)))
        assert inputs is not None
    stops = [t for t, c in during if c.stop_reason == "GPS_FROZEN"]
    assert stops and stops[0] - (last_fresh + limit) <= 0.2 + 1e-9
    first = stops[0]
    assert all(c.mode == "STOP" for t, c in during if t >= first)
    rec = loop.records[-1]
    assert rec.inputs["gps_time"].health == "FAULT" and "frozen" in rec.inputs["gps_time"].why
    # back on its real time (the loop's epochs go on from where they were)
    loop.epoch += 20
    after = loop.run(30)
    assert any(c.mode == "DRIVE" for c in after[: 10 + int(CFG.time_settle_s * 10) + 3])


# --- the real process ---------------------------------------------------------------------------


@pytest.mark.slow
def test_augv_run_stops_for_a_frozen_and_a_backwards_receiver(tmp_path: Path) -> None:
    from tests.faults.harness import assert_fault, run_faults

    verdict = run_faults(tmp_path, ["gps_frozen", "gps_backwards"])
    for fault in verdict["faults"]:
        assert_fault(fault, "GPS_FROZEN")
