"""The live Foxglove server of ``augv run --foxglove``, read by a WebSocket client on 127.0.0.1.

The recorder runs with a :class:`~augv.app.recording.live.LiveSink` and is handed frames from the
closed loop of tests/frame_world.py, as the process hands them. A client speaking the Foxglove
WebSocket protocol (``websockets``, the subprotocol ``foxglove.sdk.v1``) must be told the
server is read-only, see every channel of the recording advertised with its schema, and receive
the frames it subscribes to. A client that connects and never reads must not hold anything up:
the writer thread gets through a run's worth of frames while it sits there (the SDK drops that
client's backlog), and a reading client beside it still gets them."""

from __future__ import annotations

import asyncio
import base64
import json
import os
import struct
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest
import websockets

from augv.app.recording import channels as rc
from augv.app.recording.live import LiveSink, parse_address
from augv.app.recording.recorder import RunRecorder
from augv.core.errors import InputError
from augv.core.protocols.scan import Scan
from tests.frame_world import WHOLE, Loop
from tests.fusion_world import Box, World

DEVICES = {"gps": "nmea", "lasers.front": "lms2xx", "lasers.terrain": "cola-b"}
SUBPROTOCOL = "foxglove.sdk.v1"  # the subprotocol foxglove-sdk 0.30 serves
ROOT = Path(__file__).resolve().parent.parent


def _feed(rec: RunRecorder, loop: Loop, frames: int) -> None:
    for k in range(frames):
        inputs = loop.inputs()
        for name, scan in inputs.scans.items():
            assert isinstance(scan, Scan)
            rec.scan(name, scan)
        command = loop.frame()
        rec.frame(k + 1, inputs, loop.records[-1], command, command, tick_s=inputs.now_s,
                  overrun=False, compute_s=0.01)


async def _json_ops(ws: Any, want: set[str], timeout_s: float = 10.0) -> dict[str, Any]:
    got: dict[str, Any] = {}
    async with asyncio.timeout(timeout_s):
        while not want <= set(got):
            msg = await ws.recv()
            if isinstance(msg, str):
                obj = json.loads(msg)
                got.setdefault(obj["op"], obj)
    return got


def _loop() -> Loop:
    return Loop(World(boxes=[Box(25.0, 26.0, -1.0, 3.0, 1.5)]),
                route=[(0.0, 0.0), (60.0, 0.0), (120.0, 0.0)])


def test_it_advertises_the_recordings_channels_and_streams_frames() -> None:
    sink = LiveSink("127.0.0.1", 0)
    rec = RunRecorder(WHOLE, DEVICES, [sink])
    rec.start()
    loop = _loop()

    async def client() -> tuple[dict[str, Any], list[bytes]]:
        uri = f"ws://127.0.0.1:{sink.port}"
        async with websockets.connect(uri, subprotocols=[SUBPROTOCOL]) as ws:
            assert ws.subprotocol == SUBPROTOCOL
            ops = await _json_ops(ws, {"serverInfo", "advertise"})
            ids = {c["topic"]: c["id"] for c in ops["advertise"]["channels"]}
            await ws.send(json.dumps({"op": "subscribe", "subscriptions": [
                {"id": 7, "channelId": ids["/frame"]}, {"id": 8, "channelId": ids["/grid/cost"]},
            ]}))
            await asyncio.sleep(0.3)  # the server takes the subscription
            await asyncio.to_thread(_feed, rec, loop, 20)
            frames: list[bytes] = []
            async with asyncio.timeout(10.0):
                while len(frames) < 40:
                    msg = await ws.recv()
                    if isinstance(msg, bytes):
                        frames.append(msg)
            return ops, frames

    try:
        ops, frames = asyncio.run(client())
    finally:
        rec.close()
    # read-only: no capability (no client publishing, parameters, services)
    assert ops["serverInfo"]["capabilities"] == []
    advertised = {c["topic"]: c for c in ops["advertise"]["channels"]}
    want = rc.run_channels(DEVICES)
    assert set(advertised) == set(want)
    for topic, spec in want.items():
        c = advertised[topic]
        assert c["encoding"] == spec.message_encoding
        assert c.get("schemaName", "") == spec.schema_name
        if spec.schema_encoding == "protobuf":  # binary schemas travel in base64
            assert base64.b64decode(c["schema"]) == spec.schema_data
        elif spec.schema_encoding == "jsonschema":
            assert json.loads(c["schema"]) == json.loads(spec.schema_data)
    # binary message data: opcode 1, subscription id, log time, payload
    seqs = []
    for m in frames:
        op, sub, log_ns = struct.unpack_from("<BIQ", m)
        assert op == 1 and sub in (7, 8)
        if sub == 7:
            frame = json.loads(m[13:])
            seqs.append(frame["seq"])
            assert log_ns == round(frame["tick_s"] * 1e9)  # the log time is the tick's
    assert seqs == list(range(1, 21))


@pytest.mark.slow
def test_a_client_that_never_reads_holds_nothing_up() -> None:
    sink = LiveSink("127.0.0.1", 0, backlog=8)
    rec = RunRecorder(WHOLE, DEVICES, [sink])
    rec.start()
    loop = _loop()
    n = 150  # 15 s of frames: grids, scans, plan, about 90 kB each

    async def clients() -> int:
        uri = f"ws://127.0.0.1:{sink.port}"
        # max_queue=1: the library stops reading the socket once one message waits unread
        stuck = await websockets.connect(uri, subprotocols=[SUBPROTOCOL], max_queue=1,
                                         max_size=None)
        reader = await websockets.connect(uri, subprotocols=[SUBPROTOCOL], max_size=None)
        try:
            ops = await _json_ops(reader, {"advertise"})
            ids = {c["topic"]: c["id"] for c in ops["advertise"]["channels"]}
            subs = [{"id": i, "channelId": ids[t]} for i, t in enumerate(
                ["/frame", "/grid/cost", "/grid/classes", "/lasers/front/scan",
                 "/lasers/terrain/scan", "/plan"])]
            for ws in (stuck, reader):
                await ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))
            await asyncio.sleep(0.3)
            await asyncio.to_thread(_feed, rec, loop, n)
            last = 0
            async with asyncio.timeout(30.0):
                while last < n:
                    msg = await reader.recv()
                    if isinstance(msg, bytes) and struct.unpack_from("<BI", msg)[1] == 0:
                        last = json.loads(msg[13:])["seq"]
            # the writer thread got through every frame with the stuck client connected, and
            # closing does not wait for that client's close handshake (a bound, not a timing)
            await asyncio.wait_for(asyncio.to_thread(rec.close), 10.0)
            return last
        finally:
            await reader.close()
            stuck.transport.abort()

    assert asyncio.run(clients()) == n
    assert rec.drops == {} and rec.write_errors == 0
    assert sink.messages >= n * 6


def test_addresses() -> None:
    assert parse_address("127.0.0.1:9000") == ("127.0.0.1", 9000)
    assert parse_address(":0") == ("127.0.0.1", 0)
    assert parse_address("0.0.0.0") == ("0.0.0.0", 8765)
    with pytest.raises(InputError, match="port"):
        parse_address("host:99999")


OLD_SUBPROTOCOL = "foxglove.websocket.v1"  # the protocol of @foxglove/ws-protocol's clients


@pytest.mark.parametrize(
    ("offered", "agreed"),
    [
        ([SUBPROTOCOL], SUBPROTOCOL),
        ([OLD_SUBPROTOCOL, SUBPROTOCOL], SUBPROTOCOL),  # a viewer that offers both connects
        ([OLD_SUBPROTOCOL], None),  # one that offers only the old protocol is refused
        ([], None),
    ],
)
def test_which_viewers_connect(offered: list[str], agreed: str | None) -> None:
    sink = LiveSink("127.0.0.1", 0)
    sink.open(rc.run_channels(DEVICES))

    async def connect() -> tuple[str | None, int | None, str | None]:
        try:
            async with websockets.connect(f"ws://127.0.0.1:{sink.port}",
                                          subprotocols=offered or None) as ws:
                first = json.loads(await asyncio.wait_for(ws.recv(), 10.0))
                return ws.subprotocol, None, first["op"]
        except websockets.exceptions.InvalidStatus as exc:
            return None, exc.response.status_code, None

    try:
        subprotocol, status, op = asyncio.run(connect())
    finally:
        sink.close({})
    if agreed is None:
        assert status == 400 and subprotocol is None  # refused at the HTTP handshake
    else:
        assert subprotocol == agreed and op == "serverInfo"


_REFUSED = r"""
import asyncio, websockets
from augv.app import log
from augv.app.recording import channels as rc
from augv.app.recording.live import LiveSink
log.configure(log.stdout(), capture=True)  # as augv run configures it
sink = LiveSink("127.0.0.1", 0)
sink.open(rc.run_channels({"gps": "nmea"}))
async def old_viewer():
    try:
        async with websockets.connect(f"ws://127.0.0.1:{sink.port}",
                                      subprotocols=["foxglove.websocket.v1"]):
            pass
    except websockets.exceptions.InvalidStatus:
        pass
asyncio.run(old_viewer())
sink.close({})
"""


def test_a_refused_viewer_is_logged_as_one_json_event() -> None:
    proc = subprocess.run([sys.executable, "-c", _REFUSED], capture_output=True, text=True,
                          timeout=60, check=False, env=dict(os.environ, PYTHONPATH=str(ROOT)))
    assert proc.returncode == 0 and proc.stderr == "", proc.stderr
    events = [json.loads(line) for line in proc.stdout.splitlines()]  # JSON, every line
    refused = [e for e in events if "handshake failed" in e["event"]]
    assert len(refused) == 1 and refused[0]["logger"].startswith("foxglove")
    assert refused[0]["level"] == "error"
