"""Waypoint advance rules and the guidance geometry, on hand-computed cases and properties."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from augv.core.config import load_section
from augv.core.errors import ConfigError, InputError
from augv.core.geodesy import LocalFrame
from augv.core.route import LocalRoute
from augv.core.waypoints import WaypointConfig, WaypointTracker

FRAME = LocalFrame(1.3, 103.8)


def route(points: list[tuple[float, float]], limits: list[float] | None = None) -> LocalRoute:
    return LocalRoute(
        frame=FRAME,
        east_m=np.array([p[0] for p in points], dtype=float),
        north_m=np.array([p[1] for p in points], dtype=float),
        names=tuple(f"wp{i}" for i in range(len(points))),
        speed_limit_mps=np.array(limits if limits is not None else [math.nan] * len(points)),
    )


STRAIGHT = [(0.0, 0.0), (100.0, 0.0), (200.0, 0.0)]
LEFT_TURN = [(0.0, 0.0), (100.0, 0.0), (100.0, 100.0)]


def test_start_on_the_first_leg_makes_p1_active() -> None:
    t = WaypointTracker(route(STRAIGHT))
    g = t.update(5.0, 12.0, 0.0)  # 12 m from the first leg: within start_radius_m = 20
    assert (g.index, g.count, g.name, g.arrived) == (1, 3, "wp1", False)
    t = WaypointTracker(route(STRAIGHT))
    assert t.update(-10.0, 15.0, 0.0).index == 1  # 18 m from P0
    t = WaypointTracker(route(STRAIGHT))
    assert t.update(60.0, -19.0, 0.0).index == 1  # parked beside the first leg
    t = WaypointTracker(route(STRAIGHT))
    assert t.update(110.0, 5.0, 0.0).index == 2  # already past P1: passed at once


def test_start_far_from_p0_drives_to_p0_first() -> None:
    t = WaypointTracker(route(STRAIGHT))
    g = t.update(-50.0, 0.0, 0.0)  # 50 m before P0
    assert g.index == 0
    assert (g.waypoint_x_m, g.waypoint_y_m, g.waypoint_distance_m) == (50.0, 0.0, 50.0)
    assert g.remaining_m == pytest.approx(250.0)  # the start leg plus the route
    assert (g.lookahead_east_m, g.lookahead_north_m) == pytest.approx((-35.0, 0.0))
    assert g.speed_limit_mps is None
    assert t.update(-3.0, 0.0, 0.0).index == 1  # within the acceptance radius of P0


def test_passed_along_the_leg_with_a_10_m_lateral_error() -> None:
    # 10 m beside the route a 4 m radius is never reached; the projection passes the waypoint.
    t = WaypointTracker(route(STRAIGHT))
    for x in (0.0, 20.0, 60.0, 99.9):
        assert t.update(x, 10.0, 0.0).index == 1
    assert t.update(100.0, 10.0, 0.0).index == 2
    radius_only = WaypointTracker(route(STRAIGHT), WaypointConfig(corner_zone_m=0.0))
    radius_only.update(0.0, 10.0, 0.0)
    assert radius_only.update(99.9, 10.0, 0.0).index == 1


def test_arrival_by_passing_the_end_or_by_its_radius() -> None:
    t = WaypointTracker(route(STRAIGHT))
    t.update(0.0, 10.0, 0.0)
    t.update(150.0, 10.0, 0.0)
    g = t.update(199.0, 10.0, 0.0)  # 10.05 m from the end, not past it
    assert (g.index, g.arrived) == (2, False)
    g = t.update(200.5, 10.0, 0.0)
    assert (g.index, g.arrived) == (2, True)
    # ARRIVED holds, and guidance points at the last waypoint
    g = t.update(150.0, 0.0, 0.0)
    assert g.arrived and g.index == 2
    assert (g.lookahead_east_m, g.lookahead_north_m) == (200.0, 0.0)
    assert g.remaining_m == 0.0
    t2 = WaypointTracker(route(STRAIGHT))
    t2.update(0.0, 0.0, 0.0)
    t2.update(150.0, 0.0, 0.0)
    assert t2.update(196.5, 1.0, 0.0).arrived  # 3.6 m short: inside arrival_radius_m = 4


def test_corner_cut_counts_only_near_the_corner_and_nearer_the_next_leg() -> None:
    def fresh() -> WaypointTracker:
        t = WaypointTracker(route(LEFT_TURN))
        t.update(0.0, 0.0, 0.0)
        return t

    # 10 m along the leg before P1, 8 m left of it: nearer leg A (8) than leg B (10)
    assert fresh().update(90.0, 8.0, 0.0).index == 1
    # 5 m before P1, 8 m left: nearer B (5) than A (8), inside the 15 m zone -> passed
    assert fresh().update(95.0, 8.0, 0.0).index == 2
    # nearer B (16) than A (20) but 16 m before P1, outside the zone
    assert fresh().update(84.0, 20.0, 0.0).index == 1


def test_a_hairpin_beside_the_leg_does_not_take_the_switch_early() -> None:
    hairpin = [(0.0, 0.0), (100.0, 0.0), (0.0, 6.0)]
    t = WaypointTracker(route(hairpin))
    t.update(0.0, 0.0, 0.0)
    for x in (20.0, 50.0, 80.0):
        assert t.update(x, 4.0, 0.0).index == 1  # nearer the returning leg, far from P1
    assert t.update(101.0, 1.0, math.pi).index == 2


def test_lookahead_point_on_the_polyline_in_the_vehicle_frame() -> None:
    t = WaypointTracker(route(LEFT_TURN))
    t.update(0.0, 0.0, 0.0)
    g = t.update(90.0, 0.0, 0.0)
    # projection at 90 m, carrot 15 m further: 5 m up the second leg
    assert (g.lookahead_east_m, g.lookahead_north_m) == pytest.approx((100.0, 5.0))
    assert (g.lookahead_x_m, g.lookahead_y_m) == pytest.approx((10.0, 5.0))
    assert math.degrees(g.lookahead_bearing_rad) == pytest.approx(26.565, abs=1e-3)
    assert (g.waypoint_x_m, g.waypoint_y_m) == pytest.approx((10.0, 0.0))
    assert g.cross_track_m == 0.0 and g.remaining_m == pytest.approx(110.0)
    # heading north: the same points seen from a vehicle pointing up the map
    g = t.update(90.0, 0.0, math.pi / 2)
    assert (g.lookahead_x_m, g.lookahead_y_m) == pytest.approx((5.0, -10.0))
    assert math.degrees(g.lookahead_bearing_rad) == pytest.approx(-63.435, abs=1e-3)
    assert math.degrees(g.waypoint_bearing_rad) == pytest.approx(-90.0)
    # 3 m right of the leg, heading west: cross-track is negative (right of the leg)
    g = t.update(50.0, -3.0, math.pi)
    assert g.cross_track_m == pytest.approx(-3.0)
    assert (g.lookahead_x_m, g.lookahead_y_m) == pytest.approx((-15.0, -3.0))


def test_speed_limit_is_the_lowest_to_the_lookahead_point() -> None:
    r = route(LEFT_TURN, limits=[5.0, 3.0, math.nan])
    t = WaypointTracker(r)
    assert t.update(0.0, 0.0, 0.0).speed_limit_mps == 5.0
    assert t.update(50.0, 0.0, 0.0).speed_limit_mps == 5.0  # carrot at 65 m, first leg
    assert t.update(90.0, 0.0, 0.0).speed_limit_mps == 3.0  # carrot on the second leg
    free = WaypointTracker(route(LEFT_TURN))
    assert free.update(50.0, 0.0, 0.0).speed_limit_mps is None


def test_index_never_goes_back_and_bad_poses_are_refused() -> None:
    t = WaypointTracker(route(STRAIGHT))
    t.update(0.0, 0.0, 0.0)
    assert t.update(120.0, 0.0, 0.0).index == 2
    assert t.update(10.0, 0.0, 0.0).index == 2  # an estimate that jumps back
    for bad in ((math.nan, 0.0, 0.0), (0.0, math.inf, 0.0), (0.0, 0.0, math.nan)):
        with pytest.raises(InputError, match="finite"):
            t.update(*bad)


def test_waypoint_config_from_toml_table() -> None:
    cfg = load_section(WaypointConfig, {"lookahead_m": 20.0}, "f [waypoints]")
    assert cfg.lookahead_m == 20.0 and cfg.acceptance_radius_m == 4.0
    with pytest.raises(ConfigError, match=r"'lookahead_m' = 0\.1 .*from 0\.5"):
        load_section(WaypointConfig, {"lookahead_m": 0.1}, "f [waypoints]")


# --- properties -------------------------------------------------------------------------------


@st.composite
def polylines(draw: st.DrawFn) -> list[tuple[float, float]]:
    n = draw(st.integers(2, 8))
    pts = [(0.0, 0.0)]
    for _ in range(n - 1):
        length = draw(st.floats(5.0, 150.0))
        angle = draw(st.floats(-math.pi, math.pi))
        pts.append((pts[-1][0] + length * math.cos(angle), pts[-1][1] + length * math.sin(angle)))
    return pts


def walk(pts: list[tuple[float, float]], step: float) -> list[tuple[float, float, float, float]]:
    """(east, north, heading, arc position) every ``step`` metres along the polyline and 10 m
    past its end."""
    out = []
    arc = 0.0
    for (ae, an), (be, bn) in itertools.pairwise(pts):
        length = math.hypot(be - ae, bn - an)
        h = math.atan2(bn - an, be - ae)
        for s in np.arange(0.0, length, step):
            f = s / length
            out.append((ae + f * (be - ae), an + f * (bn - an), h, arc + s))
        arc += length
    (ae, an), (be, bn) = pts[-2], pts[-1]
    h = math.atan2(bn - an, be - ae)
    for s in np.arange(0.0, 10.0, step):
        out.append((be + s * math.cos(h), bn + s * math.sin(h), h, arc + s))
    return out


def _apart(pts: list[tuple[float, float]], margin: float) -> bool:
    """No two legs that do not share a waypoint come within ``margin`` of each other: a route
    that folds back onto itself that closely has waypoints reached from another leg, by the
    radius rule or the corner cut (the next leg running back beside the vehicle)."""
    a = np.array(pts)
    for k in range(len(pts) - 1):
        # points every 0.25 m along leg k, against every leg not adjacent to it
        n = max(2, int(np.hypot(*(a[k + 1] - a[k])) / 0.25) + 1)
        samples = a[k] + np.linspace(0.0, 1.0, n)[:, None] * (a[k + 1] - a[k])
        for j in range(len(pts) - 1):
            if abs(j - k) < 2:
                continue
            if min(_segment_distance(q, a[j], a[j + 1]) for q in samples) <= margin:
                return False
    return True


@settings(max_examples=80, deadline=None)
@given(polylines())
def test_on_the_route_every_waypoint_is_passed_in_order_at_its_place(
    pts: list[tuple[float, float]],
) -> None:
    cfg = WaypointConfig()
    assume(_apart(pts, max(cfg.acceptance_radius_m, cfg.arrival_radius_m) + 1.0))
    arcs = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(np.array(pts), axis=0).T))])
    t = WaypointTracker(route(pts), cfg)
    switched: dict[int, float] = {}
    last = -1
    for e, n, h, arc in walk(pts, 0.5):
        g = t.update(e, n, h)
        assert g.index >= last
        for k in range(max(last, 0), g.index):
            switched.setdefault(k, arc)
        if g.arrived:
            switched.setdefault(len(pts) - 1, arc)
        last = g.index
    assert t.arrived
    # P0 is the start; every other waypoint is passed no earlier than the corner zone or the
    # radius before it, and no later than one sample after it
    early = max(cfg.corner_zone_m, cfg.acceptance_radius_m, cfg.arrival_radius_m)
    for k in range(1, len(pts)):
        assert arcs[k] - early - 1e-9 <= switched[k] <= arcs[k] + 0.5 + 1e-9, (k, switched)


@settings(max_examples=60, deadline=None)
@given(polylines(), st.integers(0, 2**31 - 1))
def test_with_10_m_errors_the_index_only_moves_forward_and_guidance_is_sane(
    pts: list[tuple[float, float]], seed: int
) -> None:
    rng = np.random.default_rng(seed)
    t = WaypointTracker(route(pts))
    poly = np.array(pts)
    last = -1
    for e, n, h, _ in walk(pts, 2.0):
        r, ang = 10.0 * math.sqrt(rng.random()), rng.uniform(-math.pi, math.pi)
        g = t.update(e + r * math.cos(ang), n + r * math.sin(ang), h + rng.normal(0.0, 0.05))
        assert last <= g.index <= len(pts) - 1
        last = g.index
        values = [g.waypoint_x_m, g.lookahead_x_m, g.lookahead_y_m, g.lookahead_bearing_rad]
        assert all(math.isfinite(v) for v in values)
        assert -math.pi <= g.lookahead_bearing_rad < math.pi
        assert g.remaining_m >= 0.0 or g.index == 0
        if g.index > 0:  # the look-ahead point lies on the route polyline
            c = np.array([g.lookahead_east_m, g.lookahead_north_m])
            assert min(_segment_distance(c, a, b) for a, b in itertools.pairwise(poly)) < 1e-6
    # the walk ends 10 m past the end and the error is at most 10 m: arrived or nearly there
    assert t.arrived or (t.index == len(pts) - 1)


def _segment_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> float:
    d = b - a
    f = float(np.clip((p - a) @ d / (d @ d), 0.0, 1.0))
    return float(np.hypot(*(p - (a + f * d))))
