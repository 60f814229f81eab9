"""Kinematic bicycle model of the vehicle, pure: state, limits, targets and a time step in; the
next state out.

Reference point: the rear axle centre, world frame x east / y north, yaw counter-clockwise from
x. Speed follows its target within acceleration and deceleration limits (never overshooting it,
never reversing: the navigation commands forward speeds only); the road-wheel angle follows its
target within a rate limit and a hard angle limit.
"""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class VehicleLimits:
    wheelbase_m: float = 3.5
    max_speed_mps: float = 15.0
    max_accel_mps2: float = 1.0
    max_steer_deg: float = 30.0
    max_steer_rate_dps: float = 30.0

    def __post_init__(self) -> None:
        for name in (
            "wheelbase_m",
            "max_speed_mps",
            "max_accel_mps2",
            "max_steer_deg",
            "max_steer_rate_dps",
        ):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be a positive finite number, got {v!r}")


@dataclass(frozen=True)
class VehicleState:
    x_m: float = 0.0
    y_m: float = 0.0
    yaw_rad: float = 0.0
    speed_mps: float = 0.0
    steer_rad: float = 0.0
    yaw_rate_rps: float = 0.0


def _clamp(v: float, lo: float, hi: float) -> float:
    return lo if v < lo else hi if v > hi else v


def step(
    state: VehicleState,
    limits: VehicleLimits,
    dt_s: float,
    speed_target_mps: float,
    steer_target_rad: float,
    decel_mps2: float,
) -> VehicleState:
    """Advance ``state`` by ``dt_s``; ``decel_mps2`` is the deceleration allowed in this step
    (service brake, safe stop or emergency stop: the caller decides)."""
    if dt_s <= 0.0:
        return state
    target_v = _clamp(speed_target_mps, 0.0, limits.max_speed_mps)
    dv = _clamp(target_v - state.speed_mps, -decel_mps2 * dt_s, limits.max_accel_mps2 * dt_s)
    v1 = max(0.0, state.speed_mps + dv)
    max_steer = math.radians(limits.max_steer_deg)
    max_dsteer = math.radians(limits.max_steer_rate_dps) * dt_s
    target_d = _clamp(steer_target_rad, -max_steer, max_steer)
    d1 = _clamp(
        state.steer_rad + _clamp(target_d - state.steer_rad, -max_dsteer, max_dsteer),
        -max_steer,
        max_steer,
    )
    # Mean speed and end-of-step steering over the step: exact for a constant-curvature arc.
    v_mean = 0.5 * (state.speed_mps + v1)
    yaw_rate = v_mean * math.tan(d1) / limits.wheelbase_m
    dyaw = yaw_rate * dt_s
    dist = v_mean * dt_s
    if abs(dyaw) < 1e-9:
        dx = dist * math.cos(state.yaw_rad)
        dy = dist * math.sin(state.yaw_rad)
    else:
        r = dist / dyaw
        dx = r * (math.sin(state.yaw_rad + dyaw) - math.sin(state.yaw_rad))
        dy = -r * (math.cos(state.yaw_rad + dyaw) - math.cos(state.yaw_rad))
    yaw = math.remainder(state.yaw_rad + dyaw, 2.0 * math.pi)
    # every field new: built directly (dataclasses.replace costs more than the step's sums)
    return VehicleState(
        x_m=state.x_m + dx,
        y_m=state.y_m + dy,
        yaw_rad=yaw,
        speed_mps=v1,
        steer_rad=d1,
        yaw_rate_rps=v1 * math.tan(d1) / limits.wheelbase_m,
    )


def steer_for_heading(heading_rad: float, wheelbase_m: float, lookahead_m: float) -> float:
    """Road-wheel angle that turns onto a desired heading relative to the vehicle's axis:
    pure pursuit towards a point ``lookahead_m`` ahead in that direction. Headings beyond ±90°
    (a goal behind) ask for the tightest turn on that side."""
    h = _clamp(heading_rad, -math.pi / 2, math.pi / 2)
    return math.atan2(2.0 * wheelbase_m * math.sin(h), lookahead_m)
