"""The road fix in the closed loop (fast mode: the real frame step, the simulated camera and
receiver): a receiver 9 m off to the right of the road and 3 m ahead, constantly, on a route
that follows a road east, round a 40 m curve (rounded by two 45 degree chords, its points on the
road) and north. Judged by the truth: without the road fix the vehicle takes the curve where
the receiver puts it, metres off the waypoints on it; with it the true track passes no waypoint
farther than a perfect receiver's does (what is left is the guidance's own: the look-ahead
rounds the curve inside it), within 2 m, but the end: the vehicle stops there by its estimate
along the straight road, which no road corrects."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import pytest

from augv.app.sim.setup import configure
from augv.world.fast import FastRun
from augv.world.passing import passing_distances
from augv.world.scenario import load_scenario

pytestmark = pytest.mark.slow

R = 40.0
ARC = [(round(100.0 + R * math.sin(a), 3), round(R - R * math.cos(a), 3))
       for a in (math.pi / 2 * i / 12 for i in range(13))]
ROAD = [(-20.0, 0.0), *ARC, (140.0, 170.0)]
ROUTE = [(0.0, 0.0), (50.0, 0.0), (100.0, 0.0), ARC[6], (140.0, 40.0), (140.0, 90.0),
         (140.0, 140.0)]


def scenario_text(offset_m: tuple[float, float]) -> str:
    return f"""
name = "road-offset-curve"
seed = 5
time_limit_s = 180.0
[route]
points_m = {[list(p) for p in ROUTE]}
[[roads]]
points_m = {[list(p) for p in ROAD]}
width_m = 7.0
[gps.noise]
cep_m = 0.0
jump_m = 0.0
outage_rate_hz = 0.0
[[events]]
kind = "gps_jump"
t_s = 0.0
until_s = 180.0
offset_m = {list(offset_m)}
"""


def drive(tmp_path: Path, offset_m: tuple[float, float], road_fix: bool) -> tuple[list[float],
                                                                                  FastRun]:
    p = tmp_path / "road.toml"
    p.write_text(scenario_text(offset_m))
    scenario = load_scenario(p)
    cfg, devices = configure(scenario)
    nav = dataclasses.replace(cfg.nav,
                              road_fix=dataclasses.replace(cfg.nav.road_fix, enabled=road_fix))
    fr = FastRun(scenario, nav, devices)
    log = fr.run()
    assert log.ended == "arrived"
    passes = passing_distances(log, fr.world)
    assert all(p.on_road for p in passes)
    return [p.distance_m for p in passes[1:]], fr  # the start is where the vehicle is put


def test_a_constant_receiver_offset_is_taken_out_on_the_road(tmp_path: Path) -> None:
    perfect, _ = drive(tmp_path, (0.0, 0.0), False)
    without, _ = drive(tmp_path, (3.0, -9.0), False)
    with_fix, fr = drive(tmp_path, (3.0, -9.0), True)
    print("passing distances, perfect receiver / offset without / with the road fix (m):",
          perfect, without, with_fix)
    assert max(with_fix) <= 2.0, with_fix
    # none passed farther than with a perfect receiver; but the end, where the vehicle stops by
    # its estimate along the straight road, which no road corrects
    assert max(a - b for a, b in zip(with_fix[:-1], perfect[:-1], strict=True)) < 0.3
    assert max(without) > 4.0, without
    stats = fr.state.estimator.stats
    assert stats["road_used"] > 300
    assert sum(v for k, v in stats.items() if k.startswith("road_refused_")) < stats["road_used"]
