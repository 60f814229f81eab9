"""A simulated run judged by the truth, the same way in both simulations.

:class:`Judge` watches the world's true vehicle, never the navigation's estimate of it. The fast
mode (:mod:`augv.world.fast`) and the real-time ``augv sim`` call it alike:

- :meth:`Judge.tick` after every plant state the world takes: the distance driven, the
  footprint's clearance, the waypoints the true front axle has passed and its least distance to
  each one; the first contact of the footprint with an obstacle or a trench too wide to cross
  ends the run there (``collision``), with the place, what was met and the part of the body;
- :meth:`Judge.frame` after every navigation frame, with the command and the true speed: the
  run ends ``arrived`` when the navigation has arrived, the vehicle is at rest and the truth has
  reached every waypoint, ``stuck`` when it stood with one stop reason for ``[judge]
  stuck_after_s`` (and at once when the navigation says it has arrived, at rest, but the truth
  has not reached the end: that stop is final).

**Waypoints by the truth.** The navigation's own rule (:class:`augv.core.waypoints.WaypointTracker`,
its ``[waypoints]`` configuration) is run on the true front axle position in the world frame:
the route is put in the world frame (the tangent plane at the scenario's origin) instead of the
navigation's, and the tracker advances on every true position, in route order, as it would on
the estimate. A waypoint's approach is the true track's least distance to it from the time the
tracker made it the active one (a loop's end is its start: it counts on the last leg, not at
the start); one never made active has none.

**Where a contact lies on the body.** The contact's place is the centre of the overlap of the
footprint with what it met (at the first tick of contact a sliver along the outline, or a line or
point where they only touch), taken into the vehicle frame. Within :data:`CORNER_M` of an end
(front or rear) and of a side it is that corner (``front-right``, ...); within it of one edge
only, or else nearest to one, that edge: ``front``, ``rear``, ``left side``, ``right side``.

**Checking every tick without paying for it.** The fast mode steps the plant only on the ticks
where the VCU does more than integrate. :attr:`Judge.check_by_s` is the earliest time the body
could reach anything from its last clearance: no point of it moves faster than the rear axle's
speed (bounded by the acceleration limit over :data:`HORIZON_S`) times ``1 + r tan(max steer) /
wheelbase``, r the farthest body point from the rear axle. The fast mode steps the plant every
tick from that time on, so the first tick of contact is found exactly.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import shapely

from augv.core.frame import FrameConfig
from augv.core.log import get_logger
from augv.core.route import LocalRoute, to_local
from augv.core.waypoints import WaypointConfig, WaypointTracker
from augv.world.plant import VehicleLimits
from augv.world.runlog import Contact, FrameEntry, Verdict
from augv.world.scenario import JudgeSpec, Scenario
from augv.world.world import Pose, World

log = get_logger(__name__)

CORNER_M = 0.5  # a contact this near an end and a side of the body is at that corner
HORIZON_S = 1.0  # the longest look ahead of check_by_s


def body_part(x_m: float, y_m: float, length_m: float, half_width_m: float,
              corner_m: float = CORNER_M) -> str:
    """The part of a body ``length_m`` long behind the front axle and ``2 half_width_m`` wide
    at the point ``(x_m, y_m)`` of the vehicle frame (x forward from the front axle, y left):
    see the module docstring."""
    to_end = {"front": -x_m, "rear": x_m + length_m}
    to_side = {"left": half_width_m - y_m, "right": y_m + half_width_m}
    end = min(to_end, key=to_end.__getitem__)
    side = min(to_side, key=to_side.__getitem__)
    near_end, near_side = to_end[end] <= corner_m, to_side[side] <= corner_m
    if near_end and near_side:
        return f"{end}-{side}"
    if near_end or (not near_side and to_end[end] <= to_side[side]):
        return end
    return f"{side} side"


def world_route(scenario: Scenario, cfg: FrameConfig) -> LocalRoute:
    """The route as the navigation reads it (``[route]``: its points merged alike), in the
    world frame instead of the navigation's."""
    origin = scenario.spec.origin
    return to_local(scenario.route, dataclasses.replace(
        cfg.route, origin_lat_deg=origin.lat_deg, origin_lon_deg=origin.lon_deg))


class Judge:
    """One run's judgement (module docstring). ``ended`` is ``""`` until the run ends."""

    def __init__(
        self,
        world: World,
        route: LocalRoute,
        waypoints: WaypointConfig,
        limits: VehicleLimits,
        spec: JudgeSpec,
    ) -> None:
        self.world = world
        self.spec = spec
        self.tracker = WaypointTracker(route, waypoints, logger=log.bind(judged="truth"))
        self._wp_x = np.array(route.east_m, dtype=np.float64)
        self._wp_y = np.array(route.north_m, dtype=np.float64)
        self._wp = list(zip(self._wp_x.tolist(), self._wp_y.tolist(), strict=True))
        self.approach = np.full(route.count, math.inf)
        # the waypoints passed are looked at again only once the track could have come nearer
        # one of them than it has: after the distance driven since the last look (at
        # odometer _looked_m) exceeds the least, over them, of its distance then less its
        # approach (the slack)
        self._looked_m = 0.0
        self._slack_m = 0.0
        self._active_m = math.inf  # the active waypoint's approach, as a float
        v = world.vehicle
        wheelbase = world.wheelbase_m
        reach = math.hypot(max(wheelbase, abs(v.length_m - wheelbase)), v.width_m / 2)
        self._spread = 1.0 + math.tan(math.radians(limits.max_steer_deg)) * reach / wheelbase
        self._accel = limits.max_accel_mps2
        self._vmax = limits.max_speed_mps
        self.odometer_m = 0.0
        self.min_clearance_m = math.inf
        self.frame_clearance_m = math.inf  # since the last frame
        self.check_by_s = -math.inf
        self.contact: Contact | None = None
        self.ended = ""
        self.stuck_reason: str | None = None
        self._end_s = 0.0
        self._end_odometer = 0.0
        self._stop_since: float | None = None
        self._stop_reason = ""
        self._nav_arrived = False
        p = world.pose_at()
        self._x, self._y = p.x_m, p.y_m
        self.tracker.advance(p.x_m, p.y_m)
        self._activated(-1)
        self._active_m = float(self.approach[self.tracker.index])
        self.tick(world.time_s)

    @classmethod
    def for_run(cls, world: World, scenario: Scenario, cfg: FrameConfig,
                limits: VehicleLimits) -> Judge:
        """The judge of a run of ``scenario`` with the navigation configuration ``cfg`` and the
        simulated plant's ``limits``."""
        return cls(world, world_route(scenario, cfg), cfg.waypoints, limits, scenario.spec.judge)

    @property
    def reached(self) -> int:
        """Waypoints the truth has passed: all of them once it arrived."""
        return self.tracker.count if self.tracker.arrived else self.tracker.index

    def tick(self, t: float) -> bool:
        """The world took the plant's state for ``t``: judge it. True when it ended the run (a
        contact)."""
        if self.ended:
            return False
        p = self.world.pose_at(t)
        x, y = p.x_m, p.y_m
        if x != self._x or y != self._y:
            self._moved(x, y)
        clear = self.world.clearance_m(t)
        self.frame_clearance_m = min(self.frame_clearance_m, clear)
        self.min_clearance_m = min(self.min_clearance_m, clear)
        if clear <= 0.0:
            self.contact = self._contact(t, p)
            self._end("collision", t)
            self._end_odometer = self.odometer_m
            log.warning("judge_collision", t_s=t, what=list(self.contact.what),
                        part=self.contact.part, x_m=round(self.contact.x_m, 3),
                        y_m=round(self.contact.y_m, 3))
            return True
        speed = min(p.speed_mps + self._accel * HORIZON_S, self._vmax) * self._spread
        self.check_by_s = t + min(HORIZON_S, clear / speed)
        return False

    def _moved(self, x: float, y: float) -> None:
        """The true front axle moved from the last position to ``(x, y)``: the distance, the
        approaches (the least distance of the segment from each waypoint made active by
        now), the tracker."""
        ax, ay = self._x, self._y
        dx, dy = x - ax, y - ay
        inv = 1.0 / (dx * dx + dy * dy)
        self.odometer_m += math.hypot(dx, dy)
        k = self.tracker.index
        wx, wy = self._wp[k][0] - ax, self._wp[k][1] - ay  # the active one: every step
        f = (wx * dx + wy * dy) * inv
        f = 0.0 if f < 0.0 else 1.0 if f > 1.0 else f
        d = math.hypot(wx - f * dx, wy - f * dy)
        if d < self._active_m:
            self._active_m = self.approach[k] = d
        if k and self.odometer_m - self._looked_m >= self._slack_m:
            wxs, wys = self._wp_x[:k] - ax, self._wp_y[:k] - ay
            fs = np.minimum(1.0, np.maximum(0.0, (wxs * dx + wys * dy) * inv))
            near = self.approach[:k]
            np.minimum(near, np.hypot(wxs - fs * dx, wys - fs * dy), out=near)
            self._looked_m = self.odometer_m
            self._slack_m = float(np.min(np.hypot(wxs - dx, wys - dy) - near))
        self._x, self._y = x, y
        self.tracker.advance(x, y)
        if self.tracker.index != k:
            self._activated(k)
            self._slack_m = 0.0  # one more passed: look at them all at the next step
        self._active_m = float(self.approach[self.tracker.index])

    def _activated(self, before: int) -> None:
        """Waypoints after ``before`` up to the active one were just made active: their
        approach is counted from the present position on."""
        k = slice(before + 1, self.tracker.index + 1)
        near = self.approach[k]
        np.minimum(near, np.hypot(self._wp_x[k] - self._x, self._wp_y[k] - self._y), out=near)

    def _contact(self, t: float, p: Pose) -> Contact:
        overlaps = self.world.overlaps(t)
        where = shapely.union_all([g for _, g in overlaps]).centroid
        cx, cy = float(where.x), float(where.y)
        c, s = math.cos(p.yaw_rad), math.sin(p.yaw_rad)
        bx = c * (cx - p.x_m) + s * (cy - p.y_m)
        by = -s * (cx - p.x_m) + c * (cy - p.y_m)
        v = self.world.vehicle
        return Contact(t, cx, cy, tuple(name for name, _ in overlaps),
                       body_part(bx, by, v.length_m, v.width_m / 2), (p.x_m, p.y_m, p.yaw_rad))

    def frame(self, entry: FrameEntry) -> str:
        """A navigation frame's entry (its time, the command, the true speed then, whether
        the navigation says it has arrived): the ending, or ``""`` while the run goes on."""
        if self.ended:
            return self.ended
        t = entry.t_s
        self._end_s, self._end_odometer = t, self.odometer_m
        self._nav_arrived = self._nav_arrived or entry.arrived
        at_rest = entry.speed_mps == 0.0
        if self._nav_arrived and at_rest:  # the navigation's ARRIVED is final: judged now
            if self.tracker.arrived:
                return self._end("arrived", t)
            return self._end("stuck", t, "ARRIVED")
        if not (at_rest and entry.mode == "STOP") or self.world.events_at(t).halting:
            self._stop_since = None  # moving, or stopped by design: the count starts again
            return ""
        if self._stop_since is None or entry.stop_reason != self._stop_reason:
            self._stop_since, self._stop_reason = t, entry.stop_reason
        elif t - self._stop_since >= self.spec.stuck_after_s - 1e-9:
            return self._end("stuck", t, entry.stop_reason)
        return ""

    def take_clearance(self) -> float:
        """The footprint's least clearance since the last call (a frame's entry)."""
        clear, self.frame_clearance_m = self.frame_clearance_m, math.inf
        return clear

    def _end(self, ending: str, t: float, stuck_reason: str | None = None) -> str:
        self.ended, self._end_s, self.stuck_reason = ending, t, stuck_reason
        if ending == "stuck":
            log.warning("judge_stuck", t_s=t, reason=stuck_reason)
        return ending

    def verdict(self) -> Verdict:
        """The judgement so far: at the end of the run, the run's."""
        return Verdict(
            reached=self.reached, arrived=self.tracker.arrived,
            approach_m=tuple(float(a) for a in self.approach),
            min_clearance_m=self.min_clearance_m, distance_m=self._end_odometer,
            end_s=self._end_s, contact=self.contact, stuck_reason=self.stuck_reason,
        )
