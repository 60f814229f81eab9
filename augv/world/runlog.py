"""What a simulated run did, frame by frame, how the truth judged it, and its summary.

:class:`RunLog` is filled by a simulation (the fast mode here, the real-time ``augv sim``
alike): the scenario's route, then one :class:`FrameEntry` per navigation frame with the truth
(front axle pose, distance driven, the footprint's clearance since the last frame, the
waypoints the truth has reached), the command and what the frame made of its inputs (the
estimate, the navigation's waypoint, the goal, sometimes the path), and at the end the
:class:`Verdict` of :class:`augv.world.judge.Judge`. :func:`summarise` turns it into the run's
figures (the keys are in ``docs/simulation.md``).
"""

from __future__ import annotations

import itertools
import math
from collections import Counter
from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class Contact:
    """The footprint's first contact with an obstacle or a trench too wide to cross."""

    t_s: float
    x_m: float  # where, world frame: the centre of the footprint's overlap with what it met
    y_m: float
    what: tuple[str, ...]  # the names of what it met
    part: str  # of the body: front, rear, left side, right side, or a corner (front-right, ...)
    vehicle: tuple[float, float, float]  # the front axle's x, y (m) and yaw (rad) then

    def as_dict(self) -> dict[str, object]:
        x, y, yaw = self.vehicle
        return {"t_s": round(self.t_s, 3), "x_m": round(self.x_m, 3), "y_m": round(self.y_m, 3),
                "what": list(self.what), "part": self.part,
                "vehicle": {"x_m": round(x, 3), "y_m": round(y, 3),
                            "yaw_deg": round(math.degrees(yaw), 2)}}


@dataclass(frozen=True)
class Verdict:
    """The run judged by the truth, every tick of the world (:mod:`augv.world.judge`)."""

    reached: int = 0  # waypoints the true front axle passed by the navigation's rule
    arrived: bool = False  # and the last one
    approach_m: tuple[float, ...] = ()  # per waypoint, the true track's least distance to it
    min_clearance_m: float = math.inf  # the footprint's least clearance over the run
    distance_m: float = 0.0  # driven by the front axle to the end
    end_s: float = 0.0  # when the run ended
    contact: Contact | None = None  # the collision that ended it
    stuck_reason: str | None = None  # the stop reason it was stuck with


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
    reached: int = 0  # waypoints the truth has reached by now (Verdict.reached)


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
    ended: str = ""  # "arrived", "collision", "stuck", "time_limit" (real time: a few more)
    verdict: Verdict = field(default_factory=Verdict)

    def add(self, entry: FrameEntry) -> None:
        self.frames.append(entry)

    def track(self) -> np.ndarray:
        """(N, 2) the true front axle positions, one per frame."""
        return np.array([(f.x_m, f.y_m) for f in self.frames]).reshape(-1, 2)


def nav_waypoints(log: RunLog) -> int:
    """Waypoints the navigation believes it passed: all of them once it arrived, else those
    before the highest active one."""
    if any(f.arrived for f in log.frames):
        return log.waypoints_total
    idx = [f.waypoint_index for f in log.frames if f.waypoint_index is not None]
    return max(idx) if idx else 0


def _round(v: float, digits: int) -> float | None:
    return round(v, digits) if math.isfinite(v) else None


def summarise(log: RunLog) -> dict[str, object]:
    """The run's figures (see ``docs/simulation.md`` for each key)."""
    frames = log.frames
    v = log.verdict
    distance = v.distance_m
    time_s = v.end_s
    on_road = 0.0
    for a, b in itertools.pairwise(frames):
        if b.on_road:
            on_road += b.odometer_m - a.odometer_m
    stops = Counter(f.stop_reason for f in frames if f.mode == "STOP")
    steps = np.array([f.step_s for f in frames]) * 1e3
    final = frames[-1].stop_reason if frames else "NONE"
    approach = [_round(a, 2) for a in v.approach_m]
    return {
        "scenario": log.scenario,
        "seed": log.seed,
        "ended": log.ended,
        "stuck_reason": v.stuck_reason,
        "waypoints_reached": v.reached,
        "waypoints_total": log.waypoints_total,
        "arrived": v.arrived,
        "nav_waypoints": nav_waypoints(log),
        "nav_arrived": any(f.arrived for f in frames),
        "worst_approach_m": max((a for a in approach if a is not None), default=None),
        "approach_m": approach,
        "collisions": int(v.contact is not None),
        "collision": v.contact.as_dict() if v.contact is not None else None,
        "min_clearance_m": _round(v.min_clearance_m, 3),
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
    }
