"""The hand-built FRAME the status and watch tests serve (tests/status_fakes.py) has the shape of
the FRAME the process publishes: the same keys at every level, values of the same kinds. Built
here from a real frame record through :func:`frame_message` and the process's own timings, so a
change to the real object that the fake does not follow fails this test, not a user."""

from __future__ import annotations

from typing import Any

from augv.app.vehicle.clock import Window
from augv.app.vehicle.process import frame_timings
from augv.app.vehicle.status.codec import frame_message
from tests.frame_world import Loop
from tests.fusion_world import World
from tests.status_fakes import FRAME


def shape(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {k: shape(v) for k, v in obj.items()}
    if isinstance(obj, bool):
        return "bool"
    if isinstance(obj, (int, float)):
        return "number"
    if isinstance(obj, str):
        return "text"
    if obj is None:
        return "null"
    raise AssertionError(f"unexpected value {obj!r}")


def test_the_fake_frame_has_the_shape_of_a_published_frame() -> None:
    loop = Loop(World(boxes=[]), route=[(0.0, 0.0), (60.0, 0.0), (120.0, 0.0)])
    loop.run(30)
    record = loop.records[-1]
    assert record.pose is not None and record.pose.initialised and record.waypoint is not None
    window = Window()
    for v in (0.5e-3, 0.6e-3, 0.7e-3):
        window.add(v)
    timings = frame_timings(window, window, overruns=0, skipped=0, frames=30)
    fix = loop.inputs().fix
    assert loop.state.estimator is not None
    real = frame_message(record, record.command, seq=30, time_s=record.time_s, fix=fix,
                         timings=timings, local_frame=loop.state.estimator.frame)
    assert real.pop("class") == "FRAME"
    # a route point may have no name (this one has none): the fake's is a name
    assert real["waypoint"]["name"] is None
    real["waypoint"]["name"] = "p1"  # the server adds it to the fake as to the real one
    # neither has seen a road input: its age is null in both
    assert real["inputs"]["roads"] == {"health": "ABSENT", "age_s": None}
    assert shape(FRAME) == shape(real)
