"""A ray-cast world for the fusion tests: flat ground, boxes standing on it, trenches cut into
it, and scanners on a vehicle that drives along a known path.

Independent of the code under test: directions come from scipy's rotations, hits from
closed-form slab intersections, the vehicle's path from the closed-form circle; nothing here
imports :mod:`augv.core.fusion`, :mod:`augv.core.mounts` or :mod:`augv.core.odometry`.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial.transform import Rotation

from augv.core.grid import Grid
from augv.core.protocols.scan import BeamReason, Scan

DEVICE_RANGE_M = 50.0  # the simulated devices report no return beyond this


@dataclass(frozen=True)
class Box:
    """A solid axis-aligned box in the world frame (metres)."""

    x0: float
    x1: float
    y0: float
    y1: float
    z1: float
    z0: float = 0.0

    def contains_xy(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        return (x >= self.x0) & (x <= self.x1) & (y >= self.y0) & (y <= self.y1)


@dataclass(frozen=True)
class Trench:
    """An axis-aligned hole cut ``depth`` metres into the ground (vertical walls, flat bottom)."""

    x0: float
    x1: float
    y0: float
    y1: float
    depth: float

    def contains_xy(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        return (x >= self.x0) & (x <= self.x1) & (y >= self.y0) & (y <= self.y1)


@dataclass
class World:
    boxes: list[Box] = field(default_factory=list)
    trenches: list[Trench] = field(default_factory=list)


def _slab(o: np.ndarray, d: np.ndarray, lo: np.ndarray, hi: np.ndarray):
    """Entry and exit ray parameters of (n, 3) rays through the box [lo, hi]."""
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / d
        t_a = (lo - o) * inv
        t_b = (hi - o) * inv
    # a ray parallel to a slab is inside it for every t or for none
    parallel = d == 0.0
    inside = (o >= lo) & (o <= hi)
    t_a = np.where(parallel, np.where(inside, -np.inf, np.inf), t_a)
    t_b = np.where(parallel, np.inf, t_b)
    t_near = np.minimum(t_a, t_b).max(axis=1)
    t_far = np.maximum(t_a, t_b).min(axis=1)
    return t_near, t_far


def cast(world: World, origin: np.ndarray, dirs: np.ndarray) -> np.ndarray:
    """Range of the first surface each ray meets; inf where none."""
    n = dirs.shape[0]
    o = np.broadcast_to(origin, (n, 3))
    best = np.full(n, np.inf)
    down = dirs[:, 2] < 0
    with np.errstate(divide="ignore", invalid="ignore"):
        t_ground = np.where(down, -origin[2] / dirs[:, 2], np.inf)
        gx = origin[0] + t_ground * dirs[:, 0]
        gy = origin[1] + t_ground * dirs[:, 1]
    ground_hit = np.isfinite(t_ground)
    for tr in world.trenches:
        into = ground_hit & tr.contains_xy(gx, gy)
        if into.any():
            lo = np.array([tr.x0, tr.y0, -tr.depth])
            hi = np.array([tr.x1, tr.y1, 0.0])
            _, t_far = _slab(o, dirs, lo, hi)
            # the ray fell into the hole: it meets the wall or the bottom where it leaves it
            t_ground = np.where(into, t_far, t_ground)
    best = np.minimum(best, t_ground)
    for b in world.boxes:
        lo = np.array([b.x0, b.y0, b.z0])
        hi = np.array([b.x1, b.y1, b.z1])
        t_near, t_far = _slab(o, dirs, lo, hi)
        hit = (t_near <= t_far) & (t_far > 0)
        best = np.where(hit, np.minimum(best, np.maximum(t_near, 0.0)), best)
    return best


@dataclass(frozen=True)
class Sensor:
    """A scanner for the world: mount (metres, degrees) and its beam fan."""

    x: float
    y: float
    z: float
    roll: float
    pitch: float
    yaw: float
    fov_deg: float
    step_deg: float = 0.5

    @property
    def angles(self) -> np.ndarray:
        n = round(self.fov_deg / self.step_deg) + 1
        return np.radians(np.linspace(-self.fov_deg / 2, self.fov_deg / 2, n))


FRONT = Sensor(0.8, 0.0, 0.5, 0.0, 0.0, 0.0, 180.0)  # 361 beams
TERRAIN = Sensor(0.0, 0.0, 2.0, 0.0, 20.0, 0.0, 270.0)  # 541 beams


def sensor_scan(
    world: World, sensor: Sensor, pose: tuple[float, float, float], host_time: float
) -> Scan:
    """The scan ``sensor`` takes with the vehicle at ``pose`` (x, y, yaw in the world)."""
    x, y, yaw = pose
    angles = sensor.angles
    mount = Rotation.from_euler("xyz", [sensor.roll, sensor.pitch, sensor.yaw], degrees=True)
    body = Rotation.from_euler("z", yaw)
    beams = np.stack([np.cos(angles), np.sin(angles), np.zeros_like(angles)], axis=1)
    dirs = (body * mount).apply(beams)
    origin = np.array([x, y, 0.0]) + body.apply([sensor.x, sensor.y, sensor.z])
    ranges = cast(world, origin, dirs)
    none = ~(ranges <= DEVICE_RANGE_M)
    reasons = np.where(none, BeamReason.NO_RETURN, BeamReason.VALID).astype(np.uint8)
    return Scan("sim", host_time, angles, np.where(none, np.nan, ranges), reasons)


def arc_pose(speed: float, yaw_rate: float, t: float) -> tuple[float, float, float]:
    """Pose after ``t`` seconds on the circle (or line) from the origin heading along +x."""
    if yaw_rate == 0.0:
        return (speed * t, 0.0, 0.0)
    radius = speed / yaw_rate
    a = yaw_rate * t
    return (radius * math.sin(a), radius * (1.0 - math.cos(a)), a)


def world_mask(grid: Grid, pose: tuple[float, float, float], shapes: list) -> np.ndarray:
    """Grid cells whose centre lies in any of ``shapes`` with the vehicle at ``pose``."""
    xv, yv = grid.cell_centres()
    x, y, yaw = pose
    c, s = math.cos(yaw), math.sin(yaw)
    xw = x + c * xv - s * yv
    yw = y + s * xv + c * yv
    out = np.zeros(grid.shape, dtype=bool)
    for shape in shapes:
        out |= shape.contains_xy(xw, yw)
    return out


@dataclass(frozen=True)
class Frame:
    index: int
    time_s: float
    pose: tuple[float, float, float]  # truth at time_s, world frame
    scans: dict[str, Scan]


def frames(
    world: World | list[World],
    speed: float,
    yaw_rate: float,
    n: int,
    *,
    t0: float = 1000.0,
    dt: float = 0.1,
    latency: dict[str, float] | None = None,
) -> Iterator[Frame]:
    """``n`` frames of the vehicle driving from the origin at constant speed and yaw rate; each
    scanner's scan is taken ``latency`` seconds before the frame (the vehicle was elsewhere)."""
    lat = {"front": 0.03, "terrain": 0.06} if latency is None else latency
    for k in range(n):
        w = world[k] if isinstance(world, list) else world
        t = k * dt
        scans = {}
        for name, sensor in (("front", FRONT), ("terrain", TERRAIN)):
            host = t - lat[name]
            scans[name] = sensor_scan(w, sensor, arc_pose(speed, yaw_rate, host), t0 + host)
        yield Frame(k, t0 + t, arc_pose(speed, yaw_rate, t), scans)
