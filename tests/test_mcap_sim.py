"""``augv sim --fast --out DIR`` records ``DIR/run.mcap``; it is read back with the ``mcap``
reader, and ``augv replay`` gives the recorded commands frame by frame.

The scenario drives past a box and across a trench with a road, loses its front scanner for a
second, has its terrain scanner report a fault and its GPS an outage, so the recording holds
stops and their reasons as well as driving. The file is read independently of the code that
wrote it: every channel with its schema, the message counts against what the frames were given
and the bytes that came in, the protobuf messages decoded from the schemas in the file
(``mcap-protobuf-support``) and the JSON ones validated against theirs (``jsonschema``)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from collections import Counter
from pathlib import Path
from typing import Any

import jsonschema
import pytest
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory

from tests.test_sim_fast import SHORT

ROOT = Path(__file__).resolve().parent.parent
SCENARIO = SHORT.format(limit=9.0) + """
[[events]]
kind = "laser_cut"
scanner = "front"
t_s = 3.0
until_s = 4.0
[[events]]
kind = "laser_fault"
scanner = "terrain"
t_s = 5.0
until_s = 5.5
[[events]]
kind = "gps_outage"
t_s = 6.0
until_s = 7.0
"""


def _augv(*args: str) -> subprocess.CompletedProcess[str]:
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    return subprocess.run([sys.executable, "-m", "augv", *args], capture_output=True, text=True,
                          timeout=300, cwd=ROOT, env=env, check=False)


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    folder = tmp_path_factory.mktemp("sim")
    scenario = folder / "short.toml"
    scenario.write_text(SCENARIO)
    got = _augv("sim", "--fast", str(scenario), "--out", str(folder), "--json")
    assert got.returncode == 0, got.stderr
    summary = json.loads(got.stdout.splitlines()[0])
    return {"file": folder / "run.mcap", "summary": summary}


def test_every_channel_with_its_schema_and_the_counts_of_the_run(run_dir: dict[str, Any]) -> None:
    path, summary = run_dir["file"], run_dir["summary"]
    with path.open("rb") as fh:
        reader = make_reader(fh)
        info = reader.get_summary()
        messages = [(info.channels[m.channel_id].topic, m) for _, _, m in
                    reader.iter_messages(log_time_order=False)]
        meta = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
    channels = {c.topic: c for c in info.channels.values()}
    schema = {t: info.schemas[c.schema_id].name if c.schema_id else None
              for t, c in channels.items()}
    assert schema == {
        "/raw/gps": None, "/raw/lasers.front": None, "/raw/lasers.terrain": None,
        "/raw/roads": None, "/session/gps": "augv.DeviceEvent",
        "/session/roads": "augv.DeviceEvent",  # every device has one; the fast mode's is empty
        "/session/lasers.front": "augv.DeviceEvent", "/session/lasers.terrain":
        "augv.DeviceEvent", "/can": "augv.CanFrame", "/gps/fix": "foxglove.LocationFix",
        "/lasers/front/scan": "foxglove.LaserScan", "/lasers/terrain/scan": "foxglove.LaserScan",
        "/grid/classes": "foxglove.Grid", "/grid/cost": "foxglove.Grid",
        "/tf": "foxglove.FrameTransform", "/plan": "foxglove.SceneUpdate",
        "/command": "augv.Command", "/inputs": "augv.InputHealth", "/frame": "augv.Frame",
        "/truth/pose": "foxglove.PoseInFrame", "/truth/tf": "foxglove.FrameTransform",
        "/truth/body": "foxglove.SceneUpdate", "/truth/world": "foxglove.SceneUpdate",
        "/truth/contacts": "augv.Contact",
    }
    n = Counter(t for t, _ in messages)
    frames = [json.loads(m.data) for t, m in messages if t == "/frame"]
    # one frame every 0.1 s of the run, each one's messages
    assert len(frames) == round(summary["time_s"] / 0.1) == 90
    for topic in ("/command", "/inputs", "/grid/classes", "/grid/cost", "/plan", "/truth/pose",
                  "/truth/body"):
        assert n[topic] == len(frames), topic
    assert n["/truth/world"] == 1 and n["/truth/contacts"] == 0  # the scene once; no contact
    # every scan decoded went to a frame, and each came from one telegram of the bytes
    for laser in ("front", "terrain"):
        given = sum(len(f["inputs"]["scans"][laser]) for f in frames)
        assert n[f"/lasers/{laser}/scan"] == given == n[f"/raw/lasers.{laser}"] > 0
    # the front scanner was cut for a second: no bytes then (a telegram measured just before
    # the cut still arrives after its time on the line, well under 0.1 s), and the frames
    # said so
    front_t = [m.log_time / 1e9 for t, m in messages if t == "/raw/lasers.front"]
    assert not any(3.1 < x < 4.0 for x in front_t)
    assert any(2.9 < x < 3.0 for x in front_t) and any(4.0 < x < 4.1 for x in front_t)
    reasons = Counter(f["sent"]["stop_reason"] for f in frames if f["sent"]["mode"] == "STOP")
    assert reasons["STALE_LASER"] >= 5 and any(f["sent"]["mode"] == "DRIVE" for f in frames)
    assert any(f["inputs"]["faults"] for f in frames)  # the terrain scanner's fault
    # a fix for every epoch with a position (none in the outage), as the frames were given
    fix_times = {m.log_time for t, m in messages if t == "/gps/fix"}
    assert 70 <= len(fix_times) <= n["/raw/gps"]
    for f in frames:
        fix = f["inputs"]["fix"]
        if fix is not None and not 6.0 <= fix["host_time"] <= 7.1:
            assert round(fix["host_time"] * 1e9) in fix_times
    # the bus: every NAV_Command sent, VCU_State received, a NAV_Status every second
    can = [json.loads(m.data) for t, m in messages if t == "/can"]
    assert sum(c["direction"] == "tx" and c["id"] == 0x200 for c in can) == len(frames)
    assert sum(c["direction"] == "tx" and c["id"] == 0x300 for c in can) == len(frames) // 10
    assert sum(c["direction"] == "rx" for c in can) > 4 * len(frames)
    assert meta["augv"]["scenario"] == "short" and meta["augv"]["seed"] == "11"
    assert meta["recorder"]["dropped"] == "0"


def test_the_messages_are_valid_against_their_schemas(run_dir: dict[str, Any]) -> None:
    path = run_dir["file"]
    with path.open("rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        info = reader.get_summary()
        proto = [c.topic for c in info.channels.values() if c.message_encoding == "protobuf"]
        decoded = Counter(ch.topic for _, ch, _, obj in
                          reader.iter_decoded_messages(topics=proto, log_time_order=False))
    assert set(decoded) == set(proto)
    with path.open("rb") as fh:
        reader = make_reader(fh)
        checked = 0
        for sch, ch, m in reader.iter_messages(log_time_order=False):
            if ch.message_encoding == "json":
                jsonschema.validate(json.loads(m.data), json.loads(sch.data))
                checked += 1
    # every JSON message of the file was checked: the frames' three and the bus and sessions
    counts = info.statistics.channel_message_counts  # an empty channel is not listed
    assert checked == sum(counts.get(i, 0) for i, c in info.channels.items()
                          if c.message_encoding == "json") > 3 * 90


def test_the_replay_gives_the_recorded_commands_frame_by_frame(run_dir: dict[str, Any]) -> None:
    path = run_dir["file"]
    got = _augv("replay", str(path), "--frames", "--json")
    assert got.returncode == 0, got.stdout[-2000:] + got.stderr[-2000:]
    lines = [json.loads(x) for x in got.stdout.splitlines()]
    report, per_frame = lines[-1], lines[:-1]
    with path.open("rb") as fh:
        recorded = [json.loads(m.data) for _, _, m in
                    make_reader(fh).iter_messages(topics=["/frame"], log_time_order=False)]
    assert report["frames"] == report["identical_commands"] == len(recorded) == 90
    assert report["identical_inputs"] == 90 and report["first_difference"] is None
    # frame by frame, the replayed command is the one the run's step returned, to the bit
    assert [p["frame"] for p in per_frame] == [f["seq"] for f in recorded]
    for p, f in zip(per_frame, recorded, strict=True):
        assert p["replayed"] == f["step"], p["frame"]


def test_the_fast_loop_sends_nav_status_as_augv_run_does(run_dir: dict[str, Any]) -> None:
    """``NAV_Status`` on the fast loop's bus: after the command at the first frame and every
    second, protected (CRC over its data ID, alive counter 0, 1, 2, ...) and carrying that
    frame's input health, decoded here with cantools from the DBC the file holds."""
    import tempfile

    import cantools

    from augv.core.protocols import e2e
    from drivers.can_bus import CanConfig

    path = run_dir["file"]
    with path.open("rb") as fh:
        reader = make_reader(fh)
        dbc_text = next(a.data for a in reader.iter_attachments() if a.name == "config/augv.dbc")
        fh.seek(0)
        records = [(ch.topic, m) for _, ch, m in make_reader(fh).iter_messages(
            topics=["/can", "/inputs", "/frame"], log_time_order=False)]
    with tempfile.NamedTemporaryFile("wb", suffix=".dbc") as f:
        f.write(dbc_text)
        f.flush()
        db = cantools.database.load_file(f.name)
    status_id = db.get_message_by_name("NAV_Status").frame_id
    health: dict[str, str] = {}
    statuses = []
    for topic, m in records:
        if topic == "/inputs":
            health = {k: v["health"] for k, v in json.loads(m.data)["inputs"].items()}
        elif topic == "/can":
            c = json.loads(m.data)
            if c["id"] == status_id:
                assert c["direction"] == "tx"
                statuses.append((m.log_time, bytes.fromhex(c["data"]), dict(health)))
    assert [t for t, _, _ in statuses] == [round((1 + 10 * k) * 0.1 * 1e9)
                                           for k in range(len(statuses))]
    data_id = CanConfig().status_data_id
    for k, (_, data, inputs) in enumerate(statuses):
        assert data[0] == e2e.frame_crc(data_id, data)
        sig = db.decode_message(status_id, data, decode_choices=True)
        assert sig["AliveCounter"] == k % 16
        assert str(sig["Laser1Health"]) == inputs["lasers.front"]
        assert str(sig["Laser2Health"]) == inputs["lasers.terrain"]
        assert str(sig["VehicleStateHealth"]) == inputs["vehicle"]
        assert str(sig["RoadHealth"]) == inputs["roads"]
        assert sig["FrameOverruns"] == 0
    # the terrain scanner's fault (5 s to 5.5 s) is in the status sent within it
    (during,) = [d for t, d, _ in statuses if 5.0e9 < t < 5.5e9]
    assert str(db.decode_message(status_id, during, decode_choices=True)["Laser2Health"]) == \
        "FAULT"
