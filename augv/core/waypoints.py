"""Waypoint advance along a route, robust to a position estimate that is 10 m off.

The route (a :class:`~augv.core.route.LocalRoute`) is a polyline of waypoints P0 .. P(n-1). One
waypoint is *active* at a time; it advances only when the active one is **passed**, each by its
own test, so a waypoint the estimate has not passed is never skipped. The rules, with p the
estimated position and A the leg that ends at the active waypoint Pk (from P(k-1), or for P0
from where the vehicle was first seen), B the leg that starts there:

1. **Start.** On the first update, if p is within ``start_radius_m`` of the first leg (P0 to
   P1) the vehicle starts on the route: P0 counts as passed and P1 is active (and is passed at
   once by the rules below if p is already beyond it). Otherwise P0 is active, reached along
   the leg from p to P0.
2. **Radius.** Pk is passed within ``acceptance_radius_m`` of it. With a 10 m error this alone
   would miss waypoints (and a vehicle that turns back for one it missed circles), so also:
3. **Passed along the leg.** Pk is passed when the projection of p on A's line is beyond Pk
   (p crossed the perpendicular to A at Pk). A lateral error does not change the projection, and
   an error along the leg only moves the switch by that much.
4. **Corner cut.** Pk is passed when p is within ``corner_zone_m`` of Pk along A (projection at
   least ``|A| - corner_zone_m``, and not behind A's start) and nearer to B than to A. The
   look-ahead point turns the vehicle onto B before Pk, so at a sharp corner it may never cross
   A's perpendicular at Pk; the zone keeps a B that runs back beside A (a hairpin) from taking
   the switch early.
5. **Arrival.** The last waypoint has rule 2 with ``arrival_radius_m`` and rule 3 (passed the
   end along the last leg); then the tracker is ARRIVED and stays so.

None of these rules needs the vehicle to come near a waypoint: they need it to come past it,
which a 10 m error delays or advances by at most that error, and never turns back.

**Look-ahead point** ("carrot"). The point ``lookahead_m`` along the route polyline past the
projection of p on A (clamped to A), continuing over the following legs and stopping at the end.
Its bearing is steadier than the waypoint's: when the estimate jumps sideways by metres the
bearing to a point 15 m ahead on the route swings less than the bearing to a waypoint that
may be a few metres away, and it never points backwards to a waypoint beside the vehicle. It
also rounds corners smoothly.

Geometry is in the local frame (east, north); the vehicle frame is x forward, y left, from the
estimated pose (heading counter-clockwise from east); bearings are counter-clockwise from the
vehicle's x axis (positive to the left), in [-pi, pi).
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field

import structlog

from augv.core.config import spec
from augv.core.errors import InputError
from augv.core.log import get_logger
from augv.core.route import LocalRoute

log = get_logger(__name__)


@dataclass(frozen=True)
class WaypointConfig:
    """Waypoint switching and look-ahead (defaults: a standalone GPS of 10 m CEP, a 3 m wide
    truck at up to 8 m/s, a local view 3 m to 18 m ahead)."""

    acceptance_radius_m: float = field(
        default=4.0, metadata=spec(min=0.0, max=1000.0, doc="a waypoint this near is passed")
    )
    arrival_radius_m: float = field(
        default=4.0, metadata=spec(min=0.0, max=1000.0, doc="the last waypoint this near: ARRIVED")
    )
    start_radius_m: float = field(
        default=20.0,
        metadata=spec(
            min=0.0, max=10_000.0, doc="first seen this near the first leg: P0 is passed"
        ),
    )
    corner_zone_m: float = field(
        default=15.0,
        metadata=spec(min=0.0, max=1000.0, doc="before a waypoint, nearer the next leg: passed"),
    )
    lookahead_m: float = field(
        default=15.0,
        metadata=spec(min=0.5, max=1000.0, doc="the look-ahead point along the route"),
    )


@dataclass(frozen=True)
class Guidance:
    """What the frame step needs. Positions in the vehicle frame (x forward, y left); bearings
    counter-clockwise from x; ``index`` of ``count`` (0-based) is the active waypoint, the last
    one once ``arrived``."""

    arrived: bool
    index: int
    count: int
    name: str | None
    waypoint_x_m: float
    waypoint_y_m: float
    waypoint_distance_m: float
    waypoint_bearing_rad: float
    lookahead_x_m: float
    lookahead_y_m: float
    lookahead_bearing_rad: float
    lookahead_east_m: float
    lookahead_north_m: float
    cross_track_m: float  # from the active leg, positive to its left
    remaining_m: float  # along the route from the projection to the end
    speed_limit_mps: float | None  # the lowest limit from here to the look-ahead point


def _wrap(a: float) -> float:
    return (a + math.pi) % (2.0 * math.pi) - math.pi


class WaypointTracker:
    """Holds the active waypoint of one route (module docstring); deterministic."""

    def __init__(
        self,
        route: LocalRoute,
        cfg: WaypointConfig | None = None,
        *,
        logger: structlog.typing.FilteringBoundLogger | None = None,
    ) -> None:
        if route.count < 2:
            raise InputError(f"{route.source}: a route needs at least 2 points")
        self.route = route
        self.cfg = cfg or WaypointConfig()
        self._pts = [(float(e), float(n)) for e, n in zip(route.east_m, route.north_m, strict=True)]
        self._arc = [0.0]
        for (ae, an), (be, bn) in itertools.pairwise(self._pts):
            self._arc.append(self._arc[-1] + math.hypot(be - ae, bn - an))
        self.index = 0
        self.arrived = False
        self.start: tuple[float, float] | None = None
        self.last: Guidance | None = None
        self._logger = logger  # a simulation's judge names its own; None: the module's

    @property
    def count(self) -> int:
        return len(self._pts)

    @property
    def log(self) -> structlog.typing.FilteringBoundLogger:
        return log if self._logger is None else self._logger

    # --- geometry -------------------------------------------------------------------------

    def _leg(self, k: int) -> tuple[tuple[float, float], tuple[float, float]]:
        """The leg that ends at waypoint k."""
        if k == 0:
            assert self.start is not None
            return self.start, self._pts[0]
        return self._pts[k - 1], self._pts[k]

    @staticmethod
    def _project(
        p: tuple[float, float], a: tuple[float, float], b: tuple[float, float]
    ) -> tuple[float, float, float]:
        """(along-track from a on the line ab, length of ab, signed cross-track, left +)."""
        de, dn = b[0] - a[0], b[1] - a[1]
        length = math.hypot(de, dn)
        if length == 0.0:
            return 0.0, 0.0, math.hypot(p[0] - a[0], p[1] - a[1])
        ue, un = de / length, dn / length
        re, rn = p[0] - a[0], p[1] - a[1]
        return re * ue + rn * un, length, ue * rn - un * re

    @classmethod
    def _segment_distance(
        cls, p: tuple[float, float], a: tuple[float, float], b: tuple[float, float]
    ) -> float:
        s, length, _ = cls._project(p, a, b)
        f = 0.0 if length == 0.0 else min(1.0, max(0.0, s / length))
        return math.hypot(p[0] - (a[0] + f * (b[0] - a[0])), p[1] - (a[1] + f * (b[1] - a[1])))

    def _passed(self, k: int, p: tuple[float, float]) -> bool:
        c = self.cfg
        wp = self._pts[k]
        last = k == self.count - 1
        radius = c.arrival_radius_m if last else c.acceptance_radius_m
        if math.hypot(p[0] - wp[0], p[1] - wp[1]) <= radius:
            return True
        a, b = self._leg(k)
        s, length, _ = self._project(p, a, b)
        if s >= length:
            return True
        if last or s < max(0.0, length - c.corner_zone_m):
            return False  # the zone lies on the leg: never behind its start
        nxt = self._pts[k + 1]
        return self._segment_distance(p, wp, nxt) < self._segment_distance(p, a, b)

    def _point_at(self, g: float, k: int) -> tuple[float, float]:
        """The route point at arc position ``g`` (negative: on the start leg to P0 of length
        ``-g`` at most, when waypoint 0 is active)."""
        if g < 0.0 and k == 0:
            a, b = self._leg(0)
            length = math.hypot(b[0] - a[0], b[1] - a[1])
            f = 1.0 + g / length if length > 0 else 1.0
            return a[0] + f * (b[0] - a[0]), a[1] + f * (b[1] - a[1])
        g = min(max(g, 0.0), self._arc[-1])
        j = self._segment_of(g)
        a, b = self._pts[j], self._pts[j + 1]
        seg = self._arc[j + 1] - self._arc[j]
        f = (g - self._arc[j]) / seg if seg > 0 else 0.0
        return a[0] + f * (b[0] - a[0]), a[1] + f * (b[1] - a[1])

    def _segment_of(self, g: float) -> int:
        j = 0
        while j < self.count - 2 and g >= self._arc[j + 1]:
            j += 1
        return j

    def _speed_limit(self, g0: float, g1: float) -> float | None:
        if g1 < 0.0:
            return None  # still on the start leg, which is no segment of the route
        limits = self.route.speed_limit_mps
        lo, hi = self._segment_of(max(g0, 0.0)), self._segment_of(g1)
        found = [float(limits[j]) for j in range(lo, hi + 1) if not math.isnan(limits[j])]
        return min(found) if found else None

    # --- the step -------------------------------------------------------------------------

    def advance(self, east_m: float, north_m: float) -> None:
        """Advance past every waypoint the position ``(east_m, north_m)`` has passed (the rules
        of the module docstring; finite numbers, which :meth:`update` checks). A simulation
        runs this on the vehicle's true position to judge the same rule by the truth."""
        p = (east_m, north_m)
        if self.start is None:
            self.start = p
            if self._segment_distance(p, self._pts[0], self._pts[1]) <= self.cfg.start_radius_m:
                self.index = 1
                self.log.info("waypoint_start_at_p0", count=self.count)
        while not self.arrived and self._passed(self.index, p):
            if self.index == self.count - 1:
                self.arrived = True
                self.log.info("waypoint_arrived", index=self.index, count=self.count)
            else:
                self.log.info("waypoint_passed", index=self.index, count=self.count)
                self.index += 1

    def update(self, east_m: float, north_m: float, heading_rad: float) -> Guidance:
        """Advance past every waypoint the estimate has passed, then guide from it."""
        if not all(math.isfinite(v) for v in (east_m, north_m, heading_rad)):
            raise InputError(
                f"pose ({east_m}, {north_m}, {heading_rad}) is invalid: allowed are finite "
                "numbers"
            )
        self.advance(east_m, north_m)
        self.last = self._guidance((east_m, north_m), heading_rad)
        return self.last

    def _guidance(self, p: tuple[float, float], heading: float) -> Guidance:
        k = self.index
        a, b = self._leg(k)
        s, length, cross = self._project(p, a, b)
        s_clamped = min(max(s, 0.0), length)
        # arc positions on the start leg are negative
        g = s_clamped - length if k == 0 else self._arc[k - 1] + s_clamped
        end = self._arc[-1]
        if self.arrived:
            g = end
        g_ahead = min(g + self.cfg.lookahead_m, end)
        carrot = self._point_at(g_ahead, k)
        wp = self._pts[k]
        cs, sn = math.cos(heading), math.sin(heading)

        def to_vehicle(q: tuple[float, float]) -> tuple[float, float]:
            de, dn = q[0] - p[0], q[1] - p[1]
            return cs * de + sn * dn, -sn * de + cs * dn

        wx, wy = to_vehicle(wp)
        lx, ly = to_vehicle(carrot)
        return Guidance(
            arrived=self.arrived,
            index=k,
            count=self.count,
            name=self.route.names[k],
            waypoint_x_m=wx,
            waypoint_y_m=wy,
            waypoint_distance_m=math.hypot(wx, wy),
            waypoint_bearing_rad=_wrap(math.atan2(wy, wx)),
            lookahead_x_m=lx,
            lookahead_y_m=ly,
            lookahead_bearing_rad=_wrap(math.atan2(ly, lx)),
            lookahead_east_m=carrot[0],
            lookahead_north_m=carrot[1],
            cross_track_m=cross,
            remaining_m=end - g,
            speed_limit_mps=self._speed_limit(g, g_ahead),
        )
