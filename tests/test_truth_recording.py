"""The truth added to a process's recording after a real-time run (augv.app.recording.truth):
every record of the process's file is kept, in its order and with its sequence numbers, and the
truth's messages come in by log time, each one decoding with the schema stored in the file."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest
from mcap.exceptions import InvalidMagic
from mcap.reader import make_reader
from mcap.records import Message
from mcap.stream_reader import StreamReader
from mcap_protobuf.decoder import DecoderFactory

from augv.app.recording import channels as rc
from augv.app.recording.truth import TruthFeed, add_truth
from augv.app.sim.setup import configure
from augv.world.fast import FrameMap, laser_models
from augv.world.runlog import Contact
from augv.world.scenario import load_scenario
from augv.world.world import World
from tests.test_mcap_channels import _record


def _file(path: Path) -> dict[str, Any]:
    """The file's messages in file order (topic, log time, sequence, data), metadata and
    attachments."""
    with path.open("rb") as fh:
        reader = make_reader(fh)
        summary = reader.get_summary()
        meta = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
        files = {a.name: (a.media_type, a.data) for a in reader.iter_attachments()}
    assert summary is not None
    topics = {i: c.topic for i, c in summary.channels.items()}
    with path.open("rb") as fh:
        messages = [(topics[r.channel_id], r.log_time, r.sequence, r.data)
                    for r in StreamReader(fh).records if isinstance(r, Message)]
    return {"messages": messages, "meta": meta, "files": files, "summary": summary}


def test_the_truth_is_merged_in_and_the_process_recording_kept(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    _record(path, frames=12)
    before = _file(path)
    frame_times = [t for topic, t, _, _ in before["messages"] if topic == rc.FRAME]
    sc = load_scenario("paper-fig8")
    cfg, devices = configure(sc)
    world = World(sc, laser_models(cfg.nav, devices), cfg.nav.vehicle, devices.vcu.wheelbase_m)
    nav_to_world = FrameMap(sc.local_route(cfg.nav).frame, world.frame)
    start_s = frame_times[0] / 1e9 - 0.05  # the world starts before the process's first frame
    feed = TruthFeed(world, nav_to_world, offset_s=start_s)
    truth = feed.start()
    for k, ns in enumerate(frame_times):
        truth += feed.pose(ns / 1e9 - start_s, 0.5 * k, 0.1 * k, 0.01 * k)
    contact = Contact(1.0, 3.0, -1.0, ("block",), "front-right", (3.0, 0.5, 0.0))
    truth += feed.contact(contact)
    assert add_truth(path, feed.channels(), truth) == len(truth)

    after = _file(path)
    kept = [m for m in after["messages"] if not m[0].startswith("/truth/")]
    assert kept == before["messages"]  # every message, its time, sequence and bytes, in order
    assert after["meta"] == before["meta"] and after["files"] == before["files"]
    added = [m for m in after["messages"] if m[0].startswith("/truth/")]
    assert sorted((t, topic, data) for topic, t, _, data in added) == sorted(
        (round(t * 1e9), topic, data) for topic, t, data in truth)
    # merged by log time: no truth message after a process message logged later than it
    last_process = -1
    for topic, t, _, _ in after["messages"]:
        if topic.startswith("/truth/"):
            assert t >= last_process
        else:
            last_process = t
    # the truth's channels have their schemas, and the messages decode with them
    schemas = {c.topic: after["summary"].schemas[c.schema_id].name
               for c in after["summary"].channels.values() if c.schema_id}
    assert {t: schemas[t] for t in rc.truth_channels()} == {
        "/truth/pose": "foxglove.PoseInFrame", "/truth/tf": "foxglove.FrameTransform",
        "/truth/body": "foxglove.SceneUpdate", "/truth/world": "foxglove.SceneUpdate",
        "/truth/contacts": "augv.Contact"}
    with path.open("rb") as fh:
        decoded = [(ch.topic, obj) for _, ch, _, obj in make_reader(
            fh, decoder_factories=[DecoderFactory()]).iter_decoded_messages(
            topics=["/truth/pose", "/truth/body", "/truth/world"])]
    poses = [obj for topic, obj in decoded if topic == "/truth/pose"]
    assert len(poses) == len(frame_times)
    assert (poses[3].pose.position.x, poses[3].pose.position.y) == (1.5, 0.30000000000000004)
    scenes = [[e.id for e in obj.entities] for topic, obj in decoded if topic == "/truth/world"]
    assert scenes == [["obstacle side obstacle"], ["contact"]]


def test_a_file_that_cannot_be_read_is_left_as_it_was(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    path.write_bytes(b"not an mcap file")
    with pytest.raises(InvalidMagic):
        add_truth(path, rc.truth_channels(), [])
    assert path.read_bytes() == b"not an mcap file"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run.mcap"]
