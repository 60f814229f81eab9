"""A fix that jumps beyond the estimator's re-lock bound: STOP ``GPS_JUMP`` until the fixes
have been accepted again for ``[gps_checks] jump_settle_s``.

The pure rule (:func:`augv.core.gps_checks.jump_update`), the frame over a closed loop (a
1 km jump that ends before the estimator would re-lock, and one that persists past it), and
the real ``augv run`` against a simulated receiver whose fixes jump by 1 km."""

from __future__ import annotations

from pathlib import Path

import pytest

from augv.core.gps_checks import GpsCheckConfig, JumpState, jump_update

CFG = GpsCheckConfig()
RELOCK = 40.0


def _feed(events: list[tuple[str, float | None]], t0: float = 10.0) -> list[JumpState]:
    state, out = JumpState(), []
    for k, (outcome, offset) in enumerate(events):
        state = jump_update(state, outcome, offset, t0 + 0.1 * k, RELOCK, CFG)
        out.append(state)
    return out


def test_a_far_fix_is_a_jump_at_once_and_a_near_refusal_is_not() -> None:
    got = _feed([("used", 0.3), ("refused", 12.0), ("absorbed", 12.0), ("refused", 995.0)])
    assert [s.active for s in got] == [False, False, False, True]
    assert got[-1].offset_m == 995.0 and got[-1].jumps == 1


def test_it_holds_until_fixes_are_accepted_for_the_settle_time_without_a_refusal() -> None:
    n = round(CFG.jump_settle_s / 0.1)
    jumped = [("refused", 1000.0)] * 20
    # accepted, one refused in the middle (the count starts again), then a clean run; fixes
    # without a position neither count nor interrupt
    back = [("used", 0.5)] * 5 + [("refused", 8.0)] + [("used", 0.5)] * 3 + [("no_position", None)]
    back += [("used", 0.5)] * (n + 1)
    got = _feed(jumped + back)
    active = [s.active for s in got]
    cleared = active.index(False, 20)
    assert all(active[:cleared])
    # cleared jump_settle_s after the first fix of the clean run that follows the refusal (the
    # fix without a position is a tenth of a second of it)
    clean_start = 20 + 6
    assert cleared - clean_start == n, (cleared, clean_start, n)


def test_a_relock_is_part_of_the_jump_and_clears_after_the_new_position_holds() -> None:
    n = round(CFG.jump_settle_s / 0.1)
    got = _feed([("refused", 995.0)] * 30 + [("relocked", 995.0)] + [("used", 0.4)] * (n + 2))
    active = [s.active for s in got]
    assert all(active[: 31 + n]) and not active[-1]


# --- the frame ----------------------------------------------------------------------------------


def _jump_run(seconds: float) -> tuple[list[tuple[float, str, str]], float, float]:
    from tests.frame_world import Loop
    from tests.fusion_world import World

    loop = Loop(World(), route=[(0.0, 0.0), (400.0, 0.0)])
    loop.run(40)
    assert loop.commands[-1].mode == "DRIVE"
    start = loop.t
    loop.gps_offset = (0.0, 1000.0)  # 1 km north
    seen = []
    while loop.t < start + seconds - 1e-9:
        seen.append((loop.t, *_mode(loop.frame())))
    end = loop.t
    loop.gps_offset = (0.0, 0.0)
    for _ in range(60):
        seen.append((loop.t, *_mode(loop.frame())))
    return seen, start, end


def _mode(c: object) -> tuple[str, str]:
    return str(c.mode), str(c.stop_reason)  # type: ignore[attr-defined]


def test_a_jump_that_ends_before_the_relock_stops_until_the_settle_time() -> None:
    seen, start, end = _jump_run(2.0)
    # the first jumped fix reaches the frame at `start` (its host time is 50 ms before): the
    # STOP is that frame's command
    first = next(t for t, m, r in seen if r == "GPS_JUMP")
    assert first - start <= 0.1 + 1e-9
    drive = next(t for t, m, r in seen if t >= end and m == "DRIVE")
    assert {(m, r) for t, m, r in seen if first <= t < drive} == {("STOP", "GPS_JUMP")}
    assert CFG.jump_settle_s - 1e-6 <= drive - end <= CFG.jump_settle_s + 0.3


def test_a_jump_that_persists_is_believed_after_the_relock_and_the_settle_time() -> None:
    """The stated rule: the estimator re-locks after relock_after_s of such fixes, and the new
    position is believed once it has held for jump_settle_s; the way back is a jump of its
    own."""
    from tests.frame_world import VEHICLE

    hold = VEHICLE.estimator.relock_after_s + CFG.jump_settle_s
    seen, start, end = _jump_run(hold + 2.0)
    first = next(t for t, m, r in seen if r == "GPS_JUMP")
    believed = next(t for t, m, r in seen if t > first and m == "DRIVE")
    assert {(m, r) for t, m, r in seen if first <= t < believed} == {("STOP", "GPS_JUMP")}
    assert hold - 1e-6 <= believed - start <= hold + 0.4
    back = next(t for t, m, r in seen if t >= end and r == "GPS_JUMP")
    assert back - end <= 0.1 + 1e-9
    again = next(t for t, m, r in seen if t > back and m == "DRIVE")
    assert hold - 1e-6 <= again - end <= hold + 0.4


# --- the real process ---------------------------------------------------------------------------


@pytest.mark.slow
def test_augv_run_stops_for_a_1_km_jump_and_drives_on(tmp_path: Path) -> None:
    from tests.faults.harness import assert_fault, run_faults

    verdict = run_faults(tmp_path, ["gps_jump"])
    (fault,) = verdict["faults"]
    assert_fault(fault, "GPS_JUMP")
