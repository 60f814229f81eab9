"""The scenario suite in fast mode, asserted on the simulated truth: the footprint never meets
an obstacle or a trench too wide to cross, every reachable waypoint is reached by the true
vehicle (the navigation's own rule on the true position), each failure stops the vehicle with its
reason and the vehicle drives on after it, a dead end ends stuck; loop-1km over three seeds of
GPS noise (all twenty are a campaign, not a test)."""

from __future__ import annotations

import functools
import tomllib
from pathlib import Path

import numpy as np
import pytest
import tomli_w

from augv.app.sim.setup import configure
from augv.core.resources import shipped_path
from augv.world.fast import FastRun
from augv.world.runlog import FrameEntry, RunLog, summarise
from augv.world.scenario import SCENARIO_FOLDER, load_scenario

pytestmark = pytest.mark.slow

MARGIN_M = 0.3  # [cspace] lateral_margin_m of the shipped configuration


@functools.cache
def drive(name: str, seed: int | None = None) -> RunLog:
    sc = load_scenario(name)
    cfg, devices = configure(sc)
    assert cfg.nav.cspace.lateral_margin_m == MARGIN_M
    return FastRun(sc, cfg.nav, devices, seed).run()


def during(log: RunLog, t0: float, t1: float) -> list[FrameEntry]:
    return [f for f in log.frames if t0 <= f.t_s <= t1]


# the reasons of inputs that keep arriving but lie: no shipped scenario has such a fault
PLAUSIBILITY_STOPS = {"GPS_FROZEN", "GPS_JUMP", "LASER_BLIND"}


def assert_safe(log: RunLog) -> None:
    assert log.verdict.contact is None, log.verdict.contact
    assert log.verdict.min_clearance_m >= MARGIN_M
    assert min(f.clearance_m for f in log.frames) >= MARGIN_M
    false = [(f.t_s, f.stop_reason) for f in log.frames if f.stop_reason in PLAUSIBILITY_STOPS]
    assert not false, false[:5]


def assert_completed(log: RunLog) -> None:
    """The navigation passed every waypoint on its estimate and stopped, ARRIVED; the run
    was judged there: arrived by the truth, or stuck short of the end (the ARRIVED stop is
    final)."""
    s = summarise(log)
    assert s["nav_arrived"] and s["nav_waypoints"] == s["waypoints_total"], s
    assert log.frames[-1].stop_reason == "ARRIVED" and log.frames[-1].speed_mps == 0.0
    assert (s["ended"], s["stuck_reason"]) in (("arrived", None), ("stuck", "ARRIVED")), s
    assert s["arrived"] == (s["ended"] == "arrived"), s


def assert_arrived_by_the_truth(log: RunLog) -> None:
    s = summarise(log)
    assert s["ended"] == "arrived" and s["arrived"], s
    assert s["waypoints_reached"] == s["waypoints_total"], s


# The runs whose navigation arrives on its estimate while the true vehicle stops short of the
# route's end, by the navigation's own rule applied to the truth: the standalone receiver's
# wander (CEP 10 m) lies partly along the last leg when the estimate passes the end, and the
# ARRIVED stop is final. Found when the runs were first judged by the truth (2026-12-22); a
# change that brings the truth to the end makes these fail (strict), to be taken off the list
# (loop-1km was, with the safety layer's speeds within what was seen; laser-failure,
# vcu-silence and estop were with the road fix: their routes run along a road, which takes the
# receiver's error across it out, estop's end passed 1.07 m off instead of 17.3 m).
SHORT_OF_THE_END = "the standalone receiver's error: the estimate passes the end, the truth not"
SCENARIOS_SHORT: tuple[str, ...] = ()
SCENARIOS = ("paper-fig8", "paper-fig9", "narrow-road", "loop-1km", "gps-outage",
             "laser-failure", "vcu-silence", "estop")


def _short(value: object, short: bool) -> object:
    mark = pytest.mark.xfail(strict=True, reason=SHORT_OF_THE_END)
    return pytest.param(value, marks=mark) if short else value


@pytest.mark.parametrize("name", SCENARIOS)
def test_every_reachable_waypoint_is_reached_without_touching_anything(name: str) -> None:
    log = drive(name)
    assert_safe(log)
    assert_completed(log)


@pytest.mark.parametrize("name", [_short(n, n in SCENARIOS_SHORT) for n in SCENARIOS])
def test_the_truth_reaches_every_waypoint(name: str) -> None:
    assert_arrived_by_the_truth(drive(name))


def test_fig8_leaves_the_road_round_the_side_obstacle_and_comes_back() -> None:
    log = drive("paper-fig8")
    track = log.track()

    def y_at(x: float) -> float:
        return float(np.interp(x, track[:, 0], track[:, 1]))

    assert abs(y_at(40.0)) < 1.0  # on the road's centre before it
    # beside the obstacle (y up to 1.0) the body's right side keeps the margin and its left
    # side is beyond the road's edge at 3.5 m: off the road
    beside = track[(track[:, 0] >= 61.0) & (track[:, 0] <= 64.0)]
    assert np.all(beside[:, 1] - 1.5 >= 1.0 + MARGIN_M - 1e-6)
    assert np.max(beside[:, 1]) + 1.5 > 3.5
    assert abs(y_at(140.0)) < 2.0  # and back on the road


def test_fig9_crosses_the_narrow_trench_and_keeps_clear_of_the_wide_one() -> None:
    log = drive("paper-fig9")
    track = log.track()
    crossing = track[(track[:, 0] > 79.0) & (track[:, 0] < 82.0)]
    assert len(crossing) and np.all(np.abs(crossing[:, 1]) < 40.0)  # through it, not round it
    assert track[-1, 0] > 140.0
    speeds = [f.speed_mps for f in log.frames if 80.0 - 3.5 <= f.x_m <= 80.8 + 5.0]
    assert min(speeds) < 4.0  # it slowed for the trench (the trench speed is 1.5 m/s)


def test_dead_end_stops_with_no_path_before_the_end_wall_and_ends_stuck() -> None:
    log = drive("dead-end")
    assert_safe(log)
    s = summarise(log)
    assert s["waypoints_reached"] == s["waypoints_total"] - 1  # the last lies beyond the wall
    # stuck: stood [judge] stuck_after_s (20 s by default) with NO_PATH, then the run ended,
    # well before the time limit of 60 s
    assert s["ended"] == "stuck" and s["stuck_reason"] == "NO_PATH", s
    stood = [f for f in log.frames if f.t_s >= log.frames[-1].t_s - 20.0 + 0.05]
    assert all(f.stop_reason == "NO_PATH" and f.speed_mps == 0.0 for f in stood)
    assert float(s["time_s"]) < 60.0 - 10.0  # type: ignore[arg-type]
    assert log.frames[-1].x_m < 69.5 - MARGIN_M


@pytest.mark.parametrize(
    ("name", "reason", "start", "end"),
    [
        ("gps-outage", "STALE_GPS", 20.0, 32.0),
        ("laser-failure", "STALE_LASER", 15.0, 20.0),
        ("laser-failure", "STALE_LASER", 32.0, 36.0),
        ("vcu-silence", "STALE_VEHICLE_STATE", 15.0, 19.0),
        ("estop", "OPERATOR", 15.0, 22.0),
    ],
)
def test_a_failure_stops_with_its_reason_and_the_vehicle_drives_on(
    name: str, reason: str, start: float, end: float
) -> None:
    log = drive(name)
    assert_safe(log)
    inside = during(log, start, end)
    stopped = [f for f in inside if f.mode == "STOP" and f.stop_reason == reason]
    assert stopped, {f.stop_reason for f in inside}
    first = stopped[0].t_s - start
    # the reason's own delay: a fix is missed after gps_fix_timeout_s (3 s); the rest at once
    assert first <= (3.3 if reason == "STALE_GPS" else 0.35), first
    # the stop holds to the end of the event, and the vehicle comes to rest or nearly
    assert all(f.mode == "STOP" for f in during(log, stopped[0].t_s, end - 0.05))
    assert min(f.speed_mps for f in during(log, stopped[0].t_s, end + 0.5)) < 1.0
    after = during(log, end + 1.0, end + 6.0)
    assert any(f.mode == "DRIVE" for f in after) and max(f.speed_mps for f in after) > 1.0
    assert_completed(log)


def test_estop_is_the_vcu_braking_hard_and_latching() -> None:
    log = drive("estop")
    inside = during(log, 15.0, 22.0)
    assert all(f.supervision == "SAFE_STOP" for f in inside[1:])
    at_rest = [f.t_s for f in inside if f.speed_mps == 0.0]
    assert at_rest and at_rest[0] < 15.0 + 2.0  # 6 m/s^2 from under 6 m/s
    assert any(f.supervision == "TRACKING" for f in during(log, 22.0, 24.0))


# Two more seeds of the receiver's noise here; all twenty are a campaign (README, "Campaigns":
# augv campaign loop-1km --seeds 20 --seed 1 --out DIR), not a test.
@pytest.mark.parametrize("seed", [2, 3])
def test_loop_1km_over_other_seeds(seed: int) -> None:
    log = drive("loop-1km", seed)
    s = summarise(log)
    assert_safe(log)
    assert_completed(log)
    ratio = float(s["distance_m"]) / float(s["route_length_m"])  # type: ignore[arg-type]
    assert 0.85 <= ratio <= 1.15, ratio  # no circling near waypoints


def ditch_at(speed_mps: float, folder: Path, safety: bool = True) -> Path:
    """ditch-head-on with its speeds set to ``speed_mps`` (its ``[config.guidance]``), the
    safety layer on or off (``[config.safety] enabled``)."""
    table = tomllib.loads(shipped_path(SCENARIO_FOLDER, "ditch-head-on.toml").read_text())
    table["config"]["guidance"] = {
        "max_speed_mps": speed_mps, "road_speed_mps": speed_mps,
        "cross_country_speed_mps": speed_mps,
    }
    table["config"]["safety"] = {"enabled": safety}
    path = folder / f"ditch-head-on-{speed_mps:g}-{'on' if safety else 'off'}.toml"
    path.write_bytes(tomli_w.dumps(table).encode())
    return path


@pytest.mark.parametrize("speed", [3.0, 5.0, 6.0, 8.0])
def test_a_ditch_met_head_on_is_stopped_for_at_any_speed(speed: float, tmp_path: Path) -> None:
    """A 6 m ditch across the way that the pitched scanner sees 5.5 m ahead: whatever the
    configured speed, the body never reaches its edge and the vehicle stops before it (on the
    truth: the footprint's clearance to the ditch stays positive, the front axle ends at rest
    short of the edge)."""
    sc = load_scenario(str(ditch_at(speed, tmp_path)))
    cfg, devices = configure(sc)
    assert cfg.nav.guidance.max_speed_mps == speed
    log = FastRun(sc, cfg.nav, devices, None).run()
    edge = sc.spec.trenches[0].rect_m[0]  # type: ignore[index]
    assert log.verdict.contact is None, log.verdict.contact
    assert log.verdict.min_clearance_m > 0.1
    last = log.frames[-20:]
    assert all(f.speed_mps == 0.0 for f in last) and last[-1].x_m < edge
    assert all(f.mode == "STOP" or f.speed_cmd_mps == 0.0 for f in last)


def test_without_the_safety_layer_the_ditch_is_driven_into(tmp_path: Path) -> None:
    """The same at 6 m/s with ``[safety] enabled = false``: the planner alone sees the ditch
    5.5 m ahead, too late to stop, and the body reaches it (what the test above would catch)."""
    sc = load_scenario(str(ditch_at(6.0, tmp_path, safety=False)))
    cfg, devices = configure(sc)
    assert not cfg.nav.safety.enabled
    log = FastRun(sc, cfg.nav, devices, None).run()
    # the judge ends the run at the body's first contact, with what it met
    assert log.ended == "collision" and log.verdict.contact is not None
    assert log.verdict.contact.what == ("ditch",), log.verdict.contact
