"""Speed within what was seen (augv.core.seen): the stopping-distance bound, the pitched
scanner's ground range and the front scanner's clear range along the path, on scans ray-cast in
an independent world (tests/fusion_world.py), and the frame's speed limits they become."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from augv.core.grid import Grid
from augv.core.mounts import default_scanners
from augv.core.odometry import Pose2D
from augv.core.protocols.scan import BeamReason, Scan
from augv.core.seen import (
    BeamCache,
    PathAhead,
    SeenMemory,
    clear_range,
    ground_range,
    stopping_speed,
)
from tests.fusion_world import FRONT, TERRAIN, Box, Trench, World, sensor_scan

SCANNERS = default_scanners()
VIEW = Grid(75, 75, 0.2, 3.0, 7.5)
HALF_LANE = 1.5 + 0.2  # the body's half width and the lateral margin
STILL = (1.0, 0.0, 0.0, 0.0)  # the scan taken where the vehicle is now
LINE_M = 2.0 / math.tan(math.radians(20.0))  # where the pitched line meets flat ground


@settings(max_examples=200, deadline=None)
@given(d=st.floats(0.0, 200.0), a=st.floats(0.1, 10.0), t=st.floats(0.0, 2.0),
       m=st.floats(0.0, 5.0))
def test_the_speed_stops_within_the_distance_seen(d: float, a: float, t: float, m: float) -> None:
    """``v t + v² / (2a) = d - m`` at the bound (0 without room), and it only grows with d."""
    v = stopping_speed(d, a, t, m)
    if d <= m:
        assert v == 0.0
    else:
        assert v * t + v * v / (2 * a) == pytest.approx(d - m, rel=1e-9, abs=1e-9)
    assert stopping_speed(d + 1.0, a, t, m) >= v
    if t == 0.0:
        assert v == pytest.approx(math.sqrt(2 * a * max(0.0, d - m)))


def path_through(points: list[tuple[float, float]]) -> PathAhead:
    """The path's cells along a polyline in the vehicle frame, every 0.1 m, from the grid's near
    edge (as the planner's path starts), and the body's front before it."""
    cells: list[tuple[int, int]] = []
    for (x0, y0), (x1, y1) in itertools.pairwise(points):
        n = max(1, math.ceil(math.hypot(x1 - x0, y1 - y0) / 0.1))
        for k in range(n + 1):
            rc = VIEW.cell_of(x0 + (x1 - x0) * k / n, y0 + (y1 - y0) * k / n)
            if rc is not None and (not cells or cells[-1] != rc):
                cells.append(rc)
    path = PathAhead.empty(len(cells))
    path.fill(np.array(cells), VIEW.x_min_m, VIEW.y_max_m, VIEW.resolution_m, 0.0)
    return path


STRAIGHT = [(3.1, 0.0), (18.0, 0.0)]


def terrain(world: World) -> Scan:
    return sensor_scan(world, TERRAIN, (0.0, 0.0, 0.0), 10.0)


def front(world: World) -> Scan:
    return sensor_scan(world, FRONT, (0.0, 0.0, 0.0), 10.0)


def ground(world: World, path: PathAhead, carry: tuple[float, ...] = STILL) -> float | None:
    return ground_range(terrain(world), carry, path, HALF_LANE, SCANNERS["terrain"],
                        BeamCache(SCANNERS["terrain"]))


def test_on_flat_ground_the_pitched_line_is_seen_5_5_m_ahead() -> None:
    assert ground(World(), path_through(STRAIGHT)) == pytest.approx(LINE_M, abs=0.02)


def test_what_the_vehicle_has_driven_since_the_scan_counts_against_it() -> None:
    """A scan taken 0.5 m back (0.1 s at 5 m/s): the line is 0.5 m nearer now."""
    back = (1.0, 0.0, -0.5, 0.0)
    assert ground(World(), path_through(STRAIGHT), back) == pytest.approx(LINE_M - 0.5, abs=0.02)


def test_the_lane_follows_the_path() -> None:
    """A box to the right, outside the lane straight ahead: it hides nothing of that lane. The
    path bending right at 3.3 m takes the lane behind it: the range ends at the box."""
    world = World(boxes=[Box(4.0, 4.6, -2.8, -1.9, 1.0)])
    assert ground(world, path_through(STRAIGHT)) == pytest.approx(LINE_M, abs=0.02)
    right = [(3.1, 0.0), (3.3, 0.0), (3.3 + 10 * math.cos(0.7), -10 * math.sin(0.7))]
    seen = ground(world, path_through(right))
    assert seen is not None and 3.6 < seen < 4.6


def test_a_box_in_the_lane_hides_the_ground_behind_it() -> None:
    world = World(boxes=[Box(3.6, 4.2, -0.6, 0.6, 1.0)])
    assert ground(world, path_through(STRAIGHT)) == pytest.approx(3.6, abs=0.15)


def test_past_the_path_s_end_the_lane_goes_on_straight() -> None:
    """A path that ends 4 m ahead (a goal near ahead): the line 5.5 m ahead is where its lane,
    carried on straight, was seen."""
    assert ground(World(), path_through([(3.1, 0.0), (4.0, 0.0)])) == pytest.approx(
        LINE_M, abs=0.02)


def test_a_lane_that_turns_away_before_the_line_takes_the_ground_seen_straight_ahead() -> None:
    """A path turning 90° left 3.3 m ahead: its lane (1.7 m either side) ends 5.0 m ahead and
    never meets the line 5.5 m ahead; the range is the line's, straight ahead, not none (which
    would hold the speed at 0)."""
    turn = [(3.1, 0.0), (3.3, 0.0), (3.3, 7.0)]
    assert ground(World(), path_through(turn)) == pytest.approx(LINE_M, abs=0.02)


def test_a_box_beside_the_lane_does_not() -> None:
    world = World(boxes=[Box(3.6, 4.2, 2.5, 3.5, 1.0)])
    assert ground(world, path_through(STRAIGHT)) == pytest.approx(LINE_M, abs=0.02)


def test_a_ditch_is_ground_seen_missing_up_to_where_the_beams_end() -> None:
    """The line falls into a ditch across the way: the hole is observed (the fusion marks it),
    the beams end on its floor beyond the line's flat-ground distance."""
    world = World(trenches=[Trench(5.0, 11.0, -20.0, 20.0, 1.5)])
    seen = ground(world, path_through(STRAIGHT))
    assert seen is not None and seen > LINE_M


def test_beams_that_say_nothing_see_nothing() -> None:
    scan = terrain(World())
    blind = Scan(scan.source, scan.host_time, scan.angles, np.full_like(scan.ranges, np.nan),
                 np.full(scan.angles.shape, BeamReason.DAZZLE, np.uint8))
    assert ground_range(blind, STILL, path_through(STRAIGHT), HALF_LANE, SCANNERS["terrain"],
                        BeamCache(SCANNERS["terrain"])) is None


def test_the_front_scanner_sees_the_path_free_up_to_a_corner_it_cannot_see_round() -> None:
    """Open ground: the whole path is seen. A block on the left, the path turning left round
    its far side: the clear range ends at the last point whose sight line passes the block."""
    import shapely

    path = path_through([(3.1, 0.0), (9.0, 0.0), (9.0, 6.0)])
    n = path.n - 1  # the path's own points (the last goes on past its end, out of range here)
    assert clear_range(front(World()), STILL, path, SCANNERS["front"]) == pytest.approx(
        path.along[n - 1])
    block = Box(6.0, 8.0, 0.8, 2.5, 1.5)
    seen = clear_range(front(World(boxes=[block])), STILL, path, SCANNERS["front"])
    solid = shapely.box(block.x0, block.y0, block.x1, block.y1)
    sight = [shapely.LineString([(0.8, 0.0), tuple(p)]) for p in path.pts[:n]]
    last = int(np.nonzero(path.along[:n] <= seen + 1e-9)[0][-1])
    assert 9.0 < seen < path.along[n - 1]
    assert not sight[last].intersects(solid) and sight[last + 1].distance(solid) < 0.1


def test_a_box_on_the_path_ends_the_clear_range_before_it() -> None:
    path = path_through(STRAIGHT)
    seen = clear_range(front(World(boxes=[Box(10.0, 11.0, -0.5, 0.5, 1.5)])), STILL, path,
                       SCANNERS["front"])
    assert 9.5 <= seen < 10.0


def test_a_frame_without_a_new_scan_carries_the_ranges_on() -> None:
    memory = SeenMemory(5.5, 17.0, 10.0, 2.0)
    assert memory.carried_to(Pose2D(10.3, 2.4, 0.0)) == pytest.approx((5.0, 16.5))
    assert SeenMemory(None, 1.0, 0.0, 0.0).carried_to(Pose2D(5.0, 0.0, 0.0)) == (None, 0.0)
