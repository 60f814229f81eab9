"""Scenario files: a simulated world in TOML (the format is in ``docs/simulation.md``).

A scenario is a piece of ground around a geographic origin: roads (polylines with a width),
obstacles (polygons standing ``height_m`` tall), trenches (polygons cut ``depth_m`` deep), the
route to drive (inline local or geographic points, or a GPX/CSV file next to the scenario), the
vehicle's start pose, a timeline of events (GPS outage, laser cut or fault, VCU silence, e-stop,
GPS jump), the seed of the GPS noise, a time limit, how a run is judged (``[judge]``), and
overrides of the navigation configuration, the simulated GPS receiver and the simulated VCU.

World frame: the tangent plane at ``[origin]`` (:class:`augv.core.geodesy.LocalFrame`), x east,
y north, metres; yaw counter-clockwise from east. The start pose is the front axle centre (the
vehicle frame's origin).

Every table is a frozen dataclass loaded with :func:`augv.core.config.load_section`: a wrong key
or value is a :class:`~augv.core.errors.ConfigError` naming the file, the table (``[roads[1]]``),
the key, the value and what is allowed. Shipped scenarios are found by name in the package's
``scenarios`` folder (:func:`augv.core.resources.shipped`); any other by its path.
"""

from __future__ import annotations

import csv
import dataclasses
import io
import math
import typing
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from augv.core.config import CSpaceConfig, VehicleConfig, load_section, read_toml, spec
from augv.core.errors import ConfigError
from augv.core.frame import FrameConfig
from augv.core.geodesy import LocalFrame
from augv.core.resources import shipped, shipped_path
from augv.core.route import LocalRoute, Route, load_route, parse_route, to_local
from augv.world.vcu import VcuConfig
from drivers.sim.gps import GpsSimConfig

SCENARIO_FOLDER = "scenarios"
DEFAULT_SCENARIO = "loop-1km"

XY = tuple[float, float]
Polygon = tuple[XY, ...]

EVENT_KINDS = (
    "gps_outage",  # t_s .. until_s: the receiver reports no fix
    "gps_jump",  # t_s .. until_s: the reported position is off by offset_m (east, north)
    "laser_cut",  # t_s .. until_s: the scanner sends nothing
    "laser_fault",  # t_s .. until_s: the scanner's driver reports it faulted
    "vcu_silence",  # t_s .. until_s: the VCU stops sending VCU_State
    "estop_press",  # t_s: the emergency stop is pressed
    "estop_release",  # t_s: it is released
)
EXPECTATIONS = (
    "arrive",  # a way exists: every waypoint can be passed (a generated world's certificate)
    "stop",  # no way exists: the vehicle must end in a clean stop without contact
)
GENERATOR_KEYS = {"family": str, "version": int, "seed": int, "index": int}
INTERVAL_KINDS = ("gps_outage", "gps_jump", "laser_cut", "laser_fault", "vcu_silence")
# the navigation sections a scenario may override; the scanners and the route frame are the
# vehicle's and stay as configured
OVERRIDABLE = (
    "grid", "costs", "vehicle", "cspace", "clearance", "planner", "fusion", "roads", "estimator",
    "road_fix", "waypoints", "guidance", "limits", "safety",
)


@dataclass(frozen=True)
class OriginSpec:
    """``[origin]``: the geographic point the world frame is the tangent plane at."""

    lat_deg: float = field(default=1.3, metadata=spec(min=-89.9, max=89.9))
    lon_deg: float = field(default=103.8, metadata=spec(min=-180.0, max=180.0))


@dataclass(frozen=True)
class StartSpec:
    """``[start]``: the front axle centre and the vehicle's yaw at t = 0."""

    x_m: float = field(default=0.0, metadata=spec(min=-20_000.0, max=20_000.0, doc="east"))
    y_m: float = field(default=0.0, metadata=spec(min=-20_000.0, max=20_000.0, doc="north"))
    yaw_deg: float = field(
        default=0.0, metadata=spec(min=-360.0, max=360.0, doc="counter-clockwise from east")
    )


@dataclass(frozen=True)
class RouteSpec:
    """``[route]``: exactly one of ``points_m`` (world frame), ``points_deg`` ([lat, lon]) or
    ``file`` (GPX or CSV, relative to the scenario file)."""

    points_m: tuple[XY, ...] | None = None
    points_deg: tuple[XY, ...] | None = None
    file: str = field(default="", metadata=spec(doc="GPX or CSV next to the scenario"))

    def check(self, where: str) -> None:
        # an empty array is given too (and then too short, below): "none" only when none is
        given = [k for k in ("points_m", "points_deg") if getattr(self, k) is not None]
        given += ["file"] * bool(self.file)
        if len(given) != 1:
            raise ConfigError(
                f"{where}: give exactly one of points_m, points_deg, file "
                f"(got {', '.join(given) or 'none'})"
            )
        for key in ("points_m", "points_deg"):
            pts = getattr(self, key)
            if pts is not None and len(pts) < 2:
                raise ConfigError(
                    f"{where}: key '{key}' = {[list(p) for p in pts]!r} is invalid: allowed is "
                    "an array of at least 2 points"
                )


def _check_polygon(where: str, key: str, pts: Polygon) -> None:
    if len(pts) < 3:
        raise ConfigError(
            f"{where}: key '{key}' = {[list(p) for p in pts]!r} is invalid: allowed is an array "
            "of at least 3 [x, y] points"
        )
    from shapely.geometry import Polygon as ShapelyPolygon

    if not ShapelyPolygon(pts).is_valid or ShapelyPolygon(pts).area <= 0.0:
        raise ConfigError(
            f"{where}: key '{key}' = {[list(p) for p in pts]!r} is invalid: allowed is a simple "
            "polygon (edges that do not cross) with an area"
        )


@dataclass(frozen=True)
class ShapeSpec:
    """A ground outline: exactly one of ``polygon_m`` (world frame, any order of vertices) or
    ``rect_m`` ([x0, y0, x1, y1], axis-aligned)."""

    polygon_m: Polygon | None = None
    rect_m: tuple[float, float, float, float] | None = None

    def check(self, where: str) -> None:
        given = [k for k in ("polygon_m", "rect_m") if getattr(self, k) is not None]
        if len(given) != 1:
            raise ConfigError(
                f"{where}: give exactly one of polygon_m, rect_m (got {', '.join(given) or 'none'})"
            )
        if self.rect_m is not None:
            x0, y0, x1, y1 = self.rect_m
            if not (x1 > x0 and y1 > y0):
                raise ConfigError(
                    f"{where}: key 'rect_m' = {list(self.rect_m)!r} is invalid: allowed is "
                    "[x0, y0, x1, y1] with x1 > x0 and y1 > y0"
                )
        else:
            assert self.polygon_m is not None
            _check_polygon(where, "polygon_m", self.polygon_m)

    def outline(self) -> Polygon:
        """The vertices, counter-clockwise."""
        if self.rect_m is not None:
            x0, y0, x1, y1 = self.rect_m
            return ((x0, y0), (x1, y0), (x1, y1), (x0, y1))
        assert self.polygon_m is not None
        pts = self.polygon_m
        area2 = sum(a[0] * b[1] - b[0] * a[1] for a, b in zip(pts, pts[1:] + pts[:1], strict=True))
        return pts if area2 > 0 else tuple(reversed(pts))


@dataclass(frozen=True)
class ObstacleSpec(ShapeSpec):
    """``[[obstacles]]``: a solid prism from the ground up to ``height_m``."""

    height_m: float = field(default=1.5, metadata=spec(min=0.05, max=50.0))
    name: str = ""


@dataclass(frozen=True)
class TrenchSpec(ShapeSpec):
    """``[[trenches]]``: a hole with vertical walls and a flat floor ``depth_m`` down."""

    depth_m: float = field(default=1.0, metadata=spec(min=0.2, max=20.0))
    name: str = ""


@dataclass(frozen=True)
class RoadSpec:
    """``[[roads]]``: a centre line and a width (the lasers see it as ground; the
    road-detection camera sees its centre line)."""

    points_m: tuple[XY, ...]
    width_m: float = field(default=7.0, metadata=spec(min=1.0, max=50.0))
    name: str = ""

    def check(self, where: str) -> None:
        if len(self.points_m) < 2:
            raise ConfigError(
                f"{where}: key 'points_m' = {[list(p) for p in self.points_m]!r} is invalid: "
                "allowed is an array of at least 2 [x, y] points"
            )


@dataclass(frozen=True)
class EventSpec:
    """``[[events]]``: something that happens on the timeline (see :data:`EVENT_KINDS`)."""

    kind: str = field(metadata=spec(choices=EVENT_KINDS))
    t_s: float = field(metadata=spec(min=0.0, max=1e6, doc="when it starts (or happens)"))
    until_s: float | None = field(
        default=None, metadata=spec(min=0.0, max=1e6, doc="when it ends (interval kinds)")
    )
    scanner: str = field(default="", metadata=spec(doc="laser_cut, laser_fault: which one"))
    offset_m: XY | None = field(default=None, metadata=spec(doc="gps_jump: [east, north]"))

    def check(self, where: str) -> None:
        interval = self.kind in INTERVAL_KINDS
        if interval and (self.until_s is None or self.until_s <= self.t_s):
            raise ConfigError(
                f"{where}: key 'until_s' = {self.until_s!r} is invalid: allowed is a time > t_s "
                f"({self.t_s}) for kind {self.kind!r}"
            )
        if not interval and self.until_s is not None:
            raise ConfigError(
                f"{where}: key 'until_s' is invalid for kind {self.kind!r}: it happens at t_s"
            )
        laser = self.kind.startswith("laser_")
        if laser != bool(self.scanner):
            raise ConfigError(
                f"{where}: key 'scanner' = {self.scanner!r} is invalid: allowed is "
                + ("a scanner name" if laser else "nothing (only laser events name a scanner)")
                + f" for kind {self.kind!r}"
            )
        if (self.kind == "gps_jump") != (self.offset_m is not None):
            raise ConfigError(
                f"{where}: key 'offset_m' = "
                f"{list(self.offset_m) if self.offset_m else None!r} is invalid: allowed is "
                + ("[east, north] metres" if self.kind == "gps_jump" else "nothing")
                + f" for kind {self.kind!r}"
            )


@dataclass(frozen=True)
class CameraSpec:
    """``[camera]``: the road-detection camera: what part of the road's centre line it sees
    and how late its datagrams are."""

    near_m: float = field(default=3.0, metadata=spec(min=0.0, max=100.0, doc="view starts"))
    far_m: float = field(default=20.0, metadata=spec(min=1.0, max=200.0, doc="view ends"))
    half_fov_deg: float = field(default=50.0, metadata=spec(min=1.0, max=89.0))
    rate_hz: float = field(default=10.0, metadata=spec(min=0.5, max=60.0))
    latency_s: float = field(default=0.05, metadata=spec(min=0.0, max=1.0))
    spacing_m: float = field(default=0.5, metadata=spec(min=0.05, max=10.0, doc="point spacing"))

    def check(self, where: str) -> None:
        if self.far_m <= self.near_m:
            raise ConfigError(
                f"{where}: key 'far_m' = {self.far_m!r} is invalid: allowed is a number > "
                f"near_m ({self.near_m})"
            )


@dataclass(frozen=True)
class JudgeSpec:
    """``[judge]``: how a run is judged by the truth (``augv.world.judge``)."""

    stuck_after_s: float = field(
        default=20.0,
        metadata=spec(min=0.5, max=36_000.0,
                      doc="stopped this long with one stop reason and no event in force: stuck"),
    )


@dataclass(frozen=True)
class ScenarioSpec:
    """The whole file (``config`` is read apart: :func:`_load_overrides`)."""

    name: str = field(metadata=spec(doc="the scenario's name, as used on the command line"))
    description: str = ""
    expect: str | None = field(
        default=None,
        metadata=spec(choices=EXPECTATIONS, doc="what the truth allows: arrival, or a clean stop"),
    )
    seed: int = field(default=0, metadata=spec(min=0, max=2**32 - 1, doc="the GPS noise"))
    time_limit_s: float = field(default=300.0, metadata=spec(min=1.0, max=36_000.0))
    origin: OriginSpec = field(default_factory=OriginSpec)
    start: StartSpec = field(default_factory=StartSpec)
    route: RouteSpec = field(default_factory=RouteSpec)
    roads: tuple[RoadSpec, ...] = ()
    obstacles: tuple[ObstacleSpec, ...] = ()
    trenches: tuple[TrenchSpec, ...] = ()
    events: tuple[EventSpec, ...] = ()
    camera: CameraSpec = field(default_factory=CameraSpec)
    gps: GpsSimConfig = field(default_factory=GpsSimConfig)
    sim_vcu: VcuConfig = field(default_factory=VcuConfig)
    judge: JudgeSpec = field(default_factory=JudgeSpec)


@dataclass(frozen=True)
class Scenario:
    """A loaded scenario: its spec, where it came from, its route (as the navigation reads it),
    its overrides of the navigation configuration (checked, not yet applied) and, for a
    generated world, its ``[generator]`` table (kept as data: ``docs/worlds.md``)."""

    spec: ScenarioSpec
    path: Path
    route: Route
    overrides: Mapping[str, Mapping[str, object]]
    generator: Mapping[str, object] = field(default_factory=dict)

    @property
    def name(self) -> str:
        return self.spec.name

    @property
    def frame(self) -> LocalFrame:
        return LocalFrame(self.spec.origin.lat_deg, self.spec.origin.lon_deg)

    def route_xy(self) -> np.ndarray:
        """(n, 2) the route's points in the world frame, as written (not merged)."""
        lat = np.array([p.lat_deg for p in self.route.points])
        lon = np.array([p.lon_deg for p in self.route.points])
        e, n, _ = self.frame.to_enu(lat, lon)
        return np.stack([e, n], axis=1)

    def route_csv(self) -> str:
        """The route as a CSV route file (``augv run`` reads it as ``[process] route_file``)
        whose numbers read back as the very floats (the shortest repr of each), so the
        process, or a replay of a recording, drives exactly this route."""
        out = io.StringIO()
        rows = csv.writer(out, lineterminator="\n")
        rows.writerow(["lat", "lon", "name", "speed_limit_mps", "on_road"])
        for p in self.route.points:
            limit = "" if p.speed_limit_mps is None else repr(float(p.speed_limit_mps))
            road = "" if p.on_road is None else ("yes" if p.on_road else "no")
            rows.writerow([repr(float(p.lat_deg)), repr(float(p.lon_deg)), p.name or "", limit,
                           road])
        return out.getvalue()

    def local_route(self, cfg: FrameConfig) -> LocalRoute:
        """The route in the navigation's local frame (``[route]`` of ``cfg``)."""
        return to_local(self.route, cfg.route)

    def frame_config(self, base: FrameConfig) -> FrameConfig:
        """``base`` with this scenario's ``[config.<section>]`` overrides applied (the result
        is a new :class:`~augv.core.frame.FrameConfig` like ``base``)."""
        return apply_overrides(base, self.overrides, f"{self.path} [config]")


def apply_overrides(
    base: FrameConfig, overrides: Mapping[str, Mapping[str, object]], where: str
) -> FrameConfig:
    """Each overridden section rebuilt from the base's values and the override's, checked by
    the loader (so a wrong key or value is named), then the whole configuration checked."""
    changes: dict[str, object] = {}
    for section, table in overrides.items():
        current = getattr(base, section)
        merged = {k: v for k, v in dataclasses.asdict(current).items() if v is not None}
        merged.update(table)
        changes[section] = load_section(type(current), merged, f"{where[:-1]}.{section}]")
    if not changes:
        return base
    out = dataclasses.replace(base, **changes)  # type: ignore[arg-type]
    out.check(where)
    return out


def _load_overrides(table: object, where: str) -> dict[str, dict[str, object]]:
    if table is None:
        return {}
    if not isinstance(table, Mapping):
        raise ConfigError(f"{where}: expected a table of configuration sections, got {table!r}")
    hints = typing.get_type_hints(FrameConfig)
    out: dict[str, dict[str, object]] = {}
    for section, value in table.items():
        if section not in OVERRIDABLE:
            raise ConfigError(
                f"{where}: unknown key '{section}': allowed keys are {', '.join(OVERRIDABLE)}"
            )
        sub = f"{where[:-1]}.{section}]"
        if not isinstance(value, Mapping):
            raise ConfigError(f"{sub}: expected a table, got {value!r}")
        load_section(hints[section], value, sub)  # names a wrong key or value now
        out[section] = dict(value)
    return out


def _route_of(spec: RouteSpec, frame: LocalFrame, base: Path, where: str) -> Route:
    if spec.file:
        p = Path(spec.file)
        return load_route(p if p.is_absolute() else base / p)
    if spec.points_deg is not None:
        pts = [(float(a), float(b)) for a, b in spec.points_deg]
    else:
        assert spec.points_m is not None
        e = [p[0] for p in spec.points_m]
        n = [p[1] for p in spec.points_m]
        lat, lon, _ = frame.to_geodetic(e, n)
        pts = list(zip(lat.tolist(), lon.tolist(), strict=True))
    text = "lat,lon\n" + "".join(f"{a:.10f},{b:.10f}\n" for a, b in pts)
    return parse_route(text, f"{where} [route]", "csv")


def list_scenarios() -> list[str]:
    """The names of the shipped scenarios."""
    folder = shipped(SCENARIO_FOLDER)
    return sorted(p.name[:-5] for p in folder.iterdir() if p.name.endswith(".toml"))


def scenario_path(name_or_path: str | Path) -> Path:
    """A shipped scenario's file by name (``loop-1km``), else the path as given."""
    text = str(name_or_path)
    if "/" not in text and not text.endswith(".toml"):
        p = shipped_path(SCENARIO_FOLDER, text + ".toml")
        if not p.is_file():
            raise ConfigError(
                f"no scenario {text!r}: allowed is a path to a .toml file or one of "
                + ", ".join(list_scenarios())
            )
        return p
    return Path(text)


def load_scenario(name_or_path: str | Path) -> Scenario:
    """Read, check and load a scenario (by shipped name or by path)."""
    path = scenario_path(name_or_path)
    table = dict(read_toml(path))
    where = str(path)
    overrides = _load_overrides(table.pop("config", None), f"{where} [config]")
    generator = _load_generator(table.pop("generator", None), f"{where} [generator]")
    spec_ = load_section(ScenarioSpec, table, where)
    frame = LocalFrame(spec_.origin.lat_deg, spec_.origin.lon_deg)
    route = _route_of(spec_.route, frame, path.parent, where)
    _check_world(spec_, overrides, where)
    return Scenario(spec_, path, route, overrides, generator)


def _load_generator(table: object, where: str) -> dict[str, object]:
    """``[generator]``: how a generated world was drawn, kept as data; the keys that name the
    draw (:data:`GENERATOR_KEYS`) must be there with their types."""
    if table is None:
        return {}
    if not isinstance(table, Mapping):
        raise ConfigError(f"{where}: expected a table (how the world was generated), got "
                          f"{table!r}")
    for key, typ in GENERATOR_KEYS.items():
        if key not in table:
            raise ConfigError(f"{where}: missing required key '{key}': a generated world names "
                              f"its {', '.join(GENERATOR_KEYS)}")
        value = table[key]
        if not isinstance(value, typ) or isinstance(value, bool) or (typ is int and value < 0):
            allowed = "a string" if typ is str else "an integer >= 0"
            raise ConfigError(f"{where}: key '{key}' = {value!r} is invalid: allowed is "
                              f"{allowed}")
    return dict(table)


def start_body(s: ScenarioSpec, vehicle: VehicleConfig) -> tuple[XY, ...]:
    """The footprint at the start: ``width_m`` by ``length_m`` behind the front axle at the
    start yaw (world frame, counter-clockwise)."""
    yaw = math.radians(s.start.yaw_deg)
    c, sn = math.cos(yaw), math.sin(yaw)
    hw = vehicle.width_m / 2
    corners = ((0.0, -hw), (0.0, hw), (-vehicle.length_m, hw), (-vehicle.length_m, -hw))
    return tuple((s.start.x_m + c * bx - sn * by, s.start.y_m + sn * bx + c * by)
                 for bx, by in corners)


def _check_world(s: ScenarioSpec, overrides: Mapping[str, Mapping[str, object]],
                 where: str) -> None:
    """What no single table can see: the vehicle must not start inside something, and its
    whole body at the start keeps the lateral margin from every obstacle and every trench too
    wide to cross (the body and margin of the scenario's ``[config.vehicle]`` and
    ``[config.cspace]``, their defaults where it sets none)."""
    from shapely.geometry import Point
    from shapely.geometry import Polygon as ShapelyPolygon

    from augv.world.world import min_width

    vehicle = load_section(VehicleConfig, overrides.get("vehicle", {}), f"{where} [config]")
    margin = load_section(CSpaceConfig, overrides.get("cspace", {}),
                          f"{where} [config]").lateral_margin_m
    start = Point(s.start.x_m, s.start.y_m)
    body = ShapelyPolygon(start_body(s, vehicle))
    for kind, items in (("obstacles", s.obstacles), ("trenches", s.trenches)):
        for i, item in enumerate(items):
            outline = ShapelyPolygon(item.outline())
            if outline.distance(start) < 1e-6:
                raise ConfigError(
                    f"{where} [{kind}[{i}]]: the start point ({s.start.x_m}, {s.start.y_m}) "
                    "lies inside it: allowed is a start on open ground"
                )
            blocking = kind == "obstacles" or (
                min_width(np.asarray(item.outline())) > vehicle.crossable_trench_width_m + 1e-9)
            gap = outline.distance(body)
            if blocking and gap < margin - 1e-9:
                raise ConfigError(
                    f"{where} [{kind}[{i}]]: the body at the start ({vehicle.width_m} m by "
                    f"{vehicle.length_m} m behind the front axle at ({s.start.x_m}, "
                    f"{s.start.y_m}), yaw {s.start.yaw_deg}°) comes {gap:.3f} m near it: "
                    f"allowed is a start whose body keeps the lateral margin ({margin} m) from "
                    "every obstacle and every trench too wide to cross"
                )
    for i, ev in enumerate(s.events):
        if ev.t_s > s.time_limit_s:
            raise ConfigError(
                f"{where} [events[{i}]]: key 't_s' = {ev.t_s} is invalid: allowed is a time "
                f"within time_limit_s ({s.time_limit_s})"
            )
    presses = sorted(e.t_s for e in s.events if e.kind == "estop_press")
    releases = sorted(e.t_s for e in s.events if e.kind == "estop_release")
    if len(releases) > len(presses) or any(
        r < p for p, r in zip(presses, releases, strict=False)
    ):
        raise ConfigError(
            f"{where} [events]: every estop_release needs an earlier estop_press"
        )


def yaw_rad(s: StartSpec) -> float:
    return math.radians(s.yaw_deg)
