"""Road centroids from the road-detection module (paper §2.3): datagram parsing and ego-motion.

The road-detection module finds the road's centre line in its camera image and sends it to the
navigation process as one JSON datagram per image (the format is in ``docs/road-centroids.md``).
:func:`parse_road_centroids` turns the bytes into :class:`RoadCentroids` or a
:class:`RoadRejection` with the reason, and never raises. The centroids are points in the vehicle
frame *at the time the image was taken*; by the frame that uses them the vehicle has moved on, so
:func:`roads_in_vehicle_frame` carries them into the vehicle frame of the frame time with the same
dead reckoning as the laser memory (the fusion state's pose history), and leaves out centroids
older than ``max_age_s``.
"""

from __future__ import annotations

import enum
import json
import math
from dataclasses import dataclass, field

import numpy as np

from augv.core.config import spec
from augv.core.odometry import PoseHistory

MESSAGE_TYPE = "road_centroids"
VERSION = 1
MAX_DATAGRAM_BYTES = 8192
MAX_POINTS = 256
MAX_COORDINATE_M = 200.0
MAX_LATENCY_S = 5.0
_KEYS = frozenset({"type", "version", "seq", "latency_s", "points_m"})


@dataclass(frozen=True)
class RoadConfig:
    """The ``[roads]`` section."""

    max_age_s: float = field(
        default=0.5, metadata=spec(min=0.0, max=10.0, doc="older centroids are left out")
    )


@dataclass(frozen=True, eq=False)
class RoadCentroids:
    """One polyline of road-centre points, near to far, in the vehicle frame at ``time_s``."""

    points_m: np.ndarray  # (N, 2) float64 x forward, y left; N = 0: no road in the image
    time_s: float  # when the image was taken, in the receiver's host_time base
    seq: int


@dataclass(frozen=True)
class RoadRejection:
    """A datagram that was refused, and why (fit for a log event)."""

    reason: str


def _number(value: object) -> float | None:
    # bool is an int in Python but not a number on this wire
    if isinstance(value, bool) or not isinstance(value, int | float):
        return None
    v = float(value)
    return v if math.isfinite(v) else None


def _no_duplicates(pairs: list[tuple[str, object]]) -> dict[str, object]:
    out: dict[str, object] = {}
    for key, value in pairs:
        if key in out:
            raise ValueError(f"duplicate key {key!r}")
        out[key] = value
    return out


def _no_constants(name: str) -> object:
    raise ValueError(f"{name} is not a number")


def parse_road_centroids(data: bytes, received_s: float) -> RoadCentroids | RoadRejection:
    """Parse one datagram received at ``received_s`` (host time base); never raises.

    The image time is ``received_s - latency_s``: the sender measures, with its own clock, the
    time from the exposure to the send, so no clock is shared between the two computers (the
    datagram's time on the network, well under a millisecond on the vehicle's LAN, is neglected).
    """
    if not isinstance(data, bytes | bytearray | memoryview):
        return RoadRejection(f"not bytes: {type(data).__name__}")
    raw = bytes(data)
    if len(raw) > MAX_DATAGRAM_BYTES:
        return RoadRejection(f"{len(raw)} bytes, more than {MAX_DATAGRAM_BYTES}")
    if not (isinstance(received_s, int | float) and math.isfinite(received_s)):
        return RoadRejection(f"receive time {received_s!r} is not finite")
    try:
        text = raw.decode("utf-8")
        msg = json.loads(text, object_pairs_hook=_no_duplicates, parse_constant=_no_constants)
    except UnicodeDecodeError:
        return RoadRejection("not UTF-8")
    except (ValueError, RecursionError) as exc:
        return RoadRejection(f"not JSON: {exc}"[:200])
    if not isinstance(msg, dict):
        return RoadRejection(f"not a JSON object but {type(msg).__name__}")
    unknown = sorted(set(msg) - _KEYS)
    if unknown:
        return RoadRejection(f"unknown key {unknown[0]!r}"[:200])
    missing = sorted(_KEYS - set(msg))
    if missing:
        return RoadRejection(f"missing key {missing[0]!r}")
    if msg["type"] != MESSAGE_TYPE:
        return RoadRejection(f"type {msg['type']!r}, not {MESSAGE_TYPE!r}"[:200])
    if isinstance(msg["version"], bool) or msg["version"] != VERSION:
        return RoadRejection(f"version {msg['version']!r}, not {VERSION}"[:200])
    seq = msg["seq"]
    if isinstance(seq, bool) or not isinstance(seq, int) or not 0 <= seq < 2**32:
        return RoadRejection(f"seq {seq!r} is not an integer 0..2**32-1"[:200])
    latency = _number(msg["latency_s"])
    if latency is None or not 0.0 <= latency <= MAX_LATENCY_S:
        return RoadRejection(f"latency_s {msg['latency_s']!r} is not 0..{MAX_LATENCY_S}"[:200])
    points = msg["points_m"]
    if not isinstance(points, list):
        return RoadRejection("points_m is not an array")
    if len(points) > MAX_POINTS:
        return RoadRejection(f"{len(points)} points, more than {MAX_POINTS}")
    out = np.empty((len(points), 2), dtype=np.float64)
    for i, p in enumerate(points):
        if not isinstance(p, list) or len(p) != 2:
            return RoadRejection(f"points_m[{i}] is not an [x, y] pair")
        x, y = _number(p[0]), _number(p[1])
        if x is None or y is None or abs(x) > MAX_COORDINATE_M or abs(y) > MAX_COORDINATE_M:
            return RoadRejection(
                f"points_m[{i}] = {p!r} is not two numbers within ±{MAX_COORDINATE_M} m"[:200]
            )
        out[i] = (x, y)
    return RoadCentroids(points_m=out, time_s=float(received_s) - latency, seq=seq)


class RoadStatus(enum.StrEnum):
    USED = "used"
    NONE = "none"  # no centroids given
    STALE = "stale"  # older than max_age_s
    FUTURE = "future"  # taken after the frame time
    NO_POSE = "no_pose"  # the fusion state has no pose yet


@dataclass(frozen=True)
class RoadReport:
    status: RoadStatus
    age_s: float = math.nan
    points: int = 0
    seq: int | None = None


def roads_in_vehicle_frame(
    poses: PoseHistory, centroids: RoadCentroids | None, cfg: RoadConfig
) -> tuple[tuple[np.ndarray, ...], RoadReport]:
    """The road polylines for the cost map (``build_cost_map(roads=...)``) in the vehicle frame
    of the newest pose in ``poses`` (the fusion state's ``poses`` after this frame's update).

    Rule: a point ``p`` seen at time ``t`` with the vehicle at pose ``A`` (the pose history at
    ``t``) lies at ``A ⊕ p`` in the odometry frame, hence at ``B⁻¹ ⊕ A ⊕ p`` in the frame of the
    newest pose ``B``. Centroids older than ``max_age_s`` are left out (and reported); an empty
    polyline (no road seen) gives no polyline. The fusion keeps ``pose_history_s`` of poses (2 s
    by default, more than the 0.5 s ``max_age_s``); before its oldest pose the oldest motion is
    extended backwards.
    """
    latest = poses.latest
    if centroids is None:
        return (), RoadReport(RoadStatus.NONE)
    seq, n = centroids.seq, int(centroids.points_m.shape[0])
    if latest is None:
        return (), RoadReport(RoadStatus.NO_POSE, points=n, seq=seq)
    age = latest.time_s - centroids.time_s
    if not age >= 0.0:  # also NaN
        return (), RoadReport(RoadStatus.FUTURE, age, n, seq)
    if age > cfg.max_age_s:
        return (), RoadReport(RoadStatus.STALE, age, n, seq)
    seen_from = poses.pose_at(centroids.time_s)
    if seen_from is None:  # cannot happen for a finite time no later than the newest pose
        return (), RoadReport(RoadStatus.FUTURE, age, n, seq)
    if n == 0:
        return (), RoadReport(RoadStatus.USED, age, 0, seq)
    now = latest.pose.to_vehicle(seen_from.to_odometry(centroids.points_m))
    return (now,), RoadReport(RoadStatus.USED, age, n, seq)
