"""A run recording read back with the ``mcap`` reader, independently of the code that wrote it.

Frames run in a closed loop (tests/frame_world.py: a vehicle, a box on its route, ray-cast
scans, fixes and VCU states from the truth) and the recorder writes what the process would hand
it. The file is then read with the ``mcap`` reader: protobuf messages are decoded by
``mcap-protobuf-support`` from the schemas stored in the file (not by foxglove-sdk, which
encoded them), JSON messages validated against the JSON schemas in the file with ``jsonschema``,
and the geometry checked against the frame record with scipy's rotations."""

from __future__ import annotations

import asyncio
import base64
import dataclasses
import itertools
import json
import math
import threading
import uuid
from collections import Counter
from pathlib import Path
from typing import Any

import can
import jsonschema
import numpy as np
import pytest
from can.interfaces.virtual import VirtualBus
from hypothesis import given
from hypothesis import strategies as st
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory
from scipy.spatial.transform import Rotation

from augv.app.recording import channels as rc
from augv.app.recording.recorder import McapSink, RecorderOptions, RunRecorder, run_metadata
from augv.core.frame import FrameRecord, StopReason, stop_command
from augv.core.grid import Grid
from augv.core.protocols.nmea import GpsFix
from augv.core.protocols.scan import Scan
from augv.core.resources import shipped_path
from augv.core.roads import RoadCentroids
from tests.frame_world import VEHICLE, WHOLE, Loop
from tests.fusion_world import Box, World

FRAMES = 40
DEVICES = {"gps": "nmea", "lasers.front": "lms2xx", "lasers.terrain": "cola-b"}


class Run:
    def __init__(self) -> None:
        self.records: list[FrameRecord] = []
        self.scans: dict[str, list[Scan]] = {"front": [], "terrain": []}
        self.fixes: list[GpsFix] = []


def _record(path: Path, frames: int = FRAMES, road: bool = False) -> Run:
    loop = Loop(World(boxes=[Box(25.0, 26.0, -1.0, 3.0, 1.5)]),
                route=[(0.0, 0.0), (60.0, 0.0), (120.0, 0.0)])
    meta, files = run_metadata(command="test", cfg=WHOLE, config_path=shipped_path("augv.toml"))
    rec = RunRecorder(WHOLE, DEVICES, [McapSink(path, metadata=meta, attachments=files)])
    rec.start()
    run = Run()
    for k in range(frames):
        # a road straight ahead, seen by the camera this frame
        over = {"roads": RoadCentroids(np.array([[4.0, 0.0], [30.0, 0.0]]), loop.t, k)} \
            if road else {}
        inputs = loop.inputs(**over)
        for name, scan in inputs.scans.items():
            assert isinstance(scan, Scan)
            rec.scan(name, scan)
            run.scans[name].append(scan)
        assert inputs.fix is not None
        rec.fix(inputs.fix)
        run.fixes.append(inputs.fix)
        command = loop.frame(**over)
        record = loop.records[-1]
        run.records.append(record)
        rec.frame(k + 1, inputs, record, command, command, tick_s=inputs.now_s, overrun=False,
                  compute_s=0.01)
    rec.close()
    return run


@pytest.fixture(scope="module")
def recorded(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Run]:
    path = tmp_path_factory.mktemp("mcap") / "run.mcap"
    return path, _record(path)


def _all(path: Path) -> tuple[Any, list[Any]]:
    with path.open("rb") as fh:
        reader = make_reader(fh)
        return reader.get_summary(), list(reader.iter_messages(log_time_order=False))


def test_every_channel_with_its_schema_and_the_counts_of_the_run(recorded: Any) -> None:
    path, run = recorded
    summary, messages = _all(path)
    topics = {c.topic: c for c in summary.channels.values()}
    want = {
        "/gps/fix": "foxglove.LocationFix", "/grid/classes": "foxglove.Grid",
        "/grid/cost": "foxglove.Grid", "/tf": "foxglove.FrameTransform",
        "/plan": "foxglove.SceneUpdate", "/lasers/front/scan": "foxglove.LaserScan",
        "/lasers/terrain/scan": "foxglove.LaserScan", "/command": "augv.Command",
        "/inputs": "augv.InputHealth", "/frame": "augv.Frame", "/can": "augv.CanFrame",
        "/session/gps": "augv.DeviceEvent",
    }
    for topic, schema in want.items():
        assert summary.schemas[topics[topic].schema_id].name == schema, topic
    for raw in ("/raw/gps", "/raw/lasers.front", "/raw/lasers.terrain"):
        assert topics[raw].schema_id == 0 and topics[raw].message_encoding == \
            "application/octet-stream"
        assert topics[raw].metadata["family"] == DEVICES[raw.removeprefix("/raw/")]
    n = Counter(summary.channels[m.channel_id].topic for _, _, m in messages)
    assert n["/frame"] == n["/command"] == n["/inputs"] == n["/plan"] == FRAMES
    assert n["/grid/classes"] == n["/grid/cost"] == FRAMES
    assert n["/lasers/front/scan"] == len(run.scans["front"]) == FRAMES
    assert n["/lasers/terrain/scan"] == FRAMES
    assert n["/gps/fix"] == FRAMES
    # the pose once the estimate has a position, and both mounts and the GPS antenna at the
    # first frame and then every second (10 frames)
    with_pose = sum(1 for r in run.records if r.pose is not None and r.pose.initialised)
    assert n["/tf"] == with_pose + 3 * math.ceil(FRAMES / 10)
    # the summary's statistics agree with what is in the file, and chunks are compressed
    assert summary.statistics.message_count == len(messages)
    assert all(ci.compression == "zstd" for ci in summary.chunk_indexes)
    with path.open("rb") as fh:
        reader = make_reader(fh)
        meta = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
        files = {a.name: a.data for a in reader.iter_attachments()}
    assert meta["augv"]["config"] == "config/augv.toml" and "config/augv.toml" in files
    assert meta["augv"]["config_file"] == "config/file/augv.toml"
    assert files["config/file/augv.toml"] == shipped_path("augv.toml").read_bytes()
    assert meta["recorder"]["dropped"] == "0"


def test_protobuf_messages_decode_with_the_schemas_in_the_file(recorded: Any) -> None:
    path, run = recorded
    with path.open("rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        protobuf = [c.topic for c in reader.get_summary().channels.values()
                    if c.message_encoding == "protobuf"]
        decoded = list(reader.iter_decoded_messages(topics=protobuf, log_time_order=False))
    assert {ch.topic for _, ch, _, _ in decoded} == set(protobuf)
    by: dict[str, list[Any]] = {}
    for _, ch, msg, obj in decoded:
        by.setdefault(ch.topic, []).append((msg, obj))
    # scans: every range as decoded (NaN where no return), the first and last angle, the frame
    for (msg, obj), scan in zip(by["/lasers/front/scan"], run.scans["front"], strict=True):
        assert obj.frame_id == "lasers.front"
        assert np.array_equal(np.array(obj.ranges), scan.ranges, equal_nan=True)
        assert obj.start_angle == scan.angles[0] and obj.end_angle == scan.angles[-1]
        assert msg.log_time == round(scan.host_time * 1e9)
        assert obj.timestamp.seconds * 10**9 + obj.timestamp.nanos == msg.log_time
    for (_, obj), fix in zip(by["/gps/fix"], run.fixes, strict=True):
        assert (obj.latitude, obj.longitude) == (fix.lat, fix.lon)
    # the cost map: its cells, and where they are (the Grid's pose turns grid (col, row)
    # offsets into the vehicle frame)
    grid = Grid.from_config(VEHICLE.grid)
    for (_, obj), record in zip(by["/grid/cost"], run.records, strict=True):
        assert obj.frame_id == "vehicle" and obj.column_count == grid.cols
        assert obj.fields[0].name == "cost" and obj.cell_stride == 4
        cells = np.frombuffer(obj.data, dtype="<i4").reshape(-1, obj.column_count)
        assert np.array_equal(cells, record.costmap.cost)
    _, g = by["/grid/cost"][0]
    q = g.pose.orientation
    turn = Rotation.from_quat([q.x, q.y, q.z, q.w])
    origin = np.array([g.pose.position.x, g.pose.position.y, g.pose.position.z])
    for r, c in ((0, 0), (10, 60), (74, 3)):
        local = np.array([(c + 0.5) * g.cell_size.x, (r + 0.5) * g.cell_size.y, 0.0])
        x, y, _ = origin + turn.apply(local)
        # row r is x_min + (r + 0.5) res ahead, column c y_max - (c + 0.5) res to the left
        assert x == pytest.approx(3.0 + (r + 0.5) * 0.2) and y == pytest.approx(
            7.5 - (c + 0.5) * 0.2)
    seen: set[int] = set()
    for (_, obj), record in zip(by["/grid/classes"], run.records, strict=True):
        cells = np.frombuffer(obj.data, np.uint8).reshape(grid.shape)
        assert np.array_equal(cells, _classes(record))
        seen |= set(np.unique(cells).tolist())
    assert {LEGEND["obstacle"], LEGEND["c-space"]} <= seen  # the box, and around it
    # the mounts: the transform's rotation is the mount's Rz(yaw) Ry(pitch) Rx(roll)
    mounts = {o.child_frame_id: o for _, o in by["/tf"] if o.parent_frame_id == "vehicle"}
    for name in ("front", "terrain"):
        t = mounts[f"lasers.{name}"]
        mount = VEHICLE.scanners[name].mount
        r = t.rotation
        assert np.allclose(Rotation.from_quat([r.x, r.y, r.z, r.w]).as_matrix(),
                           mount.rotation(), atol=1e-12)
        assert (t.translation.x, t.translation.y, t.translation.z) == (mount.x_m, mount.y_m,
                                                                      mount.z_m)
    # the GPS antenna, the frame the fixes are in: where the estimator takes it to be
    antennas = [o for _, o in by["/tf"] if o.child_frame_id == "gps"]
    assert len(antennas) == math.ceil(FRAMES / 10)
    assert all(o.parent_frame_id == "vehicle" for o in antennas)
    assert {o.frame_id for _, o in by["/gps/fix"]} == {"gps"}
    # the pose: local -> vehicle at the estimate, turned by its heading
    poses = [o for _, o in by["/tf"] if o.parent_frame_id == "local"]
    estimates = [r.pose for r in run.records if r.pose is not None and r.pose.initialised]
    for o, p in zip(poses, estimates, strict=True):
        assert (o.translation.x, o.translation.y) == (p.east_m, p.north_m)
        yaw = Rotation.from_quat([o.rotation.x, o.rotation.y, o.rotation.z, o.rotation.w])
        assert yaw.as_euler("zyx")[0] == pytest.approx(p.heading_rad, abs=1e-12)
    # the plan: the line strip runs from the first path cell's centre to the last's through
    # every one between (its points are where the path turns); the goal is a sphere there
    for (_, obj), record in zip(by["/plan"], run.records, strict=True):
        ents = {e.id: e for e in obj.entities}
        pts = np.array([(p.x, p.y) for p in ents["path"].lines[0].points])
        want = np.array([(3.0 + (r + 0.5) * 0.2, 7.5 - (c + 0.5) * 0.2) for r, c in record.path])
        if len(want) == 0:
            assert len(pts) == 0
            continue
        assert np.allclose(pts[0], want[0]) and np.allclose(pts[-1], want[-1])
        assert len(pts) <= len(want)
        for q in want:
            assert _distance_to_polyline(q, pts) < 1e-9
        if record.goal is not None:
            s = ents["goal"].spheres[0].pose.position
            assert (s.x, s.y) == pytest.approx(grid.cell_centre(*record.goal))
        assert ents["vehicle"].cubes[0].size.x == VEHICLE.vehicle.length_m


# the class numbers of the status MAP's legend (docs/status.md), written out here
LEGEND = {"cross-country": 0, "road": 1, "trench": 2, "obstacle": 3, "c-space": 4, "unknown": 5}


def _classes(record: FrameRecord) -> np.ndarray:
    """Each cell's class from the frame's cost map, the one that matters most winning."""
    cm = record.costmap
    out = np.full(cm.cost.shape, LEGEND["cross-country"], np.uint8)
    for name, mask in (("road", cm.road), ("trench", cm.trench), ("c-space", cm.cspace),
                       ("obstacle", cm.obstacle)):
        out[mask] = LEGEND[name]
    return out


def test_the_grid_classes_show_the_road_and_are_the_status_maps(tmp_path: Path) -> None:
    """``/grid/classes`` holds the classes the status MAP shows, numbered by its legend: the
    road the camera sees is there (class 1)."""
    from augv.app.vehicle.status.codec import map_message

    path = tmp_path / "road.mcap"
    run = _record(path, frames=8, road=True)
    with path.open("rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        grids = [obj for _, _, _, obj in reader.iter_decoded_messages(topics=["/grid/classes"])]
    assert len(grids) == len(run.records) == 8
    grid = Grid.from_config(VEHICLE.grid)
    seen: set[int] = set()
    for obj, record in zip(grids, run.records, strict=True):
        assert obj.fields[0].name == "class" and obj.cell_stride == 1
        cells = np.frombuffer(obj.data, np.uint8).reshape(-1, obj.column_count)
        assert np.array_equal(cells, _classes(record))
        status = map_message(record, grid)
        assert {v: int(k) for k, v in status["legend"].items()} == LEGEND
        assert base64.b64decode(status["classes"]) == cells.tobytes()
        seen |= set(np.unique(cells).tolist())
    # the road is on the centre line ahead
    assert cells[20, grid.cols // 2] == LEGEND["road"]
    assert LEGEND["road"] in seen


def _distance_to_polyline(q: np.ndarray, pts: np.ndarray) -> float:
    if len(pts) == 1:
        return float(np.hypot(*(q - pts[0])))
    best = math.inf
    for a, b in itertools.pairwise(pts):
        ab = b - a
        u = 0.0 if not ab.any() else float(np.clip(np.dot(q - a, ab) / np.dot(ab, ab), 0, 1))
        best = min(best, float(np.hypot(*(q - (a + u * ab)))))
    return best


def test_json_messages_are_valid_against_their_schemas(recorded: Any) -> None:
    path, run = recorded
    summary, messages = _all(path)
    checked: Counter[str] = Counter()
    for _, _, m in messages:
        ch = summary.channels[m.channel_id]
        if ch.message_encoding != "json":
            continue
        schema = json.loads(summary.schemas[ch.schema_id].data)
        jsonschema.Draft202012Validator.check_schema(schema)
        jsonschema.validate(json.loads(m.data), schema)
        checked[ch.topic] += 1
    assert checked["/frame"] == checked["/command"] == checked["/inputs"] == FRAMES
    frames = [json.loads(m.data) for _, _, m in messages
              if summary.channels[m.channel_id].topic == "/frame"]
    for f, record in zip(frames, run.records, strict=True):
        assert f["step"]["mode"] == record.command.mode
        assert f["step"]["heading_deg"] == record.command.heading_deg  # exactly: shortest repr
        assert f["tick_s"] == record.time_s
    assert any(f["step"]["mode"] == "DRIVE" for f in frames)


class BlockedSink:
    """A sink whose writes wait until released: a writer thread stuck behind a slow disk."""

    def __init__(self) -> None:
        self.release = threading.Event()
        self.written = 0
        self.summary: dict[str, str] = {}

    def open(self, channels: Any) -> None:
        pass

    def write(self, topic: str, log_ns: int, seq: int, data: bytes) -> None:
        self.release.wait()
        self.written += 1

    def close(self, summary: Any) -> None:
        self.summary = dict(summary)


def test_a_stuck_writer_makes_the_recorder_drop_never_wait() -> None:
    sink = BlockedSink()
    rec = RunRecorder(None, {"gps": "nmea"}, [sink], RecorderOptions(queue_items=16))
    rec.start()
    tap = rec.device_tap("gps")
    for k in range(1000):  # with the writer stuck, every call still returns
        tap.chunk(float(k), b"$GPGGA\r\n")
    assert rec.drops["chunk"] >= 1000 - 16 - 1
    sink.release.set()
    rec.close()
    assert sink.written == 1000 - rec.drops["chunk"]
    assert sink.summary["dropped"] == str(rec.drops["chunk"])


angles = st.floats(min_value=-math.pi, max_value=math.pi, allow_nan=False)


@given(angles, angles, angles)
def test_the_quaternion_of_a_mount_is_its_rotation(roll: float, pitch: float, yaw: float) -> None:
    q = rc.quaternion_zyx(roll, pitch, yaw)
    want = Rotation.from_euler("ZYX", [yaw, pitch, roll]).as_matrix()  # intrinsic z, y', x''
    assert np.allclose(Rotation.from_quat(q).as_matrix(), want, atol=1e-12)
    assert math.isclose(sum(v * v for v in q), 1.0, rel_tol=1e-12)


def test_the_attached_configuration_stands_alone_and_loads_back_equal() -> None:
    """A configuration laid over a ``base`` file (the shipped simulation one) is attached as one
    file that needs no other: loaded back, it is the configuration the run had."""
    import tomllib

    from augv.app.config import config_from_table, load_config
    from augv.app.recording.recorder import config_text

    cfg = load_config(shipped_path("augv-sim.toml"))
    table = tomllib.loads(config_text(cfg).decode())
    assert "base" not in table
    again = config_from_table(table, "attachment")
    assert again == cfg
    assert again.can.interface == "udp_multicast"  # the overlay's, not the base's


def test_a_fix_has_its_ellipsoidal_altitude_and_a_covariance_from_its_dops(
        tmp_path: Path) -> None:
    """``/gps/fix`` as Foxglove and ROS read a fix, in the frame ``gps`` of ``/tf``: altitude
    above the WGS84 ellipsoid (mean sea level + the GGA's geoid separation), the ENU covariance
    approximated from HDOP (and VDOP) with the configured receiver CEP at its nominal HDOP,
    known where the receiver sent its standard deviations (GST), unknown where it sent
    neither."""
    est = dataclasses.replace(WHOLE.nav.estimator, antenna_x_m=-1.5, antenna_y_m=0.4)
    cfg = dataclasses.replace(WHOLE, nav=dataclasses.replace(WHOLE.nav, estimator=est))
    base = {"time_us": 0, "date": None, "valid": True, "mode": 3, "lat": 1.3, "lon": 103.8,
            "quality": 1, "satellites": 8}
    fixes = [
        GpsFix(host_time=1.0, alt_m=15.2, geoid_sep_m=4.8, hdop=0.9, vdop=1.6, **base),
        GpsFix(host_time=1.1, alt_m=15.2, hdop=3.0, **base),  # no separation, no VDOP
        GpsFix(host_time=1.2, alt_m=15.2, geoid_sep_m=-5.0, hdop=1.2, std_lat_m=0.8,
               std_lon_m=0.6, std_alt_m=1.9, **base),
        GpsFix(host_time=1.3, **base),  # neither altitude nor DOP
    ]
    path = tmp_path / "fix.mcap"
    rec = RunRecorder(cfg, {"gps": "nmea"}, [McapSink(path)])
    rec.start()
    for fix in fixes:
        rec.fix(fix)
    # a frame (one that failed: no record) publishes the frames of the vehicle's sensors
    rec.frame(1, None, None, None, stop_command(StopReason.STARTUP), tick_s=1.3,
              overrun=False, compute_s=0.0)
    rec.close()
    with path.open("rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        got = [obj for _, _, _, obj in reader.iter_decoded_messages(topics=["/gps/fix"])]
        fh.seek(0)
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        tf = [obj for _, _, _, obj in reader.iter_decoded_messages(topics=["/tf"])]
    assert len(got) == 4 and all(o.frame_id == "gps" for o in got)
    # the frame "gps" is in /tf: the antenna where the estimator takes it, on the ground plane
    (antenna,) = [o for o in tf if o.child_frame_id == "gps"]
    assert antenna.parent_frame_id == "vehicle"
    assert (antenna.translation.x, antenna.translation.y, antenna.translation.z) == (-1.5, 0.4,
                                                                                    0.0)
    r = antenna.rotation
    assert (r.x, r.y, r.z, r.w) == (0.0, 0.0, 0.0, 1.0)
    # the altitude: above the ellipsoid, NaN without the separation
    assert got[0].altitude == pytest.approx(15.2 + 4.8)
    assert math.isnan(got[1].altitude) and math.isnan(got[3].altitude)
    assert got[2].altitude == pytest.approx(10.2)
    meta = {kv.key: kv.value for kv in got[0].metadata}
    assert (meta["alt_msl_m"], meta["geoid_sep_m"]) == ("15.2", "4.8")
    # the covariance, row-major ENU, from the receiver's CEP (1.1774 sigma per axis) at the
    # nominal HDOP: the UERE is what makes HDOP x UERE the horizontal RMS there
    sigma_nominal = est.gps_cep_m / math.sqrt(2 * math.log(2))
    uere = sigma_nominal * math.sqrt(2) / est.nominal_hdop
    approximated, diagonal_known, unknown = 1, 2, 0  # foxglove.LocationFix's enum
    c = np.array(got[0].position_covariance).reshape(3, 3)
    assert got[0].position_covariance_type == approximated
    assert np.allclose(np.diag(c), [(sigma_nominal * 0.9 / est.nominal_hdop) ** 2] * 2
                       + [(1.6 * uere) ** 2])
    assert np.count_nonzero(c - np.diag(np.diag(c))) == 0
    c = np.array(got[1].position_covariance).reshape(3, 3)
    axis = sigma_nominal * 3.0 / est.nominal_hdop
    assert got[1].position_covariance_type == approximated
    assert np.allclose(np.diag(c), [axis**2, axis**2, (2 * axis) ** 2])
    c = np.array(got[2].position_covariance).reshape(3, 3)
    assert got[2].position_covariance_type == diagonal_known
    assert np.allclose(np.diag(c), [0.6**2, 0.8**2, 1.9**2])  # east is the longitude's
    assert got[3].position_covariance_type == unknown


class LateBus(VirtualBus):  # type: ignore[misc]
    """A virtual bus whose received frames python-can stamped ``LAG_S`` before the event loop
    gets them: a loop busy with a frame while VCU_States wait in python-can's queue."""

    LAG_S = 0.3

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        msg, filtered = super()._recv_internal(timeout)
        if msg is not None:
            msg.timestamp -= self.LAG_S
        return msg, filtered


def test_can_log_times_are_when_heard_and_publish_times_the_frames_own(
        run: Any, tmp_path: Path) -> None:
    """A VCU_State received (by python-can) before a NAV_Command was sent but handed to the
    loop after it: in ``/can`` its log time is when the process heard it, so log times never go
    back, and its publish time is its receive time, the one the VCU_State receiver was given
    and the replay gives it again."""
    from augv.app.recording.replay import iter_records
    from augv.core.protocols.can import STATE, CanCodec
    from augv.core.replay import CanFrame
    from drivers.can_bus import CanConfig, open_bus
    from drivers.vehicle_link import VehicleLink

    codec = CanCodec()
    cfg = CanConfig(interface="virtual", channel=f"late-{uuid.uuid4().hex}")
    path = tmp_path / "can.mcap"
    rec = RunRecorder(WHOLE, {}, [McapSink(path)])
    handed: list[float] = []  # the receive times the VCU_State receiver was given

    async def scenario() -> None:
        other = open_bus(cfg)
        try:
            async with VehicleLink(cfg, bus_factory=lambda c: LateBus(channel=c.channel)) as link:
                link.session.frame_tap = rec.can_tap(cfg.channel)
                on_frame = link.vcu.on_frame

                def heard(fid: int, ext: bool, data: bytes, rx_s: float) -> Any:
                    handed.append(rx_s)
                    return on_frame(fid, ext, data, rx_s)

                link.vcu.on_frame = heard  # type: ignore[method-assign]
                await link.wait_open(2.0)
                for k in range(4):
                    link.send_command(stop_command(StopReason.STARTUP))
                    state = codec.encode(STATE, {
                        "DriveMode": "AUTO", "EmergencyStop": "OFF", "Supervision": "TRACKING",
                        "Speed": 0.0, "YawRate": 0.0, "SteeringAngle": 0.0, "CommandEcho": k,
                    }, counter=k, data_id=cfg.state_data_id)
                    other.send(can.Message(arbitration_id=codec.frame_id(STATE), data=state,
                                           is_extended_id=False))
                    async with asyncio.timeout(5.0):
                        while len(handed) <= k:
                            await asyncio.sleep(0.005)
        finally:
            other.shutdown()

    rec.start()
    run(scenario())
    rec.close()
    with path.open("rb") as fh:
        reader = make_reader(fh)
        can_msgs = [(json.loads(m.data), m) for _, ch, m in reader.iter_messages(
            topics=["/can"], log_time_order=False)]
    assert [f["direction"] for f, _ in can_msgs] == ["tx", "rx"] * 4
    logs = [m.log_time for _, m in can_msgs]
    assert logs == sorted(logs)  # in the file's order, log times never go back
    for i, (f, m) in enumerate(can_msgs):
        if f["direction"] == "tx":
            assert m.publish_time == m.log_time  # sent: heard when sent
            continue
        # received before the command before it was sent, heard after
        assert m.publish_time < can_msgs[i - 1][1].log_time <= m.log_time
    rx_publish = [m.publish_time for f, m in can_msgs if f["direction"] == "rx"]
    assert rx_publish == [round(t * 1e9) for t in handed]
    # the replay gives the receiver the frames' own times again
    frames = [r for r in iter_records(path) if isinstance(r, CanFrame)]
    assert [r.t for r in frames if r.direction == "rx"] == handed
