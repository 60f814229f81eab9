"""docs/foxglove-layout.json is well-formed and refers only to what a run recording holds.

The Foxglove app is not available here, so the layout is not shown to have opened in it: what is
checked is that it is JSON of the layout's shape (panels in ``configById``, a split tree naming
each of them once), that every topic it names is a channel of a recording (a simulated run's,
with the world's truth added as ``augv sim`` adds it) with the schema that panel draws, that
every plotted field is a property of its topic's JSON schema and is present in the recorded
messages, and that every frame and grid field it names is one the recording has."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory

from augv.app.recording.truth import TruthFeed, add_truth
from augv.app.sim.setup import configure
from augv.world.fast import FrameMap, laser_models
from augv.world.scenario import load_scenario
from augv.world.world import World
from tests.test_mcap_channels import _record

LAYOUT = Path(__file__).resolve().parent.parent / "docs" / "foxglove-layout.json"


def _leaves(node: Any) -> list[str]:
    if isinstance(node, str):
        return [node]
    assert set(node) >= {"first", "second", "direction"}
    assert node["direction"] in ("row", "column")
    return _leaves(node["first"]) + _leaves(node["second"])


@pytest.fixture(scope="module")
def recording(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    path = tmp_path_factory.mktemp("layout") / "run.mcap"
    _record(path, frames=12)
    sc = load_scenario("paper-fig8")
    cfg, devices = configure(sc)
    world = World(sc, laser_models(cfg.nav, devices), cfg.nav.vehicle, devices.vcu.wheelbase_m)
    feed = TruthFeed(world, FrameMap(sc.local_route(cfg.nav).frame, world.frame))
    add_truth(path, feed.channels(), feed.start() + feed.pose(0.5, 1.0, 0.0, 0.0))
    with path.open("rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        assert summary is not None
        channels = {c.topic: c for c in summary.channels.values()}
        schemas = {t: summary.schemas[c.schema_id] for t, c in channels.items() if c.schema_id}
        json_messages: dict[str, list[dict[str, Any]]] = {}
        frames: set[str] = set()
        grid_fields: dict[str, set[str]] = {}
        for _, ch, _msg, obj in reader.iter_decoded_messages(
            topics=[t for t, c in channels.items() if c.message_encoding == "protobuf"]
        ):
            if ch.topic in ("/tf", "/truth/tf"):
                frames |= {obj.parent_frame_id, obj.child_frame_id}
            elif hasattr(obj, "frame_id"):
                frames.add(obj.frame_id)
            elif hasattr(obj, "entities"):
                frames |= {e.frame_id for e in obj.entities}
            if ch.topic.startswith("/grid/"):
                grid_fields.setdefault(ch.topic, set()).update(f.name for f in obj.fields)
    with path.open("rb") as fh:
        for _, ch, msg in make_reader(fh).iter_messages():
            if ch.message_encoding == "json":
                json_messages.setdefault(ch.topic, []).append(json.loads(msg.data))
    return {"channels": channels, "schemas": schemas, "json": json_messages, "frames": frames,
            "grid_fields": grid_fields}


def test_the_layout_is_one_tree_of_its_panels() -> None:
    layout = json.loads(LAYOUT.read_text())
    assert set(layout) >= {"configById", "layout"}
    leaves = _leaves(layout["layout"])
    assert sorted(leaves) == sorted(layout["configById"])
    kinds = {k.split("!")[0] for k in leaves}
    assert kinds == {"3D", "map", "Plot"}


def test_the_3d_panel_draws_what_the_recording_has(recording: dict[str, Any]) -> None:
    panel = json.loads(LAYOUT.read_text())["configById"]["3D!augv"]
    schemas = recording["schemas"]
    drawn = {"/grid/cost": "foxglove.Grid", "/grid/classes": "foxglove.Grid",
             "/lasers/front/scan": "foxglove.LaserScan",
             "/lasers/terrain/scan": "foxglove.LaserScan", "/plan": "foxglove.SceneUpdate",
             "/tf": "foxglove.FrameTransform", "/truth/body": "foxglove.SceneUpdate",
             "/truth/world": "foxglove.SceneUpdate", "/truth/tf": "foxglove.FrameTransform"}
    assert set(panel["topics"]) == set(drawn)
    for topic, schema in drawn.items():
        assert schemas[topic].name == schema, topic
    for topic, cfg in panel["topics"].items():
        if "colorField" in cfg:
            assert cfg["colorField"] in recording["grid_fields"][topic]
    assert panel["followTf"] in recording["frames"]
    for key in panel["transforms"]:
        assert key.removeprefix("frame:") in recording["frames"], key


def test_the_map_follows_the_fixes(recording: dict[str, Any]) -> None:
    panel = json.loads(LAYOUT.read_text())["configById"]["map!augv"]
    assert recording["schemas"][panel["followTopic"]].name == "foxglove.LocationFix"
    for topic in panel["topicColors"]:
        assert recording["schemas"][topic].name == "foxglove.LocationFix"


def test_every_plotted_value_is_a_recorded_field(recording: dict[str, Any]) -> None:
    config = json.loads(LAYOUT.read_text())["configById"]
    plotted = [p["value"] for k, v in config.items() if k.startswith("Plot!") for p in v["paths"]]
    assert {"/command.speed_mps", "/command.heading_deg", "/frame.clearance_m"} <= set(plotted)
    for value in plotted:
        topic, _, field = value.partition(".")
        schema = json.loads(recording["schemas"][topic].data)
        assert field in schema["properties"], value
        values = [m.get(field) for m in recording["json"][topic]]
        assert any(isinstance(v, float | int) for v in values), value
