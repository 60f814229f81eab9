"""gpsd's clients on the status socket: gpsd's WATCH keys, DEVICES, the TPV and SKY reports of
the navigation estimate, checked first on the wire and then with gpsd's own clients (gpspipe,
cgps and the Python gps module, through a socat bridge) reading a running server fed FRAMEs
made from real frame records."""

from __future__ import annotations

import asyncio
import contextlib
import json
import math
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from augv.app.vehicle.status import gpsd
from augv.app.vehicle.status.codec import frame_message
from augv.app.vehicle.status.server import StatusServer
from augv.core.frame import FrameRecord
from drivers.transport import TransportConfig
from tests import gpsd_clients as clients
from tests.frame_world import FRAME as LOCAL
from tests.frame_world import Loop
from tests.fusion_world import World
from tests.status_fakes import frame, serving
from tests.terminal import Tmux
from tests.test_status_server import Peer, sock_path

RECEIVER = gpsd.Device("/dev/ttyUSB0", "NMEA0183", bps=9600)
PATHS = [RECEIVER.path, gpsd.ESTIMATE_PATH]


# --- real frames -------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def real() -> tuple[list[FrameRecord], list[dict[str, Any]]]:
    """Frames of the real frame step on a straight drive east, as the process publishes them
    (the pose's frame the estimator's), from the first frame with a pose on."""
    loop = Loop(World(boxes=[]), route=[(0.0, 0.0), (60.0, 0.0), (120.0, 0.0)])
    records, frames = [], []
    for k in range(50):  # the heading is known once the vehicle moves: from about frame 22
        loop.frame()
        record = loop.records[-1]
        fix = loop.inputs().fix
        assert loop.state.estimator is not None
        f = frame_message(record, record.command, seq=k + 1, time_s=record.time_s, fix=fix,
                          local_frame=loop.state.estimator.frame)
        f.pop("class")
        if record.pose is not None and record.pose.initialised and record.pose.heading_known:
            records.append(record)
            frames.append(f)
    assert len(frames) >= 20
    return records, frames


def expected_position(record: FrameRecord) -> tuple[float, float]:
    assert record.pose is not None
    lat, lon, _ = LOCAL.to_geodetic(record.pose.east_m, record.pose.north_m)
    return round(float(lat), 9), round(float(lon), 9)


# --- the pure part -----------------------------------------------------------------------------


def test_watch_policies_as_gpsd_keeps_them() -> None:
    start = gpsd.WatchPolicy()
    # augv's own WATCH: FRAMEs, as before
    augv = gpsd.apply_watch(start, {"enable": True}, PATHS)
    assert augv == gpsd.WatchPolicy(enable=True) and not augv.gpsd
    assert gpsd.watch_echo(augv) == {"class": "WATCH", "enable": True}
    # what gpspipe -w and the Python client send
    g = gpsd.apply_watch(start, {"enable": True, "json": True}, PATHS)
    assert g.gpsd and g.enable and g.json
    assert gpsd.watch_echo(g) == {"class": "WATCH", "enable": True, "json": True, "nmea": False,
                                  "raw": 0, "scaled": False, "timing": False, "split24": False,
                                  "pps": False}
    # what cannot be served is accepted and echoed as off; scaled and split24 as set
    every = gpsd.apply_watch(start, {"class": "WATCH", "enable": True, "json": True,
                                     "nmea": True, "raw": 2, "scaled": True, "split24": True,
                                     "pps": True, "timing": True, "remote": "x",
                                     "device": gpsd.ESTIMATE_PATH}, PATHS)
    echo = gpsd.watch_echo(every)
    assert echo["nmea"] is False and echo["raw"] == 0 and echo["pps"] is False
    assert echo["timing"] is False and echo["scaled"] is True and echo["split24"] is True
    assert echo["device"] == gpsd.ESTIMATE_PATH
    # gpsd's defaults: enable true unless given; json kept once set; the device as given
    assert gpsd.apply_watch(g, {"device": RECEIVER.path}, PATHS) == gpsd.WatchPolicy(
        enable=True, gpsd=True, json=True, device=RECEIVER.path)
    off = gpsd.apply_watch(g, {"enable": False}, PATHS)
    assert not off.enable and off.gpsd and off.json  # a gpsd watch for the connection
    assert gpsd.watch_echo(off)["enable"] is False and "nmea" in gpsd.watch_echo(off)
    assert gpsd.apply_watch(off, {}, PATHS) == off  # ?WATCH={} changes nothing
    # the Python client's "disable": json false stops the reports
    assert not gpsd.apply_watch(g, {"enable": False, "json": False}, PATHS).wants("augv:estimate")


@pytest.mark.parametrize(
    ("settings", "needle"),
    [
        ({"enable": True, "frames": True}, "unknown key 'frames': allowed keys are enable"),
        ({"json": "yes"}, "'json' must be true or false"),
        ({"raw": True}, "'raw' must be 0, 1 or 2"),
        ({"device": 3}, "'device' must be a string"),
        ({"class": "POLL"}, "'class' must be \"WATCH\""),
        ({"json": True, "device": "/dev/ttyS9"}, "no such device as '/dev/ttyS9'"),
    ],
)
def test_bad_watch_settings_are_named(settings: dict[str, Any], needle: str) -> None:
    with pytest.raises(gpsd.WatchError) as err:
        gpsd.apply_watch(gpsd.WatchPolicy(), settings, PATHS)
    assert needle in str(err.value)
    if "unknown key" in needle:  # the error names every key allowed
        for key in gpsd.GPSD_WATCH_KEYS:
            assert key in str(err.value)


def test_the_tpv_of_a_real_frame_is_the_estimate(real: Any) -> None:
    records, frames = real
    record, f = records[-1], frames[-1]
    tpv = gpsd.tpv(f)
    assert list(tpv)[:5] == ["class", "device", "status", "mode", "time"]  # gpsd's order
    assert tpv["class"] == "TPV" and tpv["device"] == "augv:estimate"
    assert tpv["status"] == gpsd.STATUS_GNSSDR and tpv["mode"] == 3  # the fix has an altitude
    assert tpv["time"] == f["utc"] and tpv["time"].endswith("Z")
    assert (tpv["lat"], tpv["lon"]) == expected_position(record)
    assert tpv["alt"] == tpv["altMSL"] == 15.0
    pose = record.pose
    assert pose is not None
    # driving east: heading 0 counter-clockwise from east is a track of 90 clockwise from north
    assert abs(tpv["track"] - (90.0 - math.degrees(pose.heading_rad)) % 360.0) < 0.06
    assert 80.0 < tpv["track"] < 100.0
    assert tpv["speed"] == round(pose.speed_mps, 2)
    assert tpv["epx"] == tpv["epy"] == round(pose.position_sigma_m, 2)
    assert tpv["eph"] == pytest.approx(math.sqrt(2) * tpv["epx"], abs=0.01)
    # without the receiver's altitude: a 2-D fix; without a valid fix: dead reckoning
    no_alt = {**f, "fix": {**f["fix"], "alt_m": None}}
    assert gpsd.tpv(no_alt)["mode"] == 2 and "alt" not in gpsd.tpv(no_alt)
    invalid = {**f, "fix": {**f["fix"], "valid": False}}
    assert gpsd.tpv(invalid)["status"] == gpsd.STATUS_DR and gpsd.tpv(invalid)["mode"] == 2
    # before the estimate has a position: mode 1 and nothing else but the time
    assert gpsd.tpv({**f, "pose": None}) == {"class": "TPV", "device": "augv:estimate",
                                             "mode": 1, "time": f["utc"]}


def test_sky_is_the_receivers_where_it_told(real: Any) -> None:
    f = real[1][-1]
    assert gpsd.sky(f, RECEIVER.path) == {"class": "SKY", "device": "/dev/ttyUSB0",
                                          "hdop": 1.0, "uSat": 9}
    assert gpsd.sky({**f, "fix": None}, RECEIVER.path) is None
    bare = {**f, "fix": {**f["fix"], "hdop": None, "satellites": None}}
    assert gpsd.sky(bare, RECEIVER.path) is None


def test_devices_as_gpsd_lists_them() -> None:
    tcp = gpsd.receiver_device(TransportConfig(kind="tcp", host="10.0.0.5", tcp_port=4001))
    assert tcp.path == "tcp://10.0.0.5:4001" and tcp.bps is None
    obj = gpsd.devices_object([RECEIVER, gpsd.estimate_device(0.1)])
    assert obj == {"class": "DEVICES", "devices": [
        {"class": "DEVICE", "path": "/dev/ttyUSB0", "driver": "NMEA0183", "flags": 1,
         "native": 0, "bps": 9600, "parity": "N", "stopbits": 1},
        {"class": "DEVICE", "path": "augv:estimate", "driver": "augv",
         "subtype": "navigation estimate", "flags": 1, "cycle": 0.1}]}


# --- on the wire -------------------------------------------------------------------------------


def test_a_gpsd_watch_on_the_wire(tmp_path: Path, run: Any, real: Any) -> None:
    frames = real[1]

    async def body() -> None:
        async with StatusServer(sock_path(tmp_path)) as server:
            server.set_devices(RECEIVER, 0.1)
            peer = await Peer.connect(server.path)
            version = await line(peer)
            assert version.endswith(b"\r\n")  # gpsd's line end, which the gps module needs
            await peer.send(b'?WATCH={"enable":true,"json":true};\n')
            devices, watch = await peer.obj(), await peer.obj()
            assert devices["class"] == "DEVICES" and len(devices["devices"]) == 2
            assert watch["class"] == "WATCH" and watch["json"] is True
            server.publish(frames[0])
            tpv_line = await line(peer)
            assert tpv_line.endswith(b"\r\n")
            tpv, sky = json.loads(tpv_line), await peer.obj()
            assert tpv == gpsd.tpv(frames[0]) and sky == gpsd.sky(frames[0], RECEIVER.path)
            # one device only: the estimate's TPV, no SKY
            await peer.send(b'?WATCH={"enable":true,"json":true,"device":"augv:estimate"};')
            seen, watch = await peer.until("WATCH")
            assert watch["device"] == "augv:estimate"
            server.publish(frames[1])
            server.publish(frames[2])
            assert [(await peer.obj())["class"] for _ in range(2)] == ["TPV", "TPV"]
            # ?DEVICES; on its own; then the end of the watch: nothing after its echo
            await peer.send(b"?DEVICES;")
            assert await peer.obj() == devices
            await peer.send(b'?WATCH={"enable":false};?POLL;')
            seen, _ = await peer.until("WATCH")
            server.publish(frames[3])
            await peer.send(b"?VERSION;")
            seen, _ = await peer.until("VERSION")
            assert [o["class"] for o in seen] == ["POLL"]  # no TPV after the echo
            # augv's WATCH on another connection: FRAMEs, no TPV
            other = await Peer.connect(server.path)
            await other.obj()
            await other.send(b'?WATCH={"enable":true};')
            assert await other.obj() == {"class": "WATCH", "enable": True}
            server.publish(frames[4])
            got = await other.obj()
            assert got["class"] == "FRAME" and got["seq"] == frames[4]["seq"]
            await other.close()
            await peer.close()

    run(body())


def test_a_frame_no_tpv_can_be_made_of_is_skipped_not_raised(
    tmp_path: Path, run: Any, real: Any
) -> None:
    good = real[1][0]
    bad = {**good, "pose": {**good["pose"], "heading_deg": "north"}}  # a bug upstream

    async def body() -> None:
        async with StatusServer(sock_path(tmp_path)) as server:
            peer = await Peer.connect(server.path)
            await peer.obj()
            await peer.send(b'?WATCH={"enable":true,"json":true};')
            await peer.until("WATCH")
            assert server.publish(bad) is None  # nothing raised into the frame loop
            server.publish(good)
            tpv = await peer.obj()
            assert tpv == gpsd.tpv(good)  # the good frame's; none of the bad one's
            await peer.send(b"?VERSION;")
            seen, _ = await peer.until("VERSION")
            assert seen == [] and server.stats()["reports_unencodable"] == 1
            await peer.close()

    run(body())


async def line(peer: Peer) -> bytes:
    """The next line as it came, its line end included."""
    return await asyncio.wait_for(peer.reader.readline(), 10.0)


def test_the_fake_frame_gives_a_tpv_too() -> None:
    # the status and watch tests' FRAME carries what a TPV needs, like a real one
    tpv = gpsd.tpv(frame(1))
    assert tpv["mode"] == 3 and tpv["lat"] == 1.299959304 and tpv["track"] == 3.0


# --- gpsd's own clients ------------------------------------------------------------------------


def _skip_unless(*tools: str) -> None:
    why = clients.missing(*tools)
    if why:
        pytest.skip(why)


@contextlib.contextmanager
def bridged(tmp_path: Path, frames: list[dict[str, Any]], period_s: float = 0.05) -> Iterator[int]:
    """A server publishing ``frames`` over and over, and the TCP port of a socat bridge to it."""
    with serving(sock_path(tmp_path), frames=frames, receiver=RECEIVER, with_map=False,
                 period_s=period_s) as srv, clients.tcp_bridge(srv.path) as port:
        yield port


def test_gpspipe_reads_tpvs_through_a_socat_bridge(tmp_path: Path, real: Any) -> None:
    _skip_unless("gpspipe", "socat")
    records, frames = real
    want = {expected_position(r) for r in records}
    with bridged(tmp_path, frames) as port:
        lines = clients.gpspipe(port, 10)
    assert len(lines) == 10
    assert [o["class"] for o in lines[:3]] == ["VERSION", "DEVICES", "WATCH"]
    tpvs = [o for o in lines if o["class"] == "TPV"]
    skys = [o for o in lines if o["class"] == "SKY"]
    assert len(tpvs) >= 3 and skys and {o["class"] for o in lines[3:]} == {"TPV", "SKY"}
    for t in tpvs:
        assert t["device"] == "augv:estimate" and t["mode"] == 3
        assert (t["lat"], t["lon"]) in want
    assert all(s["uSat"] == 9 and s["device"] == "/dev/ttyUSB0" for s in skys)


def test_the_python_gps_module_reads_the_estimate(tmp_path: Path, real: Any) -> None:
    _skip_unless("gps", "socat")
    records, frames = real
    want = {expected_position(r) for r in records}
    with bridged(tmp_path, frames) as port:
        got = clients.python_gps(port, 5)
    tpvs = [g for g in got if "mode" in g]
    assert len(tpvs) == 5 and any(g.get("class") == "SKY" and g["hdop"] == 1.0 for g in got)
    for t in tpvs:
        assert t["device"] == "augv:estimate" and t["mode"] == 3 and t["status"] == 6
        assert (t["lat"], t["lon"]) in want
        assert 80.0 < t["track"] < 100.0 and t["epx"] > 0
        # and it is where the receiver said the vehicle is, within the estimate's error
        assert abs(t["lat"] - LOCAL.origin_lat_deg) < 1e-3


def test_cgps_shows_the_estimate(tmp_path: Path, real: Any, tmux: Tmux) -> None:
    _skip_unless("cgps", "socat", "tmux")
    records, frames = real
    shown = {clients.cgps_latitude(expected_position(r)[0]) for r in records}
    with bridged(tmp_path, frames, period_s=0.1) as port:
        clients.cgps(tmux, port)
        screen = "\n".join(tmux.wait_for(
            "cgps to show a 3-D fix and a latitude of the estimate",
            lambda lines: "3D GNSSDR FIX" in "\n".join(lines)
            and any(s in "\n".join(lines) for s in shown)))
        tmux("send-keys", "-t", tmux.session, "q")
    def row(label: str) -> str:
        return next(line for line in screen.splitlines() if line.startswith(f"x {label}"))

    assert any(s in row("Latitude:") for s in shown)
    assert "E" in row("Longitude:") and "15.000 m" in row("Alt (HAE, MSL):")
    assert "90.0" in row("Track (true, var):")  # driving east
    assert "3D GNSSDR FIX" in row("Status:") and "1.00" in row("2D Err    (HDOP")
    assert "+/-" in row("Long Err  (XDOP, EPX):")
