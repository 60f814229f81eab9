"""The simulated world: a scenario's ground and the vehicle's true state in it, and what the
vehicle's sensors see of it.

:class:`World` is shared by both simulations: the fast mode (:mod:`augv.world.fast`) and the
real-time ``augv sim`` that runs the unmodified ``augv run`` against the simulated devices. It
holds the truth and answers questions about it; it sends nothing and reads no clock:

- **the truth**: :meth:`World.apply_vehicle` takes the plant state the simulated VCU computed
  (:class:`augv.world.plant.VehicleState`, rear axle) at a time; the world keeps the last
  seconds of it, so :meth:`World.pose_at` gives the front axle pose at any recent time
  (interpolated, or carried on along the newest speed and yaw rate past the newest state);
- **lasers**: :meth:`World.ranges` is the ``ranges_fn`` the device simulators take: the ranges
  a scanner measures from its mount on the vehicle at time ``t``, NaN where a beam has no
  return within the device's range (:mod:`augv.world.raycast`);
- **GPS**: :meth:`World.gps_track` is the truth track for
  :class:`drivers.sim.gps.GpsSimulator` (the antenna at the front axle): latitude, longitude,
  speed and course over ground;
- **road detection**: :meth:`World.road_datagram` is the datagram the camera sends
  (``docs/road-centroids.md``): the centre line of the road in view, in the vehicle frame at the
  exposure;
- **checks**: :meth:`World.collision`, :meth:`World.overlaps` and :meth:`World.clearance_m`
  for the vehicle's footprint (``[vehicle]`` width by length behind the front axle, and the
  overhangs) against the obstacles and the trenches too wide to cross, :meth:`World.on_road`;
- **events**: :meth:`World.events_at`, the scenario's timeline (:mod:`augv.world.timeline`).

World frame: x east, y north (the tangent plane at the scenario's origin), yaw counter-clockwise
from east. Vehicle frame: x forward, y left, origin at the front axle centre.
"""

from __future__ import annotations

import bisect
import dataclasses
import json
import math
from collections import deque
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
import shapely
from shapely.geometry import LineString, Polygon
from shapely.geometry.base import BaseGeometry

from augv.core.config import VehicleConfig
from augv.core.mounts import MountPose
from augv.core.roads import MESSAGE_TYPE, VERSION
from augv.world.plant import VehicleState
from augv.world.raycast import Solids, scan
from augv.world.scenario import Scenario
from augv.world.timeline import Conditions, Timeline
from drivers.sim.gps import SimEpoch

HISTORY_S = 2.0  # truth kept for late questions (a scan measured before its telegram arrived)
EXACT_CLEARANCE_M = 10.0  # clearance is exact below this; beyond it, a lower bound above it


@dataclass(frozen=True)
class LaserModel:
    """One scanner as the world sees it: its mount and the device's range (beyond it a beam
    has no return)."""

    mount: MountPose
    max_range_m: float


@dataclass(frozen=True)
class Pose:
    """The front axle centre in the world frame and the vehicle's motion there."""

    t_s: float
    x_m: float
    y_m: float
    yaw_rad: float
    speed_mps: float  # of the rear axle, as the VCU measures it
    yaw_rate_rps: float
    steer_rad: float


def min_width(outline: np.ndarray) -> float:
    """The smallest width of a polygon: of its convex hull, the least over the hull's edges of
    the farthest vertex from the edge's line (exact for a convex polygon: rotating calipers)."""
    hull = np.asarray(shapely.convex_hull(Polygon(outline)).exterior.coords)[:-1]
    best = math.inf
    for i in range(len(hull)):
        a, b = hull[i], hull[(i + 1) % len(hull)]
        e = b - a
        n = math.hypot(*e)
        if n == 0.0:
            continue
        d = np.abs((hull[:, 0] - a[0]) * e[1] - (hull[:, 1] - a[1]) * e[0]) / n
        best = min(best, float(d.max()))
    return best


class World:
    """A scenario's world and the vehicle's truth in it (see the module docstring)."""

    def __init__(
        self,
        scenario: Scenario,
        lasers: Mapping[str, LaserModel],
        vehicle: VehicleConfig,
        wheelbase_m: float,
    ) -> None:
        self.scenario = scenario
        s = scenario.spec
        self.frame = scenario.frame
        self.lasers = dict(lasers)
        self.vehicle = vehicle
        self.wheelbase_m = wheelbase_m
        self.timeline = Timeline(s.events)
        self._rotations = {n: m.mount.rotation() for n, m in self.lasers.items()}
        self._origins = {n: m.mount.origin for n, m in self.lasers.items()}

        obstacles = [np.asarray(o.outline(), np.float64) for o in s.obstacles]
        trenches = [np.asarray(t.outline(), np.float64) for t in s.trenches]
        self.obstacle_solids = Solids.pack(obstacles, [o.height_m for o in s.obstacles])
        self.trench_solids = Solids.pack(trenches, [t.depth_m for t in s.trenches])
        self.trench_widths = [min_width(t) for t in trenches]
        # what the body must never touch: obstacles, and trenches too wide for the tracks
        limit = vehicle.crossable_trench_width_m
        self.blocking: list[tuple[str, Polygon]] = [
            (o.name or f"obstacles[{i}]", Polygon(p))
            for i, (o, p) in enumerate(zip(s.obstacles, obstacles, strict=True))
        ] + [
            (t.name or f"trenches[{i}]", Polygon(p))
            for i, (t, p, w) in enumerate(zip(s.trenches, trenches, self.trench_widths,
                                              strict=True))
            if w > limit + 1e-9
        ]
        self._blocking = np.array([p for _, p in self.blocking], dtype=object)
        self._tree = shapely.STRtree(self._blocking)
        self._bbox = np.array([p.bounds for _, p in self.blocking]).reshape(-1, 4)
        rear = vehicle.length_m + vehicle.rear_overhang_m
        front = vehicle.front_overhang_m
        self._reach = math.hypot(max(rear, front), vehicle.width_m / 2)
        self.road_lines = [LineString(r.points_m) for r in s.roads]
        areas = [line.buffer(r.width_m / 2, cap_style="flat") for line, r in
                 zip(self.road_lines, s.roads, strict=True)]
        self.road_area = shapely.union_all(areas) if areas else Polygon()
        shapely.prepare(self.road_area)
        cam = s.camera
        t = math.tan(math.radians(cam.half_fov_deg))
        self._view = Polygon([(cam.near_m, -cam.near_m * t), (cam.far_m, -cam.far_m * t),
                              (cam.far_m, cam.far_m * t), (cam.near_m, cam.near_m * t)])
        hw = vehicle.width_m / 2
        self._body = ((front, hw), (-rear, hw), (-rear, -hw), (front, -hw))
        self._history: deque[tuple[float, VehicleState]] = deque()
        self._times: list[float] = []
        self.apply_vehicle(self.initial_vehicle(), 0.0)

    # --- the truth ---------------------------------------------------------------------------

    def initial_vehicle(self) -> VehicleState:
        """The plant state at the scenario's start pose, at rest (rear axle reference)."""
        st = self.scenario.spec.start
        yaw = math.radians(st.yaw_deg)
        return VehicleState(
            x_m=st.x_m - self.wheelbase_m * math.cos(yaw),
            y_m=st.y_m - self.wheelbase_m * math.sin(yaw),
            yaw_rad=math.remainder(yaw, 2 * math.pi),
        )

    def apply_vehicle(self, state: VehicleState, t: float) -> None:
        """The plant state the simulated VCU computed for time ``t`` (not before the last)."""
        if self._history and t < self._history[-1][0]:
            raise ValueError(f"time went backwards: {self._history[-1][0]} -> {t}")
        if self._history and t == self._history[-1][0]:
            self._history.pop()
            self._times.pop()
        self._history.append((t, state))
        self._times.append(t)
        while len(self._history) > 2 and self._history[1][0] < t - HISTORY_S:
            self._history.popleft()
            self._times.pop(0)

    @property
    def time_s(self) -> float:
        return self._history[-1][0]

    def _front(self, t: float, s: VehicleState) -> Pose:
        L = self.wheelbase_m
        return Pose(t, s.x_m + L * math.cos(s.yaw_rad), s.y_m + L * math.sin(s.yaw_rad),
                    s.yaw_rad, s.speed_mps, s.yaw_rate_rps, s.steer_rad)

    def pose_at(self, t: float | None = None) -> Pose:
        """The front axle pose at ``t`` (default: the newest state's time)."""
        t_new, newest = self._history[-1]
        if t is None or t >= t_new:
            dt = 0.0 if t is None else t - t_new
            return self._front(t_new + dt, _carry(newest, dt))
        i = bisect.bisect_right(self._times, t)
        if i == 0:
            return self._front(t, _carry(self._history[0][1], t - self._history[0][0]))
        (t0, a), (t1, b) = self._history[i - 1], self._history[i]
        w = (t - t0) / (t1 - t0) if t1 > t0 else 1.0
        dyaw = math.remainder(b.yaw_rad - a.yaw_rad, 2 * math.pi)
        mid = VehicleState(
            a.x_m + w * (b.x_m - a.x_m), a.y_m + w * (b.y_m - a.y_m),
            math.remainder(a.yaw_rad + w * dyaw, 2 * math.pi),
            a.speed_mps + w * (b.speed_mps - a.speed_mps),
            a.steer_rad + w * (b.steer_rad - a.steer_rad),
            a.yaw_rate_rps + w * (b.yaw_rate_rps - a.yaw_rate_rps),
        )
        return self._front(t, mid)

    # --- sensors -----------------------------------------------------------------------------

    def ranges(self, scanner: str, angles: np.ndarray, t: float | None = None) -> np.ndarray:
        """Ranges (m) scanner ``scanner`` measures at ``angles`` (rad, scanner frame) with the
        vehicle at its true pose at ``t``; NaN where a beam has no return."""
        laser = self.lasers[scanner]
        p = self.pose_at(t)
        a = np.ascontiguousarray(angles, dtype=np.float64)
        out = np.empty(a.shape[0])
        ob, tr = self.obstacle_solids, self.trench_solids
        scan(np.array([p.x_m, p.y_m, p.yaw_rad]), self._origins[scanner],
             self._rotations[scanner], a, laser.max_range_m, ob.edges, ob.start, ob.value,
             ob.bbox, tr.edges, tr.start, tr.value, tr.bbox, out)
        return out

    def gps_track(self, t: float) -> tuple[float, float, float, float]:
        """Truth at the GPS antenna (the front axle centre): latitude and longitude (degrees),
        speed over ground (m/s) and course over ground (degrees clockwise from north)."""
        p = self.pose_at(t)
        lat, lon, _ = self.frame.to_geodetic(p.x_m, p.y_m)
        # the front axle moves along yaw + steering angle, faster than the rear axle
        k = math.tan(p.steer_rad)
        c, s = math.cos(p.yaw_rad), math.sin(p.yaw_rad)
        vx = p.speed_mps * (c - k * s)
        vy = p.speed_mps * (s + k * c)
        speed = math.hypot(vx, vy)
        course = (90.0 - math.degrees(math.atan2(vy, vx))) % 360.0 if speed > 0 else 0.0
        return float(lat), float(lon), speed, course

    def road_points(self, t: float | None = None) -> np.ndarray:
        """(N, 2) the centre line of the road in the camera's view at ``t``, in the vehicle
        frame, near to far, every ``[camera] spacing_m``; empty when no road is in view."""
        if not self.road_lines:
            return np.zeros((0, 2))
        p = self.pose_at(t)
        c, s = math.cos(p.yaw_rad), math.sin(p.yaw_rad)
        best: LineString | None = None
        best_d = math.inf
        for line in self.road_lines:
            xy = np.asarray(line.coords) - (p.x_m, p.y_m)
            local = LineString(np.stack([c * xy[:, 0] + s * xy[:, 1],
                                         -s * xy[:, 0] + c * xy[:, 1]], axis=1))
            seen = local.intersection(self._view)
            for piece in getattr(seen, "geoms", [seen]):
                if isinstance(piece, LineString) and not piece.is_empty and piece.length > 0:
                    d = piece.distance(shapely.Point(0.0, 0.0))
                    if d < best_d:
                        best, best_d = piece, d
        if best is None:
            return np.zeros((0, 2))
        coords = np.asarray(best.coords)
        if math.hypot(*coords[0]) > math.hypot(*coords[-1]):
            best = best.reverse()
        step = self.scenario.spec.camera.spacing_m
        n = max(2, math.floor(best.length / step) + 1)
        along = np.minimum(np.arange(n) * step, best.length)
        pts = shapely.line_interpolate_point(best, along)
        return np.stack([shapely.get_x(pts), shapely.get_y(pts)], axis=1)

    def road_datagram(self, t: float, seq: int | None = None) -> bytes | None:
        """The datagram the road-detection camera sends at ``t`` for its image exposed
        ``[camera] latency_s`` earlier; None when the scenario has no roads (no camera input).
        ``seq`` defaults to the image's number at the camera's rate."""
        if not self.road_lines:
            return None
        cam = self.scenario.spec.camera
        exposed = t - cam.latency_s
        if seq is None:
            seq = max(0, round(exposed * cam.rate_hz)) % 2**32
        pts = np.round(self.road_points(exposed), 3)
        msg = {"type": MESSAGE_TYPE, "version": VERSION, "seq": seq,
               "latency_s": cam.latency_s, "points_m": pts.tolist()}
        return json.dumps(msg, separators=(",", ":")).encode()

    # --- checks ------------------------------------------------------------------------------

    def outline(self, x_m: float, y_m: float, yaw_rad: float) -> list[tuple[float, float]]:
        """The body's corners in the world frame with the front axle centre at ``(x_m, y_m)``
        heading ``yaw_rad``: front left, rear left, rear right, front right."""
        c, s = math.cos(yaw_rad), math.sin(yaw_rad)
        return [(x_m + c * bx - s * by, y_m + s * bx + c * by) for bx, by in self._body]

    def footprint(self, t: float | None = None) -> Polygon:
        """The body: ``[vehicle] width_m`` wide, from ``front_overhang_m`` ahead of the front
        axle to ``length_m + rear_overhang_m`` behind it."""
        p = self.pose_at(t)
        return shapely.polygons(self.outline(p.x_m, p.y_m, p.yaw_rad))

    def collision(self, t: float | None = None) -> tuple[str, ...]:
        """The names of the obstacles and uncrossable trenches the footprint meets."""
        if not len(self._blocking):
            return ()
        hit = self._tree.query(self.footprint(t), predicate="intersects")
        return tuple(self.blocking[i][0] for i in sorted(hit))

    def overlaps(self, t: float | None = None) -> list[tuple[str, BaseGeometry]]:
        """What the footprint meets at ``t``, each by name with the overlap (a polygon, or a
        line or point where they only touch), in the order of :meth:`collision`."""
        if not len(self._blocking):
            return []
        body = self.footprint(t)
        hit = self._tree.query(body, predicate="intersects")
        return [(self.blocking[i][0], shapely.intersection(body, self.blocking[i][1]))
                for i in sorted(hit)]

    def clearance_m(self, t: float | None = None) -> float:
        """The distance from the footprint to the nearest obstacle or uncrossable trench (0 when
        they meet; inf when there is none): exact up to :data:`EXACT_CLEARANCE_M`, beyond it a
        lower bound that is itself beyond it."""
        if not len(self._blocking):
            return math.inf
        p = self.pose_at(t)
        # a lower bound first: the bounding boxes' distance from the front axle, less the
        # footprint's reach from it; the exact distance only where it can be small
        b = self._bbox
        dx = np.maximum(0.0, np.maximum(b[:, 0] - p.x_m, p.x_m - b[:, 2]))
        dy = np.maximum(0.0, np.maximum(b[:, 1] - p.y_m, p.y_m - b[:, 3]))
        bound = float(np.sqrt(dx * dx + dy * dy).min()) - self._reach
        if bound > EXACT_CLEARANCE_M:
            return bound
        _, dist = self._tree.query_nearest(self.footprint(t), return_distance=True)
        return float(dist.min())

    def on_road(self, t: float | None = None) -> bool:
        """Is the front axle centre on a road?"""
        p = self.pose_at(t)
        return bool(shapely.contains_xy(self.road_area, p.x_m, p.y_m))

    def events_at(self, t: float) -> Conditions:
        return self.timeline.at(t)

    def reported_epoch(self, e: SimEpoch) -> SimEpoch:
        """What the receiver reports of epoch ``e`` under the timeline's conditions at its time:
        no fix during an outage, the fix moved by a GPS jump's offset."""
        cond = self.events_at(e.t)
        if cond.gps_outage:
            return dataclasses.replace(e, has_fix=False)
        if cond.gps_offset_m == (0.0, 0.0):
            return e
        east, north = cond.gps_offset_m
        x, y, _ = self.frame.to_enu(e.lat, e.lon)
        lat, lon, _ = self.frame.to_geodetic(float(x) + east, float(y) + north)
        return dataclasses.replace(e, lat=float(lat), lon=float(lon),
                                   error_east_m=e.error_east_m + east,
                                   error_north_m=e.error_north_m + north)


def _carry(s: VehicleState, dt: float) -> VehicleState:
    """``s`` carried ``dt`` seconds along its speed and yaw rate (a circular arc)."""
    if dt == 0.0:
        return s
    w = s.yaw_rate_rps
    d = s.speed_mps * dt
    if abs(w * dt) < 1e-9:
        dx, dy = d * math.cos(s.yaw_rad), d * math.sin(s.yaw_rad)
    else:
        r = s.speed_mps / w
        dx = r * (math.sin(s.yaw_rad + w * dt) - math.sin(s.yaw_rad))
        dy = -r * (math.cos(s.yaw_rad + w * dt) - math.cos(s.yaw_rad))
    return VehicleState(s.x_m + dx, s.y_m + dy, math.remainder(s.yaw_rad + w * dt, 2 * math.pi),
                        s.speed_mps, s.steer_rad, s.yaw_rate_rps)
