"""Kinematic bicycle model: limits hold, geometry is right."""

from __future__ import annotations

import math

from hypothesis import given, settings
from hypothesis import strategies as st

from augv.world.plant import VehicleLimits, VehicleState, steer_for_heading, step

LIMITS = VehicleLimits(
    wheelbase_m=3.5,
    max_speed_mps=15.0,
    max_accel_mps2=1.0,
    max_steer_deg=30.0,
    max_steer_rate_dps=30.0,
)


def run(
    state: VehicleState,
    seconds: float,
    v: float,
    steer: float,
    decel: float = 2.0,
    dt: float = 0.01,
) -> VehicleState:
    for _ in range(round(seconds / dt)):
        state = step(state, LIMITS, dt, v, steer, decel)
    return state


def test_accelerates_at_the_limit_and_never_overshoots() -> None:
    s = run(VehicleState(), 2.0, 5.0, 0.0)
    assert math.isclose(s.speed_mps, 2.0, abs_tol=1e-9)
    assert math.isclose(s.x_m, 2.0, rel_tol=1e-6)  # 1/2 a t^2
    s = run(s, 10.0, 5.0, 0.0)
    assert s.speed_mps == 5.0


def test_brakes_at_the_given_deceleration_to_standstill_without_reversing() -> None:
    s = VehicleState(speed_mps=6.0)
    s = run(s, 1.0, 0.0, 0.0, decel=2.0)
    assert math.isclose(s.speed_mps, 4.0, abs_tol=1e-9)
    s = run(s, 5.0, 0.0, 0.0, decel=2.0)
    assert s.speed_mps == 0.0
    assert math.isclose(s.x_m, 6.0**2 / (2 * 2.0), rel_tol=1e-6)  # v^2 / 2a
    x = s.x_m
    s = run(s, 1.0, -3.0, 0.0)
    assert s.speed_mps == 0.0 and s.x_m == x


def test_steering_rate_and_angle_limits() -> None:
    s = run(VehicleState(), 0.5, 0.0, math.radians(45))
    assert math.isclose(math.degrees(s.steer_rad), 15.0, abs_tol=1e-6)
    s = run(s, 2.0, 0.0, math.radians(45))
    assert math.isclose(math.degrees(s.steer_rad), 30.0, abs_tol=1e-9)


def test_constant_steer_drives_a_circle_of_the_bicycle_radius() -> None:
    d = math.radians(20)
    s = VehicleState(speed_mps=5.0, steer_rad=d)
    radius = LIMITS.wheelbase_m / math.tan(d)
    period = 2 * math.pi * radius / 5.0
    end = run(s, period, 5.0, d, dt=0.001)
    assert math.hypot(end.x_m, end.y_m) < 0.05, "back at the start after one lap"
    half = run(s, period / 2, 5.0, d, dt=0.001)
    assert math.isclose(half.y_m, 2 * radius, abs_tol=0.05), "a left turn goes to +y"
    assert math.isclose(half.yaw_rate_rps, 5.0 / radius, rel_tol=1e-9)


@settings(max_examples=250, deadline=None)
@given(
    v0=st.floats(0, 15),
    d0=st.floats(-0.5, 0.5),
    v=st.floats(-5, 30),
    d=st.floats(-2, 2),
    decel=st.floats(0.1, 10),
    dt=st.floats(0.001, 0.1),
)
def test_limits_hold_for_any_step(
    v0: float, d0: float, v: float, d: float, decel: float, dt: float
) -> None:
    s0 = VehicleState(speed_mps=v0, steer_rad=d0)
    s1 = step(s0, LIMITS, dt, v, d, decel)
    assert 0.0 <= s1.speed_mps <= max(v0, LIMITS.max_speed_mps)
    assert s1.speed_mps - v0 <= LIMITS.max_accel_mps2 * dt + 1e-9
    assert v0 - s1.speed_mps <= decel * dt + 1e-9
    assert abs(s1.steer_rad) <= math.radians(LIMITS.max_steer_deg) + 1e-12
    assert abs(s1.steer_rad - d0) <= math.radians(LIMITS.max_steer_rate_dps) * dt + 1e-9
    dist = math.hypot(s1.x_m, s1.y_m)
    assert dist <= max(v0, s1.speed_mps) * dt + 1e-9


def test_heading_command_steers_towards_its_side() -> None:
    left = steer_for_heading(math.radians(20), 3.5, 6.0)
    right = steer_for_heading(math.radians(-20), 3.5, 6.0)
    assert left > 0 and math.isclose(right, -left)
    assert steer_for_heading(0.0, 3.5, 6.0) == 0.0
    behind = steer_for_heading(math.radians(170), 3.5, 6.0)
    assert behind == steer_for_heading(math.radians(90), 3.5, 6.0) > left
