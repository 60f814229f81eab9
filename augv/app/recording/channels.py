"""The channels of a run: topics, schemas, and the messages built for them.

One catalogue serves the MCAP recording and the live Foxglove server alike (docs/recording.md
lists every topic). Three kinds of channel:

- **raw**, for the replay: each device's bytes as it read them (``/raw/gps``,
  ``/raw/lasers.<name>``, ``/raw/roads``), message encoding ``application/octet-stream`` and no
  schema, the log time the host receive time; each device's session events (``/session/<device>``:
  the transport opened, the state changed), every CAN frame received and sent (``/can``);
- **decoded**, in Foxglove's well-known schemas so the app shows them with no set-up: each scan
  as ``foxglove.LaserScan`` in its scanner's frame, the terrain classes and the cost map as
  ``foxglove.Grid`` in the vehicle frame, the fix as ``foxglove.LocationFix``, the pose estimate
  and the scanner mounts as ``foxglove.FrameTransform``, the path, goal, look-ahead point,
  target, command and the vehicle's body as a ``foxglove.SceneUpdate``. They are protobuf, the
  encoding foxglove-sdk's message classes write (``encode()``) and whose schemas
  (``get_schema()``, a ``FileDescriptorSet``) ship with it: compact, and decoded by every MCAP
  tool that knows protobuf;
- **JSON** with a JSON schema: the command, each input's health, and per frame the account a
  replay checks itself against (``/frame``: the tick time, a digest of what the frame was given,
  the command the step returned and the one sent);
- **the truth**, in a simulated run's recording only (:func:`truth_channels`, filled by
  :mod:`augv.app.recording.truth`): the true pose (``/truth/pose``, ``foxglove.PoseInFrame``, and
  ``world`` -> ``truth`` in ``/truth/tf`` with ``world`` -> ``local``), the true footprint
  (``/truth/body``), the scenario's obstacles and trenches once (``/truth/world``) and each
  contact (``/truth/contacts``, JSON).

Frames (``frame_id``): ``local`` (the route's east-north plane), ``vehicle`` (x forward, y left,
origin at the front axle centre), ``lasers.<name>`` (a scanner's mount), ``gps`` (the GPS
antenna) and, in a simulated run, ``world`` (the scenario's plane, x east, y north) and
``truth`` (the true front axle). Times are host monotonic nanoseconds, the clock every receive
time is taken on (a fast run's: simulated seconds).
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from foxglove.messages import (
    ArrowPrimitive,
    Color,
    CubePrimitive,
    FrameTransform,
    Grid,
    KeyValuePair,
    LaserScan,
    LinePrimitive,
    LinePrimitiveLineType,
    LocationFix,
    LocationFixPositionCovarianceType,
    PackedElementField,
    PackedElementFieldNumericType,
    Point3,
    Pose,
    PoseInFrame,
    Quaternion,
    SceneEntity,
    SceneUpdate,
    SpherePrimitive,
    Timestamp,
    Vector2,
    Vector3,
)

from augv.core.config import VehicleConfig
from augv.core.estimator import CEP_PER_SIGMA, EstimatorConfig
from augv.core.frame import Command, FrameRecord
from augv.core.grid import Grid as LocalGrid
from augv.core.mounts import MountPose
from augv.core.protocols.nmea import GpsFix
from augv.core.protocols.scan import Scan
from augv.core.timestamps import to_ns
from augv.world.runlog import Contact
from drivers.recording import RAW_ENCODING, raw_topic, session_topic

LOCAL, VEHICLE, GPS = "local", "vehicle", "gps"
WORLD, TRUTH = "world", "truth"

# topics
GPS_FIX = "/gps/fix"
GRID_CLASSES = "/grid/classes"
GRID_COST = "/grid/cost"
TF = "/tf"
PLAN = "/plan"
COMMAND = "/command"
INPUTS = "/inputs"
FRAME = "/frame"
CAN = "/can"
TRUTH_POSE = "/truth/pose"
TRUTH_TF = "/truth/tf"
TRUTH_BODY = "/truth/body"
TRUTH_WORLD = "/truth/world"
TRUTH_CONTACTS = "/truth/contacts"

Outline = Sequence[tuple[float, float]]  # a polygon's vertices in the world frame


def scan_topic(laser: str) -> str:
    return f"/lasers/{laser}/scan"


def laser_frame(laser: str) -> str:
    return f"lasers.{laser}"


@dataclass(frozen=True)
class ChannelSpec:
    """One channel as MCAP and the Foxglove server describe it."""

    topic: str
    message_encoding: str  # protobuf, json or application/octet-stream
    schema_name: str = ""  # "" : no schema (raw bytes)
    schema_encoding: str = ""  # protobuf, jsonschema or ""
    schema_data: bytes = b""
    metadata: dict[str, str] = field(default_factory=dict)


def _protobuf(topic: str, message: Any) -> ChannelSpec:
    s = message.get_schema()
    return ChannelSpec(topic, "protobuf", s.name, s.encoding, bytes(s.data))


def _json(topic: str, schema: dict[str, Any]) -> ChannelSpec:
    return ChannelSpec(topic, "json", str(schema["title"]), "jsonschema",
                       json.dumps(schema, sort_keys=True).encode())


_NUM = {"type": ["number", "null"]}
_STR = {"type": "string"}
_INT = {"type": "integer"}

SESSION_SCHEMA: dict[str, Any] = {
    "title": "augv.DeviceEvent", "type": "object",
    "description": "A device's session: its transport opened (value: the connect count), "
                   "its state changed (value: the new state), its serial line changed speed "
                   "(value: the rate), its driver gave up on a partial telegram (the line went "
                   "quiet), its driver speaks another CoLa dialect (value: a or b) or something "
                   "failed (value: what)",
    "properties": {"kind": {"enum": ["open", "state", "baud", "expire", "dialect", "error"]},
                   "value": _STR},
    "required": ["kind", "value"], "additionalProperties": False,
}
CAN_SCHEMA: dict[str, Any] = {
    "title": "augv.CanFrame", "type": "object",
    "description": "One CAN frame as the bus session saw it; data in hex",
    "properties": {
        "id": {"type": "integer", "minimum": 0}, "extended": {"type": "boolean"},
        "error": {"type": "boolean"}, "dlc": {"type": "integer", "minimum": 0, "maximum": 64},
        "data": {"type": "string", "pattern": "^([0-9a-f]{2})*$"},
        "direction": {"enum": ["rx", "tx", "tx_refused"]}, "channel": _STR,
    },
    "required": ["id", "extended", "error", "dlc", "data", "direction", "channel"],
    "additionalProperties": False,
}
_COMMAND_PROPS: dict[str, Any] = {
    "mode": {"enum": ["DRIVE", "STOP"]}, "heading_deg": {"type": "number"},
    "speed_mps": {"type": "number"}, "stop_reason": _STR,
}
COMMAND_SCHEMA: dict[str, Any] = {
    "title": "augv.Command", "type": "object",
    "description": "The command put on the bus this frame (heading relative, left positive)",
    "properties": {"seq": _INT, **_COMMAND_PROPS},
    "required": ["seq", "mode", "heading_deg", "speed_mps", "stop_reason"],
    "additionalProperties": False,
}
INPUTS_SCHEMA: dict[str, Any] = {
    "title": "augv.InputHealth", "type": "object",
    "description": "Each input's health this frame: OK, STALE, FAULT or ABSENT",
    "properties": {
        "seq": _INT,
        "inputs": {"type": "object", "additionalProperties": {
            "type": "object",
            "properties": {"health": {"enum": ["OK", "STALE", "FAULT", "ABSENT"]},
                           "age_s": _NUM, "why": _STR},
            "required": ["health", "age_s", "why"], "additionalProperties": False,
        }},
    },
    "required": ["seq", "inputs"], "additionalProperties": False,
}
_NULL_COMMAND = {"oneOf": [{"type": "null"}, {
    "type": "object", "properties": _COMMAND_PROPS,
    "required": list(_COMMAND_PROPS), "additionalProperties": False,
}]}
FRAME_SCHEMA: dict[str, Any] = {
    "title": "augv.Frame", "type": "object",
    "description": "One frame: the tick time, a digest of what the step was given, the command "
                   "it returned (null: it raised) and the one sent, for replays and plots",
    "properties": {
        "seq": _INT, "tick_s": {"type": "number"},
        "inputs": {"type": ["object", "null"], "properties": {
            "now_s": {"type": "number"},
            "scans": {"type": "object",
                      "additionalProperties": {"type": "array", "items": {"type": "number"}}},
            "scan_ranges": {"type": "object", "additionalProperties": {
                "type": "array", "items": {"type": "string", "pattern": "^[0-9a-f]{16}$"}}},
            "fix": {"type": ["object", "null"]}, "vcu_rx_s": _NUM,
            "vcu_counter": {"type": ["integer", "null"]}, "roads_s": _NUM,
            "faults": {"type": "object", "additionalProperties": _STR},
        }, "required": ["now_s", "scans", "scan_ranges", "fix", "vcu_rx_s", "vcu_counter",
                        "roads_s", "faults"]},
        "step": _NULL_COMMAND, "sent": _NULL_COMMAND["oneOf"][1],
        "overrun": {"type": "boolean"}, "compute_s": {"type": "number"},
        "clearance_m": _NUM, "vehicle_speed_mps": _NUM,
        "speed_limits": {"type": "object", "additionalProperties": {"type": "number"}},
    },
    "required": ["seq", "tick_s", "inputs", "step", "sent", "overrun", "compute_s"],
    "additionalProperties": False,
}


CONTACT_SCHEMA: dict[str, Any] = {
    "title": "augv.Contact", "type": "object",
    "description": "The simulated body met an obstacle or a trench too wide to cross: when "
                   "(the run's seconds), where (world frame, the centre of the overlap), what "
                   "(names) and the part of the body; the run ends there",
    "properties": {
        "t_s": {"type": "number"}, "x_m": {"type": "number"}, "y_m": {"type": "number"},
        "what": {"type": "array", "items": _STR},
        "part": {"enum": ["front", "rear", "left side", "right side", "front-left",
                          "front-right", "rear-left", "rear-right"]},
        "vehicle": {"type": "object", "properties": {
            "x_m": {"type": "number"}, "y_m": {"type": "number"}, "yaw_deg": {"type": "number"}},
            "required": ["x_m", "y_m", "yaw_deg"], "additionalProperties": False},
    },
    "required": ["t_s", "x_m", "y_m", "what", "part", "vehicle"], "additionalProperties": False,
}


def run_channels(
    devices: Mapping[str, str],
    *,
    frames: bool = True,
    metadata: Mapping[str, Mapping[str, str]] | None = None,
) -> dict[str, ChannelSpec]:
    """Every channel of a run whose devices are ``devices`` (``gps``, ``lasers.<name>``,
    ``roads`` -> the protocol family of its bytes: ``nmea``, ``lms2xx``, ``cola-a``,
    ``cola-b``, ``roads``; ``""`` unknown), keyed by topic. Without ``frames`` (one device's
    recording) only the raw and session channels; ``metadata`` adds to a raw channel's."""
    specs = [
        _protobuf(GPS_FIX, LocationFix), _protobuf(GRID_CLASSES, Grid), _protobuf(GRID_COST, Grid),
        _protobuf(TF, FrameTransform), _protobuf(PLAN, SceneUpdate),
        _json(COMMAND, COMMAND_SCHEMA), _json(INPUTS, INPUTS_SCHEMA), _json(FRAME, FRAME_SCHEMA),
        _json(CAN, CAN_SCHEMA),
    ] if frames else []
    extra = metadata or {}
    for device, family in sorted(devices.items()):
        specs.append(ChannelSpec(raw_topic(device), RAW_ENCODING, metadata={
            **dict(extra.get(device, {})), "device": device, "family": family}))
        specs.append(_json(session_topic(device), SESSION_SCHEMA))
        if frames and device.startswith("lasers."):
            specs.append(_protobuf(scan_topic(device.removeprefix("lasers.")), LaserScan))
    return {s.topic: s for s in specs}


def truth_channels() -> dict[str, ChannelSpec]:
    """The simulated world's truth channels (a simulated run's recording only)."""
    specs = [_protobuf(TRUTH_POSE, PoseInFrame), _protobuf(TRUTH_TF, FrameTransform),
             _protobuf(TRUTH_BODY, SceneUpdate), _protobuf(TRUTH_WORLD, SceneUpdate),
             _json(TRUTH_CONTACTS, CONTACT_SCHEMA)]
    return {s.topic: s for s in specs}


def fix_channel() -> ChannelSpec:
    return _protobuf(GPS_FIX, LocationFix)


def scan_channel(laser: str) -> ChannelSpec:
    return _protobuf(scan_topic(laser), LaserScan)


# --- messages --------------------------------------------------------------------------------


def timestamp(t_s: float) -> Timestamp:
    sec, nsec = divmod(to_ns(t_s), 1_000_000_000)
    return Timestamp(sec, nsec)


def dumps(obj: Any) -> bytes:
    """JSON with the shortest float repr (it reads back as the same float); NaN and infinities
    become null."""
    try:
        return json.dumps(obj, allow_nan=False, separators=(",", ":")).encode()
    except ValueError:  # a NaN or an infinity somewhere: the rare case pays the walk
        return json.dumps(_finite(obj), allow_nan=False, separators=(",", ":")).encode()


def _finite(obj: Any) -> Any:
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: _finite(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_finite(v) for v in obj]
    return obj


def laser_scan(laser: str, scan: Scan) -> bytes:
    """One scan in its scanner's frame (ranges NaN where a beam has no return)."""
    angles = scan.angles
    n = len(angles)
    return LaserScan(
        timestamp=timestamp(scan.host_time),
        frame_id=laser_frame(laser),
        start_angle=float(angles[0]) if n else 0.0,
        end_angle=float(angles[-1]) if n else 0.0,
        ranges=scan.ranges.tolist(),
        intensities=scan.intensities.tolist() if scan.intensities is not None else None,
    ).encode()


@dataclass(frozen=True)
class FixErrorModel:
    """The receiver's position error as configured (``[estimator] gps_cep_m``, the CEP of a
    fix at ``nominal_hdop``), for the covariance of a fix that carries only its DOPs.

    A DOP scales the user equivalent range error (UERE, one sigma) into a position error:
    horizontal RMS = HDOP x UERE, vertical = VDOP x UERE. The configured CEP (1.1774 sigma per
    axis for a circular Gaussian) at the nominal HDOP gives the UERE; so per axis
    ``sigma_e = sigma_n = CEP / 1.1774 x HDOP / nominal_hdop`` and
    ``sigma_u = VDOP x UERE`` with ``UERE = sqrt(2) x CEP / 1.1774 / nominal_hdop``; without
    VDOP ``sigma_u = 2 sigma_e``, the rule of ROS's nmea_navsat_driver."""

    cep_m: float
    nominal_hdop: float

    @classmethod
    def from_estimator(cls, cfg: EstimatorConfig) -> FixErrorModel:
        return cls(cfg.gps_cep_m, cfg.nominal_hdop)

    @property
    def uere_m(self) -> float:
        return math.sqrt(2.0) * self.cep_m / CEP_PER_SIGMA / self.nominal_hdop

    def covariance(self, fix: GpsFix) -> tuple[list[float], LocationFixPositionCovarianceType]:
        """The fix's ENU position covariance (row-major 3 x 3, m^2) and its kind: the
        receiver's own standard deviations (GST) where it sent all three (diagonal, known),
        else approximated from HDOP (and VDOP) as above, else unknown."""
        def diagonal(e: float, n: float, u: float) -> list[float]:
            return [e * e, 0.0, 0.0, 0.0, n * n, 0.0, 0.0, 0.0, u * u]

        gst = (fix.std_lon_m, fix.std_lat_m, fix.std_alt_m)
        if all(v is not None and math.isfinite(v) and v >= 0.0 for v in gst):
            e, n, u = (float(v) for v in gst)  # type: ignore[arg-type]
            return diagonal(e, n, u), LocationFixPositionCovarianceType.DiagonalKnown
        hdop, vdop = fix.hdop, fix.vdop
        if hdop is None or not (math.isfinite(hdop) and hdop > 0.0):
            return [0.0] * 9, LocationFixPositionCovarianceType.Unknown
        axis = hdop * self.uere_m / math.sqrt(2.0)
        up = vdop * self.uere_m if vdop is not None and math.isfinite(vdop) and vdop > 0.0 \
            else 2.0 * axis
        return diagonal(axis, axis, up), LocationFixPositionCovarianceType.Approximated


DEFAULT_FIX_ERRORS = FixErrorModel.from_estimator(EstimatorConfig())


def location_fix(fix: GpsFix, errors: FixErrorModel | None = None) -> bytes | None:
    """A fix with a position, or None (a receiver cycle without one). Its altitude is above
    the WGS84 ellipsoid, as Foxglove's and ROS's fixes are: the receiver's altitude above mean
    sea level plus its geoid separation (GGA), gpsd's ``altHAE``; NaN where the receiver gave
    either none (metadata ``alt_msl_m`` and ``geoid_sep_m`` keep what it gave). The position's
    covariance is :class:`FixErrorModel`'s (``errors``; the estimator's defaults without one)."""
    if fix.lat is None or fix.lon is None:
        return None
    meta = [KeyValuePair(key=k, value=str(v)) for k, v in (
        ("valid", fix.valid), ("mode", fix.mode), ("quality", fix.quality),
        ("satellites", fix.satellites), ("hdop", fix.hdop), ("vdop", fix.vdop),
        ("alt_msl_m", fix.alt_m), ("geoid_sep_m", fix.geoid_sep_m), ("revision", fix.revision),
    ) if v is not None]
    hae = fix.alt_m + fix.geoid_sep_m if fix.alt_m is not None and fix.geoid_sep_m is not None \
        else math.nan
    cov, kind = (errors or DEFAULT_FIX_ERRORS).covariance(fix)
    return LocationFix(
        timestamp=timestamp(fix.host_time), frame_id=GPS, latitude=fix.lat,
        longitude=fix.lon, altitude=hae, position_covariance=cov,
        position_covariance_type=kind, metadata=meta,
    ).encode()


def quaternion_zyx(roll_rad: float, pitch_rad: float, yaw_rad: float) -> tuple[float, ...]:
    """(x, y, z, w) of ``Rz(yaw) @ Ry(pitch) @ Rx(roll)``."""
    cr, sr = math.cos(roll_rad / 2), math.sin(roll_rad / 2)
    cp, sp = math.cos(pitch_rad / 2), math.sin(pitch_rad / 2)
    cy, sy = math.cos(yaw_rad / 2), math.sin(yaw_rad / 2)
    return (
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
        cr * cp * cy + sr * sp * sy,
    )


def _quat(q: tuple[float, ...]) -> Quaternion:
    return Quaternion(x=q[0], y=q[1], z=q[2], w=q[3])


def mount_transform(laser: str, mount: MountPose, t_s: float) -> bytes:
    """``vehicle`` -> ``lasers.<name>``: where the scanner sits and how it is turned."""
    q = quaternion_zyx(*(math.radians(a) for a in (mount.roll_deg, mount.pitch_deg,
                                                   mount.yaw_deg)))
    return FrameTransform(
        timestamp=timestamp(t_s), parent_frame_id=VEHICLE, child_frame_id=laser_frame(laser),
        translation=Vector3(x=mount.x_m, y=mount.y_m, z=mount.z_m), rotation=_quat(q),
    ).encode()


def antenna_transform(est: EstimatorConfig, t_s: float) -> bytes:
    """``vehicle`` -> ``gps``: the GPS antenna, where the fixes are (``[estimator] antenna_x_m``,
    ``antenna_y_m``; on the ground plane: the navigation is planar and has no antenna height)."""
    return FrameTransform(
        timestamp=timestamp(t_s), parent_frame_id=VEHICLE, child_frame_id=GPS,
        translation=Vector3(x=est.antenna_x_m, y=est.antenna_y_m, z=0.0),
        rotation=_quat((0.0, 0.0, 0.0, 1.0)),
    ).encode()


def pose_transform(record: FrameRecord) -> bytes | None:
    """``local`` -> ``vehicle`` from the pose estimate, once it has a position."""
    p = record.pose
    if p is None or not p.initialised:
        return None
    return FrameTransform(
        timestamp=timestamp(record.time_s), parent_frame_id=LOCAL, child_frame_id=VEHICLE,
        translation=Vector3(x=p.east_m, y=p.north_m, z=0.0),
        rotation=_quat(quaternion_zyx(0.0, 0.0, p.heading_rad)),
    ).encode()


def plane_transform(t_s: float, parent: str, child: str, x_m: float, y_m: float,
                    yaw_rad: float) -> bytes:
    """``parent`` -> ``child``: ``child``'s origin at (x, y) of ``parent``'s plane, turned by
    ``yaw_rad`` about z."""
    return FrameTransform(
        timestamp=timestamp(t_s), parent_frame_id=parent, child_frame_id=child,
        translation=Vector3(x=x_m, y=y_m, z=0.0),
        rotation=_quat(quaternion_zyx(0.0, 0.0, yaw_rad)),
    ).encode()


def pose_in_frame(t_s: float, frame: str, x_m: float, y_m: float, yaw_rad: float) -> bytes:
    return PoseInFrame(timestamp=timestamp(t_s), frame_id=frame,
                       pose=_at(x_m, y_m, 0.0, yaw_rad)).encode()


def _loop(points: Outline, z: float, colour: Color,
          thickness: float = 0.08) -> LinePrimitive:
    return LinePrimitive(type=LinePrimitiveLineType.LineLoop, thickness=thickness,
                         points=[Point3(x=float(x), y=float(y), z=z) for x, y in points],
                         color=colour)


def body_scene(t_s: float, outline: Outline, yaw_rad: float,
               height_m: float = 1.5) -> bytes:
    """The true body in the world frame: its outline on the ground and a box over it."""
    (x0, y0), _, (x2, y2), _ = outline
    box = CubePrimitive(pose=_at((x0 + x2) / 2, (y0 + y2) / 2, height_m / 2, yaw_rad),
                        size=Vector3(x=math.dist(outline[0], outline[1]),
                                     y=math.dist(outline[1], outline[2]), z=height_m),
                        color=_colour(0.2, 0.9, 0.4, 0.35))
    return SceneUpdate(entities=[SceneEntity(
        timestamp=timestamp(t_s), frame_id=WORLD, id="body", cubes=[box],
        lines=[_loop(outline, 0.02, _colour(0.2, 1.0, 0.4), 0.1)])]).encode()


def world_scene(t_s: float, obstacles: Sequence[tuple[str, Outline, float]],
                trenches: Sequence[tuple[str, Outline, float, bool]]) -> bytes:
    """The scenario's obstacles (outline on the ground and at their height, with their
    edges) and trenches (outline on the ground and at their floor; dark blue when too wide to
    cross) in the world frame, one entity each."""
    t = timestamp(t_s)
    entities = []
    for name, outline, height in obstacles:
        grey = _colour(0.85, 0.85, 0.85)
        edges = [Point3(x=float(x), y=float(y), z=z) for x, y in outline for z in (0.0, height)]
        entities.append(SceneEntity(timestamp=t, frame_id=WORLD, id=f"obstacle {name}", lines=[
            _loop(outline, 0.0, grey), _loop(outline, height, grey),
            LinePrimitive(type=LinePrimitiveLineType.LineList, thickness=0.05, points=edges,
                          color=grey)]))
    for name, outline, depth, blocking in trenches:
        blue = _colour(0.1, 0.25, 0.7) if blocking else _colour(0.45, 0.65, 0.95)
        entities.append(SceneEntity(timestamp=t, frame_id=WORLD, id=f"trench {name}", lines=[
            _loop(outline, 0.0, blue), _loop(outline, -depth, blue, 0.05)]))
    return SceneUpdate(entities=entities).encode()


def contact_scene(t_s: float, contact: Contact) -> bytes:
    """A contact's place as a red sphere in the world frame."""
    return SceneUpdate(entities=[SceneEntity(
        timestamp=timestamp(t_s), frame_id=WORLD, id="contact",
        spheres=[SpherePrimitive(pose=_at(contact.x_m, contact.y_m, 0.5),
                                 size=Vector3(x=0.6, y=0.6, z=0.6),
                                 color=_colour(1.0, 0.1, 0.1))])]).encode()


def contact_json(contact: Contact) -> bytes:
    return dumps(contact.as_dict())


# the grid's own axes: its x along the columns (the vehicle's -y), its y along the rows (the
# vehicle's +x): a quarter turn clockwise about z, from the left near corner of cell (0, 0)
_GRID_TURN = _quat((0.0, 0.0, -math.sqrt(0.5), math.sqrt(0.5)))


def grid_message(values: np.ndarray, grid: LocalGrid, name: str, t_s: float) -> bytes:
    """A (rows, cols) uint8 or int32 array of the local grid as a ``foxglove.Grid`` in the
    vehicle frame, one field ``name``."""
    kinds = {np.dtype(np.uint8): PackedElementFieldNumericType.Uint8,
             np.dtype(np.int32): PackedElementFieldNumericType.Int32}
    arr = np.ascontiguousarray(values)
    kind = kinds[arr.dtype]
    size = arr.dtype.itemsize
    res = grid.resolution_m
    return Grid(
        timestamp=timestamp(t_s), frame_id=VEHICLE,
        pose=Pose(position=Vector3(x=grid.x_min_m, y=grid.y_max_m, z=0.0),
                  orientation=_GRID_TURN),
        column_count=grid.cols, cell_size=Vector2(x=res, y=res),
        row_stride=grid.cols * size, cell_stride=size,
        fields=[PackedElementField(name=name, offset=0, type=kind)],
        data=arr.tobytes(),
    ).encode()


def _colour(r: float, g: float, b: float, a: float = 1.0) -> Color:
    return Color(r=r, g=g, b=b, a=a)


def _at(x: float, y: float, z: float = 0.0, yaw: float = 0.0) -> Pose:
    return Pose(position=Vector3(x=x, y=y, z=z), orientation=_quat(quaternion_zyx(0, 0, yaw)))


def scene(record: FrameRecord, grid: LocalGrid, vehicle: VehicleConfig) -> bytes:
    """The frame's plan in the vehicle frame: the path, goal, look-ahead point, target, the
    commanded heading and speed, and the vehicle's body behind its front axle."""
    t = timestamp(record.time_s)

    def entity(eid: str, **prims: Any) -> SceneEntity:
        return SceneEntity(timestamp=t, frame_id=VEHICLE, id=eid, **prims)

    entities = [entity("vehicle", cubes=[CubePrimitive(
        pose=_at(-vehicle.length_m / 2, 0.0, 0.75),
        size=Vector3(x=vehicle.length_m, y=vehicle.width_m, z=1.5),
        color=_colour(0.6, 0.6, 0.65, 0.5))])]
    pts = grid.cells_to_metres(path_vertices(record.path)) if len(record.path) else []
    entities.append(entity("path", lines=[LinePrimitive(
        type=LinePrimitiveLineType.LineStrip, thickness=0.12,
        points=[Point3(x=float(x), y=float(y), z=0.05) for x, y in pts],
        color=_colour(0.1, 0.8, 0.2))]))
    for eid, cell, rgb in (("goal", record.goal, (0.9, 0.1, 0.1)),
                           ("lookahead", record.lookahead, (1.0, 0.8, 0.0))):
        spheres = []
        if cell is not None:
            x, y = grid.cell_centre(*cell)
            spheres.append(SpherePrimitive(pose=_at(x, y, 0.2), size=Vector3(x=0.4, y=0.4, z=0.4),
                                           color=_colour(*rgb)))
        entities.append(entity(eid, spheres=spheres))
    tx, ty = record.target_xy
    entities.append(entity("target", arrows=[ArrowPrimitive(
        pose=_at(0.0, 0.0, 0.1, math.atan2(ty, tx)), shaft_length=max(0.1, math.hypot(tx, ty)),
        shaft_diameter=0.05, head_length=0.4, head_diameter=0.25,
        color=_colour(0.3, 0.5, 1.0, 0.6))]))
    c = record.command
    entities.append(entity("command", arrows=[ArrowPrimitive(
        pose=_at(0.0, 0.0, 0.3, math.radians(c.heading_deg)),
        shaft_length=1.0 + 2.0 * c.speed_mps, shaft_diameter=0.15, head_length=0.6,
        head_diameter=0.4,
        color=_colour(0.1, 0.9, 0.1) if c.mode == "DRIVE" else _colour(0.9, 0.1, 0.1))]))
    return SceneUpdate(entities=entities).encode()


def path_vertices(path: np.ndarray) -> np.ndarray:
    """The cells of an (N, 2) path where it turns, and its ends: the same line strip with a
    point per straight run instead of per cell."""
    if len(path) <= 2:
        return path
    step = np.diff(path, axis=0)
    turns = np.any(step[1:] != step[:-1], axis=1)
    keep = np.concatenate(([True], turns, [True]))
    return path[keep]


def command_fields(c: Command) -> dict[str, Any]:
    return {"mode": c.mode, "heading_deg": c.heading_deg, "speed_mps": c.speed_mps,
            "stop_reason": c.stop_reason}


def command_json(seq: int, c: Command) -> bytes:
    return dumps({"seq": seq, **command_fields(c)})


def inputs_json(seq: int, record: FrameRecord) -> bytes:
    return dumps({"seq": seq, "inputs": {
        k: {"health": h.health, "age_s": h.age_s, "why": h.why}
        for k, h in sorted(record.inputs.items())
    }})


def path_clearance_m(record: FrameRecord) -> float | None:
    """The least distance from the path to the C-space, as the clearance band measures it
    (capped at the band's width: farther is not measured); None without a band or a path."""
    cm = record.costmap
    if cm.clearance_m is None or len(record.path) == 0:
        return None
    d = float(cm.clearance_m[record.path[:, 0], record.path[:, 1]].min())
    return min(d, cm.clearance_reach_m)


def session_json(kind: str, value: str) -> bytes:
    return dumps({"kind": kind, "value": value})


def can_json(arbitration_id: int, extended: bool, error: bool, data: bytes, direction: str,
             channel: str) -> bytes:
    # formatted by hand: 50 to 100 of these a second, and every field is a plain value
    return (
        f'{{"id":{arbitration_id},"extended":{"true" if extended else "false"},'
        f'"error":{"true" if error else "false"},"dlc":{len(data)},"data":"{data.hex()}",'
        f'"direction":{json.dumps(direction)},"channel":{json.dumps(channel)}}}'
    ).encode()
