"""Road centroids: the datagram parser and the ego-motion that carries them to the frame time."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from augv.core.config import GridConfig, NavConfig
from augv.core.costmap import CostMapParams, build_cost_map
from augv.core.fusion import FusionConfig, fusion_update, new_fusion_state
from augv.core.grid import Grid
from augv.core.mounts import default_scanners
from augv.core.roads import (
    MAX_DATAGRAM_BYTES,
    RoadCentroids,
    RoadConfig,
    RoadRejection,
    RoadStatus,
    parse_road_centroids,
    roads_in_vehicle_frame,
)
from tests.fusion_world import arc_pose

GOOD = {"type": "road_centroids", "version": 1, "seq": 7, "latency_s": 0.04,
        "points_m": [[3.0, 0.5], [10.0, 0.8], [18.0, 1.5]]}


def datagram(**changes: object) -> bytes:
    msg = dict(GOOD)
    for key, value in changes.items():
        if value is _DROP:
            msg.pop(key)
        else:
            msg[key] = value
    return json.dumps(msg).encode()


_DROP = object()


def test_good_datagram() -> None:
    got = parse_road_centroids(datagram(), received_s=500.0)
    assert isinstance(got, RoadCentroids)
    np.testing.assert_array_equal(got.points_m, [[3.0, 0.5], [10.0, 0.8], [18.0, 1.5]])
    assert got.time_s == pytest.approx(499.96) and got.seq == 7
    none = parse_road_centroids(datagram(points_m=[], latency_s=0), received_s=1.0)
    assert isinstance(none, RoadCentroids) and none.points_m.shape == (0, 2)
    assert none.time_s == 1.0
    spaced = b' \n{ "version": 1, "type": "road_centroids", "points_m": [[1, -2]], ' \
        b'"latency_s": 0.1, "seq": 4294967295 }\n'
    got = parse_road_centroids(spaced, 2.0)
    assert isinstance(got, RoadCentroids) and got.points_m.tolist() == [[1.0, -2.0]]


@pytest.mark.parametrize(
    ("data", "needle"),
    [
        (b"", "not JSON"),
        (b"\xff\xfe{}", "not UTF-8"),
        (b"[1, 2]", "not a JSON object"),
        (b"{" * 5000, "not JSON"),
        (b"[" * 4000 + b"]" * 4000, "not JSON"),
        (b" " * (MAX_DATAGRAM_BYTES + 1), f"more than {MAX_DATAGRAM_BYTES}"),
        (datagram(type="lane"), "type 'lane'"),
        (datagram(version=2), "version 2"),
        (datagram(version=True), "version True"),
        (datagram(seq=-1), "seq -1"),
        (datagram(seq=2**32), "seq 4294967296"),
        (datagram(seq=1.0), "seq 1.0"),
        (datagram(latency_s=-0.1), "latency_s -0.1"),
        (datagram(latency_s=60), "latency_s 60"),
        (datagram(latency_s="0.1"), "latency_s '0.1'"),
        (datagram(latency_s=_DROP), "missing key 'latency_s'"),
        (datagram(colour="red"), "unknown key 'colour'"),
        (datagram(points_m={"x": 1}), "points_m is not an array"),
        (datagram(points_m=[[1.0, 2.0, 3.0]]), "points_m[0] is not an [x, y] pair"),
        (datagram(points_m=[[1.0, 2.0], 5]), "points_m[1] is not an [x, y] pair"),
        (datagram(points_m=[[1.0, True]]), "points_m[0] = [1.0, True]"),
        (datagram(points_m=[[1e21, 0.0]]), "within ±200.0 m"),
        (datagram(points_m=[[0.0, 0.0]] * 257), "257 points"),
        (b'{"type": "road_centroids", "version": 1, "seq": 1, "latency_s": NaN, '
         b'"points_m": []}', "NaN is not a number"),
        (b'{"type": "road_centroids", "version": 1, "seq": 1, "latency_s": 0, '
         b'"points_m": [[Infinity, 0]]}', "Infinity is not a number"),
        (b'{"type": "road_centroids", "version": 1, "seq": 1, "seq": 2, "latency_s": 0, '
         b'"points_m": []}', "duplicate key 'seq'"),
        (b'{"type": "road_centroids", "version": 1, "seq": 1, "latency_s": 1e400, '
         b'"points_m": []}', "latency_s inf"),
    ],
)
def test_bad_datagrams_are_refused_with_a_reason(data: bytes, needle: str) -> None:
    got = parse_road_centroids(data, 100.0)
    assert isinstance(got, RoadRejection)
    assert needle in got.reason


def test_bad_receive_time_or_type_is_refused() -> None:
    assert isinstance(parse_road_centroids(datagram(), math.nan), RoadRejection)
    assert isinstance(parse_road_centroids("text", 1.0), RoadRejection)  # type: ignore[arg-type]


@settings(max_examples=500, deadline=None)
@given(st.binary(max_size=300) | st.from_regex(rb'\{"[a-z_]*": ?[\[\]0-9.,eE+\- ]*\}'))
def test_parse_never_raises(data: bytes) -> None:
    got = parse_road_centroids(data, 10.0)
    assert isinstance(got, RoadCentroids | RoadRejection)


@settings(max_examples=200, deadline=None)
@given(points=st.lists(st.tuples(st.floats(-200, 200), st.floats(-200, 200)), max_size=256),
       seq=st.integers(0, 2**32 - 1), latency=st.floats(0.0, 5.0))
def test_any_valid_message_round_trips(points, seq, latency) -> None:
    data = json.dumps({"type": "road_centroids", "version": 1, "seq": seq,
                       "latency_s": latency, "points_m": [list(p) for p in points]}).encode()
    got = parse_road_centroids(data, 1000.0)
    assert isinstance(got, RoadCentroids)
    assert got.points_m.tolist() == [list(p) for p in points] and got.seq == seq
    assert got.time_s == 1000.0 - latency


# --- ego-motion ---------------------------------------------------------------------------------

CFG = FusionConfig()
SCANNERS = default_scanners()
GRID = Grid.from_config(GridConfig())


def driven_state(speed: float, yaw_rate: float, frames: int, t0: float = 1000.0):
    """A fusion state after ``frames`` updates 0.1 s apart of the vehicle's measured motion."""
    state = new_fusion_state(CFG, GRID)
    for k in range(frames):
        state, _ = fusion_update(state, {}, speed_mps=speed, yaw_rate_rps=yaw_rate,
                                 now_s=t0 + k * 0.1, cfg=CFG, scanners=SCANNERS)
    return state


def expected_now(points: np.ndarray, seen: tuple, now: tuple) -> np.ndarray:
    """``points`` seen from pose ``seen`` (x, y, yaw), in the vehicle frame of pose ``now``."""
    (xa, ya, a), (xb, yb, b) = seen, now
    world = np.stack([xa + np.cos(a) * points[:, 0] - np.sin(a) * points[:, 1],
                      ya + np.sin(a) * points[:, 0] + np.cos(a) * points[:, 1]], axis=1)
    d = world - [xb, yb]
    return np.stack([np.cos(b) * d[:, 0] + np.sin(b) * d[:, 1],
                     -np.sin(b) * d[:, 0] + np.cos(b) * d[:, 1]], axis=1)


POINTS = np.array([[3.0, 0.5], [10.0, 0.8], [18.0, 1.5]])


@pytest.mark.parametrize(
    ("speed", "yaw_rate"), [(5.0, 0.0), (4.0, 0.3), (3.0, -0.5), (-1.0, 0.2)],
    ids=["straight", "left", "right", "reversing"],
)
def test_centroids_move_with_the_vehicle(speed: float, yaw_rate: float) -> None:
    state = driven_state(speed, yaw_rate, 10)  # the frame at t0 + 0.9 s
    now_t = 0.9
    for age in (0.0, 0.05, 0.3, 0.45):
        seen_t = now_t - age
        centroids = RoadCentroids(POINTS, 1000.0 + seen_t, seq=1)
        lines, report = roads_in_vehicle_frame(state.poses, centroids, RoadConfig())
        assert report.status is RoadStatus.USED and report.points == 3
        assert report.age_s == pytest.approx(age)
        expected = expected_now(POINTS, arc_pose(speed, yaw_rate, seen_t),
                                arc_pose(speed, yaw_rate, now_t))
        assert len(lines) == 1
        np.testing.assert_allclose(lines[0], expected, atol=1e-9)
    if yaw_rate == 0.0:
        # 0.3 s at 5 m/s: 1.5 m nearer, same side
        lines, _ = roads_in_vehicle_frame(state.poses, RoadCentroids(POINTS, 1000.6, 1),
                                          RoadConfig())
        np.testing.assert_allclose(lines[0], POINTS - [1.5, 0.0], atol=1e-9)


def test_stale_future_and_missing_centroids_are_reported_not_used() -> None:
    state = driven_state(5.0, 0.1, 10)
    cfg = RoadConfig(max_age_s=0.5)
    lines, report = roads_in_vehicle_frame(state.poses, RoadCentroids(POINTS, 1000.9 - 0.51, 3),
                                           cfg)
    assert lines == () and report.status is RoadStatus.STALE
    assert report.age_s == pytest.approx(0.51) and report.seq == 3
    lines, report = roads_in_vehicle_frame(state.poses, RoadCentroids(POINTS, 1000.95, 4), cfg)
    assert lines == () and report.status is RoadStatus.FUTURE
    lines, report = roads_in_vehicle_frame(state.poses, None, cfg)
    assert lines == () and report.status is RoadStatus.NONE
    empty = RoadCentroids(np.empty((0, 2)), 1000.9, 5)
    lines, report = roads_in_vehicle_frame(state.poses, empty, cfg)
    assert lines == () and report.status is RoadStatus.USED and report.points == 0
    fresh = new_fusion_state(CFG, GRID)
    lines, report = roads_in_vehicle_frame(fresh.poses, RoadCentroids(POINTS, 1.0, 6), cfg)
    assert lines == () and report.status is RoadStatus.NO_POSE


def test_moved_centroids_are_road_cells_of_the_cost_map() -> None:
    state = driven_state(5.0, 0.0, 10)
    seen = parse_road_centroids(datagram(points_m=[[4.0, -1.0], [19.0, -1.0]], latency_s=0.0),
                                received_s=1000.9 - 0.2)
    assert isinstance(seen, RoadCentroids)
    lines, _ = roads_in_vehicle_frame(state.poses, seen, RoadConfig())
    cm = build_cost_map(CostMapParams.from_config(NavConfig()), GRID, roads=lines)
    xs, ys = GRID.cell_centres()
    rows = np.flatnonzero(cm.road.any(axis=1))
    # seen 0.2 s earlier from 1 m further back: the road now starts 1 m nearer, at x = 3 m
    assert xs[rows.min(), 0] == pytest.approx(3.1) and xs[rows.max(), 0] == pytest.approx(17.9)
    assert np.all(np.abs(ys[cm.road] + 1.0) <= 0.1 + 1e-9)
