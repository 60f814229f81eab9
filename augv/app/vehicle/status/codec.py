"""The status protocol's objects, pure: JSON lines, the ``MAP`` object's encoding and decoding, and
the ``FRAME`` and ``MAP`` objects built from a frame's record (``docs/status.md``).
"""

from __future__ import annotations

import base64
import binascii
import datetime as _dt
import json
import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from augv.core.costmap import CELL_CLASS_NAMES, CellClass, CostMap, cell_classes
from augv.core.errors import InputError
from augv.core.frame import Command, FrameRecord
from augv.core.geodesy import LocalFrame
from augv.core.grid import Grid
from augv.core.protocols.nmea import GpsFix

PROTO_MAJOR = 1


# 1.1: the FRAME's pose.lat/lon, fix.mode/alt_m/satellites; gpsd's WATCH keys, DEVICES, TPV, SKY
PROTO_MINOR = 1


# Every line ends in CR LF, as gpsd's do: the Python gps module takes a report only from a line
# that ends "}\r\n", and a JSON parser reads the CR as whitespace.
EOL = b"\r\n"


# the one table of classes is the core's (augv.core.costmap.CellClass); the MAP's legend is it
MapClass = CellClass
MAP_LEGEND: dict[int, str] = CELL_CLASS_NAMES


def _jsonable(obj: Any) -> Any:
    # numpy scalars and arrays: the frame code may hand them over as they come out of the core
    tolist = getattr(obj, "tolist", None)
    if callable(tolist):
        return tolist()
    raise TypeError(f"{type(obj).__name__} is not JSON serialisable")


def _finite(obj: Any) -> Any:
    """``obj`` with every NaN or infinity replaced by None ("unknown"), numpy values as lists."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, Mapping):
        return {k: _finite(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_finite(v) for v in obj]
    if hasattr(obj, "tolist"):
        return _finite(obj.tolist())
    return obj


def encode(obj: Mapping[str, Any]) -> bytes:
    """One protocol line: compact JSON, ASCII, ending in CR LF (:data:`EOL`). A NaN or infinity
    is not JSON: it is sent as null, as every unknown value is."""
    try:
        text = json.dumps(obj, separators=(",", ":"), allow_nan=False, default=_jsonable)
    except ValueError:
        text = json.dumps(_finite(obj), separators=(",", ":"), allow_nan=False)
    return text.encode("ascii") + EOL


def _cell(value: object, grid_shape: tuple[int, int], what: str) -> list[int]:
    try:
        r, c = (int(v) for v in value)  # type: ignore[attr-defined]
    except (TypeError, ValueError):
        raise InputError(f"MAP: {what} {value!r} is not a (row, col) cell") from None
    if not (0 <= r < grid_shape[0] and 0 <= c < grid_shape[1]):
        raise InputError(f"MAP: {what} ({r}, {c}) is off the {grid_shape[0]}x{grid_shape[1]} grid")
    return [r, c]


def make_map(
    seq: int,
    classes: np.ndarray,
    grid: Grid,
    path: Iterable[Sequence[int]] | np.ndarray = (),
    goal: Sequence[int] | None = None,
    lookahead: Sequence[int] | None = None,
) -> dict[str, Any]:
    """The ``MAP`` object of one frame: ``classes`` (rows x cols, values of :class:`MapClass`,
    row 0 nearest the vehicle, column 0 leftmost), the path cells from start to goal, the goal
    and the look-ahead cell (``None`` when there is none)."""
    arr = np.asarray(classes)
    if arr.shape != grid.shape:
        raise InputError(f"MAP: classes have shape {arr.shape}, the grid is {grid.shape}")
    if arr.dtype.kind not in "iub":
        raise InputError(f"MAP: classes must be integers, got {arr.dtype}")
    if arr.size and (arr.min() < 0 or arr.max() > max(MapClass)):
        raise InputError(
            f"MAP: class values must be 0..{max(MapClass)} (the legend), "
            f"got {int(arr.min())}..{int(arr.max())}"
        )
    data = np.ascontiguousarray(arr, dtype=np.uint8).tobytes()
    pts = np.asarray(path if isinstance(path, np.ndarray) else list(path))
    if pts.size and (pts.ndim != 2 or pts.shape[1] != 2):
        raise InputError(f"MAP: path must be (row, col) cells, got an array of shape {pts.shape}")
    return {
        "class": "MAP",
        "seq": int(seq),
        "rows": grid.rows,
        "cols": grid.cols,
        "resolution_m": grid.resolution_m,
        "x_min_m": grid.x_min_m,
        "y_max_m": grid.y_max_m,
        "legend": {str(k): v for k, v in MAP_LEGEND.items()},
        "classes": base64.b64encode(data).decode("ascii"),
        "path": [_cell(p, grid.shape, "path cell") for p in pts] if pts.size else [],
        "goal": None if goal is None else _cell(goal, grid.shape, "goal"),
        "lookahead": None if lookahead is None else _cell(lookahead, grid.shape, "lookahead"),
    }


@dataclass(frozen=True)
class MapView:
    """A decoded ``MAP``: what the clients draw."""

    seq: int | None
    grid: Grid
    classes: np.ndarray  # (rows, cols) uint8, values of MapClass
    path: np.ndarray  # (N, 2) int: (row, col) from start to goal
    goal: tuple[int, int] | None
    lookahead: tuple[int, int] | None
    legend: dict[int, str]


def decode_map(obj: Mapping[str, Any]) -> MapView:
    """Check and unpack a ``MAP`` object; :class:`InputError` names what is wrong."""
    try:
        rows, cols = int(obj["rows"]), int(obj["cols"])
        grid = Grid(rows, cols, float(obj["resolution_m"]), float(obj["x_min_m"]),
                    float(obj["y_max_m"]))
        data = base64.b64decode(obj["classes"], validate=True)
        legend = {int(k): str(v) for k, v in obj.get("legend", MAP_LEGEND).items()}
        path_raw = obj.get("path") or []
        goal_raw, look_raw = obj.get("goal"), obj.get("lookahead")
        seq = obj.get("seq")
    except KeyError as exc:
        raise InputError(f"MAP: missing key {exc}") from None
    except (TypeError, ValueError, AttributeError, binascii.Error) as exc:
        raise InputError(f"MAP: malformed: {exc}") from None
    if rows < 1 or cols < 1:
        raise InputError(f"MAP: rows and cols must be >= 1, got {rows}x{cols}")
    if len(data) != rows * cols:
        raise InputError(f"MAP: classes hold {len(data)} bytes, rows * cols is {rows * cols}")
    classes = np.frombuffer(data, dtype=np.uint8).reshape(rows, cols)
    path = np.array([_cell(p, grid.shape, "path cell") for p in path_raw], dtype=np.int64)
    goal = None if goal_raw is None else tuple(_cell(goal_raw, grid.shape, "goal"))
    look = None if look_raw is None else tuple(_cell(look_raw, grid.shape, "lookahead"))
    return MapView(
        seq=None if seq is None else int(seq),
        grid=grid,
        classes=classes,
        path=path.reshape(-1, 2),
        goal=goal,  # type: ignore[arg-type]
        lookahead=look,  # type: ignore[arg-type]
        legend=legend,
    )


def classes_from_costmap(cm: CostMap, unknown: np.ndarray | None = None) -> np.ndarray:
    """:class:`MapClass` per cell of a cost map (:func:`augv.core.costmap.cell_classes`)."""
    return cell_classes(cm, unknown)


def _r(v: float | None, nd: int = 3) -> float | None:
    return None if v is None or not math.isfinite(v) else round(v, nd)


def frame_message(
    record: FrameRecord | None,
    command: Command,
    *,
    seq: int,
    time_s: float,
    fix: GpsFix | None,
    timings: Mapping[str, Any] | None = None,
    local_frame: LocalFrame | None = None,
) -> dict[str, Any]:
    """The ``FRAME`` object (docs/status.md) of one frame: its command, pose, fix, waypoint and
    inputs from its record (None: a frame that produced no record, such as one that failed).
    ``local_frame``: the frame the pose is in (the estimator's), which gives the pose's
    latitude and longitude, the position gpsd's clients read in the ``TPV`` made of it."""
    out: dict[str, Any] = {
        "class": "FRAME",
        "seq": seq,
        "time": _r(time_s, 4),
        "utc": _dt.datetime.now(_dt.UTC).isoformat(timespec="milliseconds").replace(
            "+00:00", "Z"),
        "mode": command.mode,
        "stop_reason": command.stop_reason,
        "command": {
            "heading_deg": _r(command.heading_deg, 2), "speed_mps": _r(command.speed_mps, 2),
            "mode": command.mode, "stop_reason": command.stop_reason,
        },
        "pose": None, "fix": None, "waypoint": None, "inputs": {},
        "timings": dict(timings) if timings is not None else None,
    }
    if fix is not None:
        out["fix"] = {
            "valid": fix.valid, "lat": fix.lat, "lon": fix.lon, "hdop": fix.hdop,
            "age_s": _r(time_s - fix.host_time), "mode": fix.mode, "alt_m": _r(fix.alt_m, 1),
            "satellites": fix.satellites,
        }
    if record is None:
        return out
    p = record.pose
    if p is not None and p.initialised:
        out["pose"] = {
            "east_m": _r(p.east_m, 2), "north_m": _r(p.north_m, 2),
            "heading_deg": _r(math.degrees(p.heading_rad), 1) if p.heading_known else None,
            "speed_mps": _r(p.speed_mps, 2), "std_m": _r(p.position_sigma_m, 2),
            "lat": None, "lon": None,
        }
        if local_frame is not None:
            lat, lon, _ = local_frame.to_geodetic(p.east_m, p.north_m)
            out["pose"]["lat"], out["pose"]["lon"] = _r(float(lat), 9), _r(float(lon), 9)
    w = record.waypoint
    if w is not None:
        out["waypoint"] = {"index": w.index, "count": w.count, "name": w.name,
                           "distance_m": _r(w.waypoint_distance_m, 1)}
    out["inputs"] = {
        k: {"health": h.health, "age_s": _r(h.age_s)} for k, h in record.inputs.items()
    }
    return out


def map_message(record: FrameRecord, grid: Grid) -> dict[str, Any]:
    """The ``MAP`` object of one frame record."""
    return make_map(record.seq, classes_from_costmap(record.costmap), grid, path=record.path,
                    goal=record.goal, lookahead=record.lookahead)

def quote(data: bytes | str, limit: int = 60) -> str:
    text = data if isinstance(data, str) else data.decode("utf-8", "replace")
    return repr(text if len(text) <= limit else text[:limit] + "...")
