"""A closed loop around the pure frame step, for its tests: a kinematic vehicle in a ray-cast
world of boxes and trenches (tests/fusion_world.py), its scans, GPS fixes and VCU states built
from the truth, and the commands fed back. World frame: east (x), north (y), metres; yaw
counter-clockwise from east."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np

from augv.app.config import load_config
from augv.core.frame import Command, FrameConfig, FrameInputs, FrameRecord, new_state, step
from augv.core.geodesy import LocalFrame
from augv.core.protocols.can import VcuState
from augv.core.protocols.nmea import GpsFix
from augv.core.route import parse_route, to_local
from augv.world.plant import VehicleLimits, VehicleState, steer_for_heading
from augv.world.plant import step as plant_step
from tests.fusion_world import FRONT, TERRAIN, World, sensor_scan

WHOLE = load_config()  # the shipped vehicle configuration
VEHICLE: FrameConfig = WHOLE.nav  # its navigation part
ORIGIN = (1.3, 103.8)
LIMITS = VehicleLimits()
FRAME = LocalFrame(*ORIGIN)


def route_through(points_en: list[tuple[float, float]], cfg: FrameConfig):  # type: ignore[no-untyped-def]
    """A route through local (east, north) points, as a CSV route file would give it."""
    lat, lon, _ = FRAME.to_geodetic([p[0] for p in points_en], [p[1] for p in points_en])
    text = "lat,lon\n" + "".join(f"{a:.9f},{b:.9f}\n" for a, b in zip(lat, lon, strict=True))
    return to_local(parse_route(text, "test.csv"), cfg.route)


@dataclass
class Truth:
    x: float = 0.0
    y: float = 0.0
    yaw: float = 0.0
    speed: float = 0.0
    yaw_rate: float = 0.0


@dataclass
class Loop:
    """Runs frames at 10 Hz; ``plant`` follows the command as the simulated VCU does: the
    kinematic bicycle of :mod:`augv.world.plant` (3.5 m wheelbase, 30° steering at 30°/s,
    1 m/s^2, braking at 1.5 or 2 for a STOP) steered by pure pursuit 6 m along the commanded
    heading. ``truth`` is the front axle centre, the vehicle frame's origin."""

    world: World
    cfg: FrameConfig = field(default_factory=lambda: VEHICLE)
    route: list[tuple[float, float]] | None = None
    truth: Truth = field(default_factory=Truth)
    t: float = 100.0
    gps_offset: tuple[float, float] = (0.0, 0.0)
    records: list[FrameRecord] = field(default_factory=list)
    commands: list[Command] = field(default_factory=list)
    track: list[tuple[float, float]] = field(default_factory=list)

    def __post_init__(self) -> None:
        local = route_through(self.route, self.cfg) if self.route else None
        self.state = new_state(self.cfg, local)
        self.epoch = 0
        self.steer = 0.0

    def inputs(self, **override: object) -> FrameInputs:
        tr = self.truth
        pose = (tr.x, tr.y, tr.yaw)
        scans = {
            "front": sensor_scan(self.world, FRONT, pose, self.t - 0.02),
            "terrain": sensor_scan(self.world, TERRAIN, pose, self.t - 0.03),
        }
        self.epoch += 1
        lat, lon, _ = FRAME.to_geodetic(tr.x + self.gps_offset[0], tr.y + self.gps_offset[1])
        # the receiver at the front axle: its course and speed are the front axle's travel,
        # out of the heading on a turn by the yaw rate times the wheelbase
        side = tr.yaw_rate * LIMITS.wheelbase_m
        course = (90.0 - math.degrees(tr.yaw + math.atan2(side, max(tr.speed, 1e-9)))) % 360.0
        fix = GpsFix(
            host_time=self.t - 0.05, time_us=self.epoch * 100_000, date=None, valid=True,
            mode=3, lat=float(lat), lon=float(lon), hdop=1.0,
            speed_mps=math.hypot(tr.speed, side),
            course_deg=course, quality=1, satellites=9, alt_m=15.0,
        )
        vcu = VcuState(tr.speed, math.degrees(tr.yaw_rate), math.degrees(self.steer), "AUTO",
                       False, "TRACKING",
                       self.epoch % 16)
        base = FrameInputs(now_s=self.t, scans=scans, fix=fix, vcu=vcu, vcu_rx_s=self.t - 0.01)
        return dataclasses.replace(base, **override)  # type: ignore[arg-type]

    def frame(self, **override: object) -> Command:
        command, self.state, record = step(self.inputs(**override), self.state, self.cfg)
        self.records.append(record)
        self.commands.append(command)
        self.plant(command, 0.1)
        self.t += 0.1
        return command

    def plant(self, command: Command, dt: float) -> None:
        tr = self.truth
        drive = command.mode == "DRIVE"
        # a STOP holds the wheels where they are, as the VCU does
        steer = steer_for_heading(
            math.radians(command.heading_deg), LIMITS.wheelbase_m, 6.0
        ) if drive else self.steer
        rear = VehicleState(
            tr.x - LIMITS.wheelbase_m * math.cos(tr.yaw),
            tr.y - LIMITS.wheelbase_m * math.sin(tr.yaw),
            tr.yaw, tr.speed, self.steer,
        )
        for _ in range(4):  # the VCU's own tick
            rear = plant_step(rear, LIMITS, dt / 4, command.speed_mps if drive else 0.0,
                              steer, 1.5)
        self.steer = rear.steer_rad
        tr.yaw, tr.speed, tr.yaw_rate = rear.yaw_rad, rear.speed_mps, rear.yaw_rate_rps
        tr.x = rear.x_m + LIMITS.wheelbase_m * math.cos(tr.yaw)
        tr.y = rear.y_m + LIMITS.wheelbase_m * math.sin(tr.yaw)
        self.track.append((tr.x, tr.y))

    def run(self, frames: int, **override: object) -> list[Command]:
        return [self.frame(**override) for _ in range(frames)]


def body_clearance(world: World, x: float, y: float, yaw: float, half_width: float,
                   length: float) -> float:
    """The distance from the vehicle's rectangle (front axle at (x, y), body ``length`` behind
    it) to the nearest box, 0 when they overlap: by sampling the boxes' outlines."""
    c, s = math.cos(yaw), math.sin(yaw)
    best = math.inf
    for b in world.boxes:
        xs = np.linspace(b.x0, b.x1, 20)
        ys = np.linspace(b.y0, b.y1, 20)
        pts = np.concatenate([
            np.stack([xs, np.full(20, b.y0)], 1), np.stack([xs, np.full(20, b.y1)], 1),
            np.stack([np.full(20, b.x0), ys], 1), np.stack([np.full(20, b.x1), ys], 1),
        ])
        dx, dy = pts[:, 0] - x, pts[:, 1] - y
        along = dx * c + dy * s  # ahead of the front axle is positive
        across = -dx * s + dy * c
        ox = np.maximum(0.0, np.maximum(along, -length - along))
        oy = np.maximum(0.0, np.abs(across) - half_width)
        best = min(best, float(np.hypot(ox, oy).min()))
    return best
