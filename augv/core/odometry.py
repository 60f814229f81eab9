"""Dead reckoning in the odometry frame from the vehicle's measured speed and yaw rate.

The odometry frame is a local, flat, right-handed frame (x, y in metres, yaw in radians
counter-clockwise from its x axis) fixed to the ground where the fusion memory started: the
vehicle's pose in it is integrated from the speed and yaw rate the vehicle control unit measures,
so it drifts slowly over long distances but is smooth and accurate over the few tens of metres
the local map covers (unlike the GPS, whose fixes jump by metres). Nothing here knows about GPS.

Motion model (exact rule): between two samples the vehicle moves at constant speed ``v`` and
constant yaw rate ``w`` (the values measured at the later sample). Over ``dt`` the heading turns
by ``w * dt`` and the reference point moves along the circular arc, i.e. by the chord of length
``v * dt * sinc(w * dt / 2)`` in the direction ``yaw + w * dt / 2`` (``sinc(u) = sin(u) / u``; a
straight line when ``w = 0``). The rule is exact for constant ``v`` and ``w`` and is its own
inverse: advancing by ``-dt`` returns to the start.
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass

import numpy as np
from numba import njit


def _sinc(u: float) -> float:
    # the series avoids 0/0 and keeps full precision where sin(u)/u would cancel
    if abs(u) < 1e-4:
        return 1.0 - u * u / 6.0
    return math.sin(u) / u


@dataclass(frozen=True, slots=True)
class Pose2D:
    """The vehicle's reference point (front axle centre) and heading in the odometry frame."""

    x_m: float = 0.0
    y_m: float = 0.0
    yaw_rad: float = 0.0

    def to_odometry(self, xy: np.ndarray) -> np.ndarray:
        """(N, 2) points in this pose's vehicle frame -> the same points in the odometry frame."""
        pts = np.ascontiguousarray(xy, dtype=np.float64).reshape(-1, 2)
        out = np.empty_like(pts)
        _to_odometry(pts, self.x_m, self.y_m, math.cos(self.yaw_rad), math.sin(self.yaw_rad),
                     out)
        return out

    def to_vehicle(self, xy: np.ndarray) -> np.ndarray:
        """(N, 2) points in the odometry frame -> the same points in this pose's vehicle frame."""
        pts = np.ascontiguousarray(xy, dtype=np.float64).reshape(-1, 2)
        out = np.empty_like(pts)
        _to_vehicle(pts, self.x_m, self.y_m, math.cos(self.yaw_rad), math.sin(self.yaw_rad),
                    out)
        return out


# The frame transforms a handful of points a few times a frame: one kernel call each instead of
# ten small array operations (the same arithmetic, in the same order).
@njit(cache=True, boundscheck=False, nogil=True)
def _to_odometry(pts: np.ndarray, x: float, y: float, c: float, s: float,
                 out: np.ndarray) -> None:
    for i in range(pts.shape[0]):
        out[i, 0] = x + c * pts[i, 0] - s * pts[i, 1]
        out[i, 1] = y + s * pts[i, 0] + c * pts[i, 1]


@njit(cache=True, boundscheck=False, nogil=True)
def _to_vehicle(pts: np.ndarray, x: float, y: float, c: float, s: float,
                out: np.ndarray) -> None:
    for i in range(pts.shape[0]):
        dx, dy = pts[i, 0] - x, pts[i, 1] - y
        out[i, 0] = c * dx + s * dy
        out[i, 1] = -s * dx + c * dy


def wrap_angle(a: float) -> float:
    """``a`` in [-pi, pi]."""
    return math.remainder(a, math.tau)


def advance(pose: Pose2D, speed_mps: float, yaw_rate_rps: float, dt_s: float) -> Pose2D:
    """The pose ``dt_s`` later (earlier when negative) at constant speed and yaw rate."""
    turn = yaw_rate_rps * dt_s
    chord = speed_mps * dt_s * _sinc(turn / 2.0)
    heading = pose.yaw_rad + turn / 2.0
    return Pose2D(
        pose.x_m + chord * math.cos(heading),
        pose.y_m + chord * math.sin(heading),
        wrap_angle(pose.yaw_rad + turn),
    )


@dataclass(frozen=True, slots=True)
class PoseSample:
    """The pose at ``time_s`` and the speed and yaw rate the vehicle moved at to reach it (over
    the interval since the previous sample; for the first sample, the rates measured then)."""

    time_s: float
    pose: Pose2D
    speed_mps: float
    yaw_rate_rps: float


@dataclass(frozen=True)
class PoseHistory:
    """The recent poses, oldest first, one per fusion update, for placing observations taken
    between updates (laser scans, road centroids) where the vehicle was when they were taken."""

    samples: tuple[PoseSample, ...] = ()

    @property
    def latest(self) -> PoseSample | None:
        return self.samples[-1] if self.samples else None

    def appended(self, sample: PoseSample, keep_s: float) -> PoseHistory:
        """This history plus ``sample`` (newer than every sample held), keeping the samples
        needed to answer :meth:`pose_at` for any time within ``keep_s`` before it."""
        kept = [*self.samples, sample]
        horizon = sample.time_s - keep_s
        # the oldest sample kept is the first at or before the horizon (its interval ends there)
        first = 0
        for i, s in enumerate(kept):
            if s.time_s <= horizon:
                first = i
        return PoseHistory(tuple(kept[first:]))

    def pose_at(self, time_s: float) -> Pose2D | None:
        """The pose at ``time_s``; None when it is after the newest sample or not finite.

        Rule: take the first sample at or after ``time_s`` and move back from it along its own
        motion (its speed and yaw rate) by the time in between. That is exact under the motion
        model; before the oldest sample the oldest one's rates are extended backwards."""
        if not self.samples or not math.isfinite(time_s) or time_s > self.samples[-1].time_s:
            return None
        times = [s.time_s for s in self.samples]
        i = bisect.bisect_left(times, time_s)
        s = self.samples[i]
        if s.time_s == time_s:
            return s.pose
        return advance(s.pose, s.speed_mps, s.yaw_rate_rps, time_s - s.time_s)
