"""Dead reckoning against the closed-form circle, and the pose history."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from augv.core.odometry import Pose2D, PoseHistory, PoseSample, advance
from tests.fusion_world import arc_pose

speed = st.floats(-30.0, 30.0)
yaw_rate = st.floats(-3.0, 3.0)
# the closed form divides by the yaw rate: straight lines, or turns it can compute precisely
turn = st.just(0.0) | st.floats(1e-3, 3.0) | st.floats(-3.0, -1e-3)


@settings(max_examples=300, deadline=None)
@given(v=speed, w=turn, t=st.floats(0.0, 20.0))
def test_advance_follows_the_circle(v: float, w: float, t: float) -> None:
    x, y, yaw = arc_pose(v, w, t)
    got = advance(Pose2D(), v, w, t)
    assert got.x_m == pytest.approx(x, abs=1e-7)
    assert got.y_m == pytest.approx(y, abs=1e-7)
    assert math.isclose(math.remainder(got.yaw_rad - yaw, math.tau), 0.0, abs_tol=1e-12)


@settings(max_examples=200, deadline=None)
@given(v=speed, w=yaw_rate, dt=st.floats(-2.0, 2.0), n=st.integers(1, 50))
def test_small_steps_compose_to_one_big_step(v: float, w: float, dt: float, n: int) -> None:
    start = Pose2D(3.0, -2.0, 0.7)
    stepped = start
    for _ in range(n):
        stepped = advance(stepped, v, w, dt / n)
    whole = advance(start, v, w, dt)
    assert stepped.x_m == pytest.approx(whole.x_m, abs=1e-9)
    assert stepped.y_m == pytest.approx(whole.y_m, abs=1e-9)
    back = advance(whole, v, w, -dt)
    assert (back.x_m, back.y_m) == pytest.approx((start.x_m, start.y_m), abs=1e-9)


@settings(max_examples=100, deadline=None)
@given(x=st.floats(-100, 100), y=st.floats(-100, 100), yaw=st.floats(-4, 4))
def test_frames_round_trip(x: float, y: float, yaw: float) -> None:
    pose = Pose2D(x, y, yaw)
    pts = np.array([[1.0, 2.0], [-3.0, 0.5], [0.0, 0.0]])
    np.testing.assert_allclose(pose.to_vehicle(pose.to_odometry(pts)), pts, atol=1e-9)
    ahead = pose.to_odometry(np.array([[1.0, 0.0]]))[0]
    assert ahead == pytest.approx([x + math.cos(yaw), y + math.sin(yaw)])


def test_history_places_times_between_samples_on_their_interval() -> None:
    # 1 s straight at 2 m/s, then 1 s turning at 0.5 rad/s: samples at 0, 1, 2
    p1 = advance(Pose2D(), 2.0, 0.0, 1.0)
    p2 = advance(p1, 2.0, 0.5, 1.0)
    h = PoseHistory()
    for s in (PoseSample(0.0, Pose2D(), 2.0, 0.0), PoseSample(1.0, p1, 2.0, 0.0),
              PoseSample(2.0, p2, 2.0, 0.5)):
        h = h.appended(s, keep_s=10.0)
    assert h.pose_at(0.5).x_m == pytest.approx(1.0)
    mid = h.pose_at(1.5)
    x, y, yaw = arc_pose(2.0, 0.5, 0.5)
    assert (mid.x_m, mid.y_m, mid.yaw_rad) == pytest.approx((2.0 + x, y, yaw))
    assert h.pose_at(2.0) == p2
    assert h.pose_at(2.0001) is None and h.pose_at(math.nan) is None
    assert h.pose_at(-1.0).x_m == pytest.approx(-2.0), "before the oldest: its motion backwards"


def test_history_keeps_what_answers_the_last_keep_seconds() -> None:
    h = PoseHistory()
    for k in range(30):
        h = h.appended(PoseSample(k * 0.1, Pose2D(k * 0.1, 0, 0), 1.0, 0.0), keep_s=1.0)
    times = [s.time_s for s in h.samples]
    assert times[0] <= times[-1] - 1.0 < times[1]
    assert len(h.samples) == 11
