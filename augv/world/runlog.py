"""What a simulated run did, frame by frame, and its summary.

:class:`RunLog` is filled by a simulation (the fast mode here, the real-time ``augv sim``
alike): the scenario's route, then one :class:`FrameEntry` per navigation frame with the truth
(front axle pose, distance driven, clearance and contacts since the last frame), the command and
what the frame made of its inputs (the estimate, the waypoint, the goal, sometimes the path).
:func:`summarise` turns it into the run's figures (the keys are in ``docs/simulation.md``).
"""

from __future__ import annotations

import itertools
import math
from collections import Counter
from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class FrameEntry:
    t_s: float
    # truth: the front axle centre in the world frame
    x_m: float
    y_m: float
    yaw_rad: float
    speed_mps: float
    odometer_m: float  # distance the front axle has driven since the start
    on_road: bool
    clearance_m: float  # least footprint clearance since the last frame
    contacts: tuple[str, ...]  # what the footprint met since the last frame
    # the command and the frame
    mode: str
    heading_deg: float
    speed_cmd_mps: float
    stop_reason: str
    step_s: float  # wall time of the frame step
    est_x_m: float = math.nan  # the position estimate, world frame
    est_y_m: float = math.nan
    est_sigma_m: float = math.nan
    waypoint_index: int | None = None
    arrived: bool = False
    goal_xy: tuple[float, float] | None = None  # world frame
    path_xy: np.ndarray | None = None  # (N, 2) world frame, on some frames only
    supervision: str = ""  # the VCU's, as last reported


@dataclass
class RunLog:
    scenario: str
    seed: int
    route_xy: np.ndarray  # (n, 2) the route's points in the world frame
    route_length_m: float
    waypoints_total: int
    frames: list[FrameEntry] = field(default_factory=list)
    # every valid fix: epoch time, position (world frame), distance from the truth
    fixes: list[tuple[float, float, float, float]] = field(default_factory=list)
    ended: str = ""  # "arrived", "time_limit"

    def add(self, entry: FrameEntry) -> None:
        self.frames.append(entry)

    def track(self) -> np.ndarray:
        """(N, 2) the true front axle positions, one per frame."""
        return np.array([(f.x_m, f.y_m) for f in self.frames]).reshape(-1, 2)


def waypoints_reached(log: RunLog) -> int:
    """Waypoints the navigation passed: all of them once it arrived, else those before the
    highest active one."""
    if any(f.arrived for f in log.frames):
        return log.waypoints_total
    idx = [f.waypoint_index for f in log.frames if f.waypoint_index is not None]
    return max(idx) if idx else 0


def closest_approach_m(log: RunLog) -> list[float]:
    """For each route point, the truth track's closest approach to it (front axle)."""
    track = log.track()
    if not len(track):
        return [math.inf] * len(log.route_xy)
    d = np.hypot(track[:, None, 0] - log.route_xy[None, :, 0],
                 track[:, None, 1] - log.route_xy[None, :, 1])
    return [float(v) for v in d.min(axis=0)]


def summarise(log: RunLog) -> dict[str, object]:
    """The run's figures (see ``docs/simulation.md`` for each key)."""
    frames = log.frames
    contacts = 0
    touching = False
    for f in frames:
        if f.contacts and not touching:
            contacts += 1
        touching = bool(f.contacts)
    distance = frames[-1].odometer_m if frames else 0.0
    time_s = frames[-1].t_s if frames else 0.0
    on_road = 0.0
    for a, b in itertools.pairwise(frames):
        if b.on_road:
            on_road += b.odometer_m - a.odometer_m
    stops = Counter(f.stop_reason for f in frames if f.mode == "STOP")
    steps = np.array([f.step_s for f in frames]) * 1e3
    clear = [f.clearance_m for f in frames]
    final = frames[-1].stop_reason if frames else "NONE"
    return {
        "scenario": log.scenario,
        "seed": log.seed,
        "waypoints_reached": waypoints_reached(log),
        "waypoints_total": log.waypoints_total,
        "arrived": any(f.arrived for f in frames),
        "collisions": contacts,
        "min_clearance_m": round(min(clear), 3) if clear and math.isfinite(min(clear)) else None,
        "distance_m": round(distance, 2),
        "route_length_m": round(log.route_length_m, 2),
        "time_s": round(time_s, 2),
        "mean_speed_mps": round(distance / time_s, 3) if time_s > 0 else 0.0,
        "share_on_road": round(on_road / distance, 3) if distance > 0 else 0.0,
        "stops": dict(sorted(stops.items())),
        "final_stop_reason": final,
        "frame_ms": {
            "median": round(float(np.median(steps)), 3) if len(steps) else None,
            "p99": round(float(np.percentile(steps, 99)), 3) if len(steps) else None,
        },
        "worst_approach_m": round(max(closest_approach_m(log)), 2) if frames else None,
        "ended": log.ended,
    }
