"""Route files: the global targets the vehicle drives through, in order.

Two forms are read (docs/navigation.md describes both):

- **GPX** 1.0/1.1, parsed with ``gpxpy``: one ``<rte>`` (its ``<rtept>`` in order) or one
  ``<trk>`` (the ``<trkpt>`` of its segments in order, segments joined). A file with several
  routes, several tracks, or both a route and a track is refused rather than guessed at. Point
  names come from ``<name>``; GPX has no speed limit field.
- **CSV**: a header naming the columns, then one point a line::

      # lines starting with '#' are comments; blank lines are skipped
      lat,lon,name,speed_limit_mps
      1.300000,103.800000,start,
      1.300900,103.800000,gate,3.0

  ``lat`` and ``lon`` (decimal degrees, WGS-84) are required, ``name``, ``speed_limit_mps``
  and ``on_road`` are optional and may be left empty; columns can be in any order.

A point's speed limit holds on the segment that starts at it (to the next point), and so does
its ``on_road``: ``yes`` (the segment runs along a road's centre line), ``no`` (it does not, even
if a road beside it looks so) or empty (not said); in a GPX 1.1 file the point's
``<extensions>`` may hold ``<augv:on_road>yes</augv:on_road>`` with ``xmlns:augv``
:data:`GPX_NAMESPACE`. :mod:`augv.core.roadfix` reads it. Parsing is pure
(text in, :class:`Route` out); :func:`load_route` only reads the file and hands its text on. Every
error is a :class:`~augv.core.errors.ConfigError` that names the file and the point (its line in
a CSV, its number and line in a GPX), the value and what is allowed.

The local frame (:func:`route_frame`) is the tangent plane at the route's first point, or at a
configured origin; :func:`to_local` puts the route in it.
"""

from __future__ import annotations

import contextlib
import csv
import math
import xml.parsers.expat
from dataclasses import dataclass, field
from pathlib import Path

import gpxpy
import gpxpy.gpx
import numpy as np
from numpy.typing import NDArray

from augv.core.config import spec
from augv.core.errors import ConfigError
from augv.core.geodesy import LocalFrame
from augv.core.log import get_logger

log = get_logger(__name__)

FORMATS = ("gpx", "csv")
CSV_COLUMNS = ("lat", "lon", "name", "speed_limit_mps", "on_road")
GPX_NAMESPACE = "urn:augv:route:1"  # of the point extensions read here (on_road)
ON_ROAD = {"yes": True, "no": False}
MAX_SPEED_LIMIT_MPS = 100.0


@dataclass(frozen=True)
class RoutePoint:
    """One global target. ``where`` says where it came from, for messages (``line 4``)."""

    lat_deg: float
    lon_deg: float
    name: str | None = None
    speed_limit_mps: float | None = None
    where: str = ""
    on_road: bool | None = None  # the segment that starts here runs along a road; None: unsaid


@dataclass(frozen=True)
class Route:
    """The points of a route file in driving order (at least two)."""

    points: tuple[RoutePoint, ...]
    source: str = "<route>"
    name: str | None = None


@dataclass(frozen=True)
class RouteConfig:
    """Where the local frame is and how a route is put in it."""

    origin_lat_deg: float | None = field(
        default=None,
        metadata=spec(min=-89.9, max=89.9, doc="local frame origin; unset: the first point"),
    )
    origin_lon_deg: float | None = field(
        default=None, metadata=spec(min=-180.0, max=180.0, doc="set with origin_lat_deg")
    )
    min_point_spacing_m: float = field(
        default=0.5,
        metadata=spec(
            min=0.0, max=100.0, doc="a point this close to the one kept before it is merged"
        ),
    )
    max_extent_m: float = field(
        default=20_000.0,
        metadata=spec(
            min=100.0, max=100_000.0, doc="farthest a point may be from the origin (flat plane)"
        ),
    )

    def check(self, where: str) -> None:
        if (self.origin_lat_deg is None) != (self.origin_lon_deg is None):
            raise ConfigError(
                f"{where}: origin_lat_deg and origin_lon_deg must be set together or not at all"
            )


# --- points ---------------------------------------------------------------------------------


def _number(value: str | float | None, what: str, where: str) -> float:
    if value is None or (isinstance(value, str) and not value.strip()):
        raise ConfigError(f"{where}: {what} is missing: allowed is a number")
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ConfigError(f"{where}: {what} {value!r} is not a number") from None
    if not math.isfinite(v):
        raise ConfigError(f"{where}: {what} {value!r} is invalid: allowed is a finite number")
    return v


def make_point(
    lat: str | float | None,
    lon: str | float | None,
    where: str,
    name: str | None = None,
    speed_limit: str | float | None = None,
    on_road: str | None = None,
) -> RoutePoint:
    """A checked point: latitude strictly between -90 and 90 (a tangent plane cannot sit on a
    pole), longitude from -180 to 180, speed limit (if any) positive, on_road ``yes``, ``no``
    or empty."""
    lat_v = _number(lat, "latitude", where)
    lon_v = _number(lon, "longitude", where)
    if not -90.0 < lat_v < 90.0:
        raise ConfigError(
            f"{where}: latitude {lat_v!r} is invalid: allowed is -90 < latitude < 90 degrees"
        )
    if not -180.0 <= lon_v <= 180.0:
        raise ConfigError(
            f"{where}: longitude {lon_v!r} is invalid: allowed is -180 to 180 degrees"
        )
    limit: float | None = None
    if speed_limit is not None and not (isinstance(speed_limit, str) and not speed_limit.strip()):
        limit = _number(speed_limit, "speed_limit_mps", where)
        if not 0.0 < limit <= MAX_SPEED_LIMIT_MPS:
            raise ConfigError(
                f"{where}: speed_limit_mps {limit!r} is invalid: allowed is a number > 0 and "
                f"<= {MAX_SPEED_LIMIT_MPS}"
            )
    road: bool | None = None
    if on_road is not None and on_road.strip():
        if on_road.strip() not in ON_ROAD:
            raise ConfigError(
                f"{where}: on_road {on_road!r} is invalid: allowed is yes, no or empty"
            )
        road = ON_ROAD[on_road.strip()]
    clean = name.strip() if name is not None else None
    return RoutePoint(lat_v, lon_v, clean or None, limit, where, road)


def _route(points: list[RoutePoint], source: str, name: str | None = None) -> Route:
    if len(points) < 2:
        raise ConfigError(
            f"{source}: a route needs at least 2 points, this one has {len(points)}"
        )
    return Route(tuple(points), source, name)


# --- CSV ------------------------------------------------------------------------------------


def parse_csv(text: str, source: str = "<route>") -> Route:
    """The CSV form (module docstring): header line, then one point a line."""
    reader = csv.reader(text.splitlines(keepends=True), strict=True)
    columns: dict[str, int] | None = None
    points: list[RoutePoint] = []
    try:
        for row in reader:
            line = reader.line_num
            if not row or all(not c.strip() for c in row) or row[0].lstrip().startswith("#"):
                continue
            if columns is None:
                columns = _header(row, f"{source}: line {line}")
                continue
            where = f"{source}: line {line}"
            if len(row) != len(columns):
                raise ConfigError(
                    f"{where}: {len(row)} fields, the header names {len(columns)}"
                )
            name_i, limit_i = columns.get("name"), columns.get("speed_limit_mps")
            road_i = columns.get("on_road")
            points.append(
                make_point(
                    row[columns["lat"]],
                    row[columns["lon"]],
                    where,
                    name=row[name_i] if name_i is not None else None,
                    speed_limit=row[limit_i] if limit_i is not None else None,
                    on_road=row[road_i] if road_i is not None else None,
                )
            )
    except csv.Error as exc:
        raise ConfigError(f"{source}: line {reader.line_num}: not valid CSV: {exc}") from None
    if columns is None:
        raise ConfigError(f"{source}: empty: expected a header line 'lat,lon' and points")
    return _route(points, source)


def _header(row: list[str], where: str) -> dict[str, int]:
    names = [c.strip().lower() for c in row]
    allowed = ", ".join(CSV_COLUMNS)
    for n in names:
        if n not in CSV_COLUMNS:
            shown = ",".join(row)
            raise ConfigError(
                f"{where}: expected a header naming the columns ({allowed}; lat and lon "
                f"required), got {shown[:80]!r}"
            )
    if len(set(names)) != len(names):
        raise ConfigError(f"{where}: a column is named twice in the header")
    if "lat" not in names or "lon" not in names:
        raise ConfigError(f"{where}: the header must name the columns lat and lon")
    return {n: i for i, n in enumerate(names)}


# --- GPX ------------------------------------------------------------------------------------


@dataclass(frozen=True)
class _RawPoint:
    tag: str
    line: int
    lat: str | None
    lon: str | None


def _scan_points(text: str) -> list[_RawPoint]:
    """Line and raw attributes of every ``rtept``/``trkpt`` in document order: gpxpy keeps no
    line numbers, and an error must say which point it is about."""
    found: list[_RawPoint] = []
    parser = xml.parsers.expat.ParserCreate()

    def start(tag: str, attrs: dict[str, str]) -> None:
        local = tag.rsplit(":", 1)[-1]
        if local in ("rtept", "trkpt"):
            found.append(
                _RawPoint(local, parser.CurrentLineNumber, attrs.get("lat"), attrs.get("lon"))
            )

    parser.StartElementHandler = start
    # gpxpy has judged the file already; what was scanned before an error is kept
    with contextlib.suppress(xml.parsers.expat.ExpatError):
        parser.Parse(text, True)
    return found


def parse_gpx(text: str, source: str = "<route>") -> Route:
    """One ``<rte>`` or one ``<trk>`` of a GPX document (module docstring)."""
    try:
        gpx = gpxpy.parse(text)
    except gpxpy.gpx.GPXXMLSyntaxException as exc:
        raise ConfigError(f"{source}: not valid GPX (XML): {exc}") from None
    except gpxpy.gpx.GPXException as exc:
        raise _locate_bad_gpx_value(text, source, exc) from None
    raw = _scan_points(text)
    if gpx.routes and gpx.tracks:
        raise ConfigError(
            f"{source}: holds both a route and a track: a route file holds one of them"
        )
    if len(gpx.routes) > 1 or len(gpx.tracks) > 1:
        n, what = (len(gpx.routes), "routes") if gpx.routes else (len(gpx.tracks), "tracks")
        raise ConfigError(f"{source}: holds {n} {what}: a route file holds one")
    if gpx.routes:
        rte = gpx.routes[0]
        src = list(rte.points)
        tag, label, name = "rtept", "route point", rte.name
    elif gpx.tracks:
        trk = gpx.tracks[0]
        src = [p for s in trk.segments for p in s.points]
        tag, label, name = "trkpt", "track point", trk.name
    else:
        raise ConfigError(f"{source}: no <rte> or <trk>: nothing to drive")
    lines = [r.line for r in raw if r.tag == tag]
    points = []
    for i, p in enumerate(src):
        at = f" (line {lines[i]})" if i < len(lines) else ""
        where = f"{source}: {label} {i + 1}{at}"
        points.append(make_point(p.latitude, p.longitude, where, name=p.name,
                                 on_road=_gpx_on_road(p, where)))
    return _route(points, source, name)


def _gpx_on_road(point: gpxpy.gpx.GPXRoutePoint | gpxpy.gpx.GPXTrackPoint,
                 where: str) -> str | None:
    """The text of the point's ``augv:on_road`` extension, if it has one (at most one)."""
    tag = f"{{{GPX_NAMESPACE}}}on_road"
    found = [e for e in point.extensions if e.tag == tag]
    if len(found) > 1:
        raise ConfigError(f"{where}: on_road is given {len(found)} times: allowed is once")
    if not found:
        return None
    return found[0].text or ""


def _locate_bad_gpx_value(text: str, source: str, exc: Exception) -> ConfigError:
    """gpxpy refused a value without saying where: find the point whose lat/lon it could not
    read, so the message names it."""
    counts = {"rtept": 0, "trkpt": 0}
    for r in _scan_points(text):
        counts[r.tag] += 1
        label = "route point" if r.tag == "rtept" else "track point"
        where = f"{source}: {label} {counts[r.tag]} (line {r.line})"
        try:
            make_point(r.lat, r.lon, where)
        except ConfigError as err:
            return err
    return ConfigError(f"{source}: not a valid GPX file: {exc}")


# --- any form -------------------------------------------------------------------------------


def sniff_format(text: str) -> str:
    """``gpx`` for XML (its first character is ``<``), else ``csv``."""
    return "gpx" if text.lstrip("\ufeff \t\r\n").startswith("<") else "csv"


def parse_route(text: str, source: str = "<route>", fmt: str | None = None) -> Route:
    """Parse route text of the given format (``gpx``/``csv``; None: by its first character)."""
    fmt = fmt or sniff_format(text)
    if fmt == "gpx":
        return parse_gpx(text, source)
    if fmt == "csv":
        return parse_csv(text.lstrip("\ufeff"), source)
    raise ConfigError(f"{source}: route format {fmt!r} is invalid: allowed is one of gpx, csv")


def load_route(path: str | Path, fmt: str | None = None) -> Route:
    """Read a route file; the format is ``fmt``, else the suffix (``.gpx``/``.csv``), else
    sniffed. A missing, unreadable or non-UTF-8 file is a ConfigError naming it."""
    p = Path(path)
    try:
        data = p.read_bytes()
    except FileNotFoundError:
        raise ConfigError(f"{p}: no such file") from None
    except IsADirectoryError:
        raise ConfigError(f"{p}: is a directory, not a route file") from None
    except OSError as exc:
        raise ConfigError(f"{p}: cannot be read: {exc.strerror}") from None
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ConfigError(f"{p}: not UTF-8 text (byte {exc.start}): not a route file") from None
    if fmt is None and p.suffix.lower().lstrip(".") in FORMATS:
        fmt = p.suffix.lower().lstrip(".")
    return parse_route(text, str(p), fmt)


# --- the local frame ------------------------------------------------------------------------


def route_frame(route: Route, cfg: RouteConfig) -> LocalFrame:
    """The tangent plane at the configured origin, else at the route's first point."""
    if cfg.origin_lat_deg is not None and cfg.origin_lon_deg is not None:
        return LocalFrame(cfg.origin_lat_deg, cfg.origin_lon_deg)
    first = route.points[0]
    return LocalFrame(first.lat_deg, first.lon_deg)


@dataclass(frozen=True)
class LocalRoute:
    """A route in a local frame (east, north metres): the polyline the waypoints lie on.

    Consecutive points closer than ``min_point_spacing_m`` are merged into the first of them
    (the last point is kept as the destination instead), so no segment has zero length.
    ``speed_limit_mps[i]`` holds on the segment from point i to point i+1 (NaN: none), and so
    does ``on_road[i]`` (empty: nothing said of any segment)."""

    frame: LocalFrame
    east_m: NDArray[np.float64]
    north_m: NDArray[np.float64]
    names: tuple[str | None, ...]
    speed_limit_mps: NDArray[np.float64]
    source: str = "<route>"
    on_road: tuple[bool | None, ...] = ()

    @property
    def count(self) -> int:
        return len(self.names)

    @property
    def xy(self) -> NDArray[np.float64]:
        """(n, 2) east, north."""
        return np.stack([self.east_m, self.north_m], axis=1)

    def segment_lengths(self) -> NDArray[np.float64]:
        return np.hypot(np.diff(self.east_m), np.diff(self.north_m))

    def length_m(self) -> float:
        return float(self.segment_lengths().sum())

    def leg_on_road(self, i: int) -> bool | None:
        """What the route file says of the segment from point i to point i+1 (None: nothing)."""
        return self.on_road[i] if i < len(self.on_road) else None


def to_local(route: Route, cfg: RouteConfig | None = None) -> LocalRoute:
    """Put ``route`` in its local frame; refuses points beyond ``max_extent_m`` of the origin
    and a route that merges down to fewer than 2 points."""
    cfg = cfg or RouteConfig()
    frame = route_frame(route, cfg)
    lat = np.array([p.lat_deg for p in route.points])
    lon = np.array([p.lon_deg for p in route.points])
    e, n, _ = frame.to_enu(lat, lon)
    far = np.hypot(e, n)
    if np.any(far > cfg.max_extent_m):
        i = int(np.argmax(far > cfg.max_extent_m))
        raise ConfigError(
            f"{route.points[i].where or route.source}: {far[i]:.0f} m from the local frame "
            f"origin: allowed is up to max_extent_m = {cfg.max_extent_m:.0f} m"
        )
    keep = [0]
    for i in range(1, len(route.points)):
        d = math.hypot(e[i] - e[keep[-1]], n[i] - n[keep[-1]])
        if d >= cfg.min_point_spacing_m and d > 0.0:
            keep.append(i)
        elif i == len(route.points) - 1 and len(keep) > 1:
            keep[-1] = i  # the destination is the last point as written
    merged = len(route.points) - len(keep)
    if merged:
        log.info("route_points_merged", source=route.source, merged=merged, kept=len(keep))
    if len(keep) < 2:
        raise ConfigError(
            f"{route.source}: every point is within min_point_spacing_m = "
            f"{cfg.min_point_spacing_m} m of the first: a route needs 2 distinct points"
        )
    pts = [route.points[i] for i in keep]
    limits = np.array(
        [p.speed_limit_mps if p.speed_limit_mps is not None else math.nan for p in pts]
    )
    return LocalRoute(
        frame=frame,
        east_m=np.ascontiguousarray(e[keep]),
        north_m=np.ascontiguousarray(n[keep]),
        names=tuple(p.name for p in pts),
        speed_limit_mps=limits,
        source=route.source,
        on_road=tuple(p.on_road for p in pts),
    )
