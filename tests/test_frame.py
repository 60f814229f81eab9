"""The frame step: each STOP reason from the input that should cause it, bad inputs, drives
toward a waypoint around an obstacle, and the same inputs giving the same outputs bit for bit."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from augv.core.frame import FrameInputs, new_state, step
from augv.core.protocols.can import VcuState
from augv.core.protocols.nmea import GpsFix
from augv.core.protocols.scan import Scan
from tests.frame_world import VEHICLE, Loop, body_clearance
from tests.fusion_world import Box, World

EAST = [(0.0, 0.0), (60.0, 0.0), (120.0, 0.0)]


def _moving(world: World | None = None, frames: int = 30) -> Loop:
    """A vehicle that has driven long enough to know its heading."""
    loop = Loop(world or World(), route=EAST)
    loop.run(frames)
    return loop


def test_it_starts_slowly_straight_ahead_then_drives_toward_the_route() -> None:
    loop = Loop(World(), route=EAST)
    first = loop.frame()
    assert first.mode == "DRIVE" and first.speed_mps <= VEHICLE.limits.start_speed_mps
    loop.run(40)
    assert loop.records[-1].pose is not None and loop.records[-1].pose.heading_known
    assert loop.commands[-1].mode == "DRIVE" and loop.truth.x > 6.0
    assert loop.commands[-1].speed_mps > VEHICLE.limits.start_speed_mps


def test_a_route_to_the_left_gives_a_heading_to_the_left() -> None:
    loop = Loop(World(), route=[(0.0, 0.0), (10.0, 0.0), (10.0, 80.0)])
    loop.run(25)
    later = loop.run(25)
    assert max(c.heading_deg for c in later) > 10.0  # the turn north is to the left
    assert loop.truth.y > 0.0


@pytest.mark.parametrize("y0", [-2.0, -1.0, 0.0], ids=["centred", "left", "right"])
def test_it_goes_around_an_obstacle_on_the_route_with_room_to_spare(y0: float) -> None:
    wall = Box(40.0, 41.0, y0, y0 + 4.0, 1.5)  # a 4 m wide block on the route, 40 m ahead
    loop = Loop(World(boxes=[wall]), route=EAST)
    cfg = VEHICLE
    half = cfg.vehicle.width_m / 2
    gaps = []
    for _ in range(300):
        loop.frame()
        t = loop.truth
        gaps.append(body_clearance(loop.world, t.x, t.y, t.yaw, half, cfg.vehicle.length_m))
    assert loop.truth.x > 60.0, "drove past it"
    # the whole body, not only its reference point, keeps the safety layer's lateral margin. Not
    # the C-space's 0.3 m: at the 3.6 m/s the pitched line's range allows, the C-space's shorter
    # longitudinal margin lets the path's trailing body pass the centred block within 0.14 m
    # (the layer off); the layer holds it back (a STOP UNSAFE_COMMAND or two) to its own margin
    assert min(gaps) >= cfg.safety.lateral_margin_m, min(gaps)
    assert all(c.mode == "DRIVE" or c.stop_reason in ("ARRIVED", "UNSAFE_COMMAND")
               for c in loop.commands)


def _inputs_with(loop: Loop, **change: object) -> FrameInputs:
    return loop.inputs(**change)


@pytest.mark.parametrize(
    ("change", "reason"),
    [
        ({"vcu": VcuState(0.0, 0.0, 0.0, "MANUAL", False, "TRACKING", 1)}, "OPERATOR"),
        ({"vcu": VcuState(0.0, 0.0, 0.0, "AUTO", True, "SAFE_STOP", 1)}, "OPERATOR"),
        ({"vcu_rx_s": "old"}, "STALE_VEHICLE_STATE"),
        ({"vcu": None, "vcu_rx_s": None}, "STALE_VEHICLE_STATE"),
        ({"scans": "front old"}, "STALE_LASER"),
        ({"scans": "terrain missing"}, "STALE_LASER"),
        ({"faults": {"lasers.front": "device error status"}}, "STALE_LASER"),
        ({"fix": "old"}, "STALE_GPS"),
        ({"fix": None}, "STALE_GPS"),
    ],
)
def test_each_stop_reason_comes_from_its_input(change: dict[str, object], reason: str) -> None:
    """The input goes bad and stays bad: by the first frame after its age passes its limit the
    STOP says why (an input that is there but says stop, at once)."""
    loop = _moving()
    good = loop.frame()
    assert good.mode == "DRIVE"
    went_bad = loop.t
    limits = loop.cfg.limits
    limit = {"STALE_LASER": limits.laser_timeout_s, "STALE_GPS": limits.gps_timeout_s,
             "STALE_VEHICLE_STATE": limits.vcu_timeout_s}.get(reason, 0.0)
    commands = []
    for _ in range(int(limit / 0.1) + 2):
        inputs = loop.inputs()
        resolved: dict[str, object] = {}
        for key, value in change.items():
            if value == "old":  # no new message since the input went bad
                resolved[key] = went_bad - 0.05 if key == "vcu_rx_s" else dataclasses.replace(
                    inputs.fix, host_time=went_bad - 0.05)  # type: ignore[arg-type]
            elif value == "front old":
                scan = inputs.scans["front"]
                assert scan is not None
                old = dataclasses.replace(scan, host_time=went_bad - 0.05)  # type: ignore[arg-type]
                resolved[key] = {**inputs.scans, "front": old}
            elif value == "terrain missing":
                resolved[key] = {**inputs.scans, "terrain": []}  # no scan since the last frame
            else:
                resolved[key] = value
        command, loop.state, record = step(
            dataclasses.replace(inputs, **resolved), loop.state, loop.cfg
        )
        commands.append(command)
        loop.plant(command, 0.1)
        loop.t += 0.1
    command = commands[-1]
    assert (command.mode, command.stop_reason, command.speed_mps) == ("STOP", reason, 0.0)
    assert record.command is command


def test_no_valid_fix_for_the_outage_limit_stops_with_stale_gps_and_recovers() -> None:
    loop = _moving()
    limit = loop.cfg.limits.gps_fix_timeout_s
    lost: list[str] = []
    for _ in range(round(limit / 0.1) + 3):
        fix = loop.inputs().fix
        assert fix is not None
        no_fix = dataclasses.replace(fix, valid=False, lat=None, lon=None, mode=1)
        lost.append(loop.frame(fix=no_fix).stop_reason)
    assert lost[0] == "NONE" and lost[-1] == "STALE_GPS"  # dead reckoning covers a short one
    back = loop.run(5)
    assert back[-1].mode == "DRIVE"


def test_a_wall_across_the_view_is_no_path() -> None:
    loop = _moving()
    wall = Box(loop.truth.x + 5.0, loop.truth.x + 6.0, -40.0, 40.0, 2.0)
    loop.world = World(boxes=[wall])
    # the first STOP says why; how many frames it takes depends on the speed, which the wall
    # also bounds (the front scanner's clear range)
    stops = [c.stop_reason for c in loop.run(5) if c.mode == "STOP"]
    assert stops and stops[0] == "NO_PATH"


def test_arrived_at_the_end_of_the_route() -> None:
    loop = Loop(World(), route=[(0.0, 0.0), (30.0, 0.0)])
    loop.run(200)
    assert loop.commands[-1].stop_reason == "ARRIVED"
    assert loop.truth.x < 45.0 and loop.truth.speed == 0.0


def test_until_every_input_was_seen_a_stop_says_startup() -> None:
    loop = Loop(World(), route=EAST)
    first = loop.frame(fix=None, vcu=None, vcu_rx_s=None)
    assert first.stop_reason == "STARTUP"
    assert loop.frame().mode == "DRIVE"
    assert loop.frame(fix=None).stop_reason == "STALE_GPS"  # once seen, the real reason


def test_bad_inputs_never_raise() -> None:
    loop = _moving(frames=15)
    rng = np.random.default_rng(3)
    for k in range(40):
        inputs = loop.inputs()
        scans = dict(inputs.scans)
        n = int(rng.integers(0, 600))
        scans["front"] = Scan(
            "lms2xx", loop.t - 0.01, rng.normal(size=n) * 3,
            rng.choice([np.nan, np.inf, -5.0, 1e21, 3.0], size=n),
            rng.integers(0, 12, size=n).astype(np.uint8),
        )
        if k % 3 == 0:
            scans["terrain"] = Scan(
                "cola-b", loop.t, np.zeros(5), np.zeros(3), np.zeros(4, np.uint8)
            )
        fix = GpsFix(host_time=loop.t, time_us=None, date=None, valid=bool(k % 2), mode=2,
                     lat=None, lon=None)
        vcu = VcuState(float("nan"), float("inf"), 0.0, "AUTO", False, "TRACKING", 0)
        command = loop.frame(scans=scans, fix=fix, vcu=vcu)
        assert command.mode in ("DRIVE", "STOP") and math.isfinite(command.heading_deg)
        assert 0.0 <= command.speed_mps <= 30.0


def _recorded_drive() -> list[FrameInputs]:
    loop = Loop(World(boxes=[Box(30.0, 31.0, -1.0, 3.0, 1.0)]), route=EAST)
    inputs = []
    for _ in range(80):
        inputs.append(loop.inputs())
        loop.frame()
    return inputs


def test_the_same_inputs_give_the_same_commands_and_records_bit_for_bit() -> None:
    recorded = _recorded_drive()
    cfg = VEHICLE
    runs = []
    for _ in range(2):
        loop = Loop(World(), route=EAST)  # only for its route and state
        state = new_state(cfg, loop.state.tracker.route if loop.state.tracker else None)
        out = []
        for inputs in recorded:
            command, state, record = step(inputs, state, cfg)
            out.append((command, record))
        runs.append(out)
    for (c1, r1), (c2, r2) in zip(*runs, strict=True):
        assert c1 == c2
        np.testing.assert_array_equal(r1.classes, r2.classes)
        np.testing.assert_array_equal(r1.costmap.cost, r2.costmap.cost)
        np.testing.assert_array_equal(r1.path, r2.path)
        assert (r1.goal, r1.lookahead, r1.target_xy) == (r2.goal, r2.lookahead, r2.target_xy)
        assert r1.pose == r2.pose and r1.waypoint == r2.waypoint
    assert any(c.mode == "DRIVE" for c, _ in runs[0])
