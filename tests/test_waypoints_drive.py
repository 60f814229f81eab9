"""Closed loop: a simulated vehicle steers toward the bearing of the waypoint tracker's
look-ahead point, computed from the estimator's pose, which sees the GPS simulator's 10 m CEP
wander, multipath jumps and outages. Over several seeds and two routes: no waypoint skipped, no
circling (distance driven within 15 % of the route's length), ARRIVED at the end."""

from __future__ import annotations

import dataclasses
import itertools
import math

import numpy as np
import pytest

from augv.core.waypoints import WaypointConfig, WaypointTracker
from tests import nav_drive
from tests.nav_drive import drive, follow_guidance, local_route, loop_points, zigzag_points

ROUTES = {"loop": loop_points(), "zigzag": zigzag_points()}


@pytest.mark.parametrize("name", sorted(ROUTES))
@pytest.mark.parametrize("seed", range(4))
def test_closed_loop_reaches_every_waypoint_in_order(name: str, seed: int) -> None:
    pts = ROUTES[name]
    route = local_route(pts)
    cfg = WaypointConfig()
    log, _, trk = drive(follow_guidance(), 400.0, seed, route=route, wp_cfg=cfg)
    assert trk is not None
    a = log.arrays()
    length = route.length_m()
    print(
        f"{name} seed {seed}: ARRIVED at {log.arrived_at_s} s, driven {log.odometer_m:.0f} m "
        f"of {length:.0f} m ({log.odometer_m / length:.3f}), truth ended "
        f"{math.hypot(a['true_e'][-1] - pts[-1][0], a['true_n'][-1] - pts[-1][1]):.1f} m from "
        "the last waypoint"
    )
    assert log.arrived_at_s is not None and trk.arrived
    # no circling: the distance driven is the route's within 15 %
    assert 0.85 * length <= log.odometer_m <= 1.15 * length
    # no waypoint skipped: the active index went up one waypoint at a time, through all
    idx = [g.index for g in log.guidance if g is not None]
    first = len(log.guidance) - len(idx)  # samples before the first pose
    assert all(b - a in (0, 1) for a, b in itertools.pairwise(idx))
    assert sorted(set(idx)) == list(range(idx[0], len(pts)))
    assert idx[0] <= 1
    # and each was left where the estimate had come to it: not behind the corner zone of its
    # leg (checked here from the geometry, not by the tracker's own rules)
    e, n = a["e"], a["n"]
    for k in range(1, len(pts) - 1):
        i = first + idx.index(k + 1)  # first sample with waypoint k left behind
        (ae, an), (be, bn) = pts[k - 1], pts[k]
        leg = math.hypot(be - ae, bn - an)
        along = ((e[i] - ae) * (be - ae) + (n[i] - an) * (bn - an)) / leg
        assert along >= leg - cfg.corner_zone_m - 1.0, (k, along, leg)
    # the truth passed near every waypoint, within the receiver's error
    raw = np.hypot(*np.array(log.gps_error).T).max()
    for p in pts[1:]:
        closest = np.min(np.hypot(a["true_e"] - p[0], a["true_n"] - p[1]))
        assert closest < raw + cfg.corner_zone_m


class _RadiusOnly(WaypointTracker):
    """The naive rule: a waypoint is passed only within the acceptance radius."""

    def _passed(self, k: int, p: tuple[float, float]) -> bool:
        wp = self.route.east_m[k], self.route.north_m[k]
        return math.hypot(p[0] - wp[0], p[1] - wp[1]) <= self.cfg.acceptance_radius_m


def test_with_the_radius_rule_alone_the_same_drive_circles(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    # the closed loop above can fail: seed 3 (a receiver some 20 m off) with a radius-only
    # tracker misses a waypoint and turns back for it
    monkeypatch.setattr(nav_drive, "WaypointTracker", _RadiusOnly)
    route = local_route(ROUTES["loop"])
    log, _, _ = drive(follow_guidance(), 400.0, 3, route=route)
    assert log.odometer_m > 1.15 * route.length_m()


def test_same_inputs_same_guidance_bit_for_bit() -> None:
    def run(seed: int) -> list[tuple[object, ...]]:
        route = local_route(ROUTES["zigzag"])
        log, _, _ = drive(follow_guidance(), 40.0, seed, route=route)
        return [dataclasses.astuple(g) for g in log.guidance if g is not None]

    a, b = run(1), run(1)
    assert a == b and len(a) > 300
    assert run(2) != a
