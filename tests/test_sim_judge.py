"""A simulated run judged by the truth (augv.world.judge): the waypoints by the navigation's own
rule on the true position, a contact ending the run where it happened with the part of the body
that met something, a vehicle standing stopped ending stuck, an e-stop not counted as stuck, and
the recording's truth channels read back from the file.

The part of the body is checked against shapely's own geometry, not the judge's: the body's
outline split into its eight parts as polygons in the vehicle frame, carried into the world by
``shapely.affinity`` at the true pose, and the part is the one that holds the most of the
footprint's overlap with the obstacle."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import jsonschema
import numpy as np
import pytest
import shapely
from hypothesis import given, settings
from hypothesis import strategies as st
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory
from shapely import affinity
from shapely.geometry import Polygon, box

from augv.app.sim.setup import configure, recorder_for_run
from augv.core.errors import ConfigError
from augv.world.fast import FastRun
from augv.world.judge import CORNER_M, Judge, world_route
from augv.world.plant import VehicleState
from augv.world.runlog import RunLog, summarise
from augv.world.scenario import JudgeSpec, ObstacleSpec, Scenario, load_scenario
from augv.world.world import World

HEAD = """
name = "{name}"
seed = 3
time_limit_s = {limit}
[route]
points_m = [[0.0, 0.0], [60.0, 0.0], [120.0, 0.0]]
[gps.noise]
cep_m = 0.3
jump_rate_hz = 0.0
outage_rate_hz = 0.0
"""
# the receiver reports every fix 30 m ahead along the route for the whole run: the estimate
# reaches the end when the true vehicle is 30 m short of it
AHEAD = HEAD.format(name="ahead", limit=60.0) + """
[[events]]
kind = "gps_jump"
t_s = 0.0
until_s = 60.0
offset_m = [30.0, 0.0]
"""
# a low post 1 m ahead of the front axle, across the right end of the front: under the front
# scanner's beams and nearer than the pitched one's ground line, so nothing sees it
POST = HEAD.format(name="post", limit=10.0) + """
[[obstacles]]
name = "post"
rect_m = [1.0, -1.9, 1.3, -1.0]
height_m = 0.2
"""
# a walled yard closed 30 m ahead: the vehicle stops before its end wall with NO_PATH and stays
YARD = HEAD.format(name="yard", limit=90.0) + """
[judge]
stuck_after_s = 3.0
[[obstacles]]
name = "north wall"
rect_m = [5.0, 6.0, 30.0, 6.5]
height_m = 2.0
[[obstacles]]
name = "south wall"
rect_m = [5.0, -6.5, 30.0, -6.0]
height_m = 2.0
[[obstacles]]
name = "end wall"
rect_m = [29.5, -6.5, 30.0, 6.5]
height_m = 2.0
"""

PARTS = ("front", "rear", "left side", "right side", "front-left", "front-right", "rear-left",
         "rear-right")


def scenario(tmp_path: Path, text: str) -> Scenario:
    p = tmp_path / "scenario.toml"
    p.write_text(text)
    return load_scenario(p)


def drive(sc: Scenario, **kw: object) -> tuple[FastRun, dict[str, object]]:
    cfg, devices = configure(sc)
    fr = FastRun(sc, cfg.nav, devices, **kw)  # type: ignore[arg-type]
    return fr, summarise(fr.run())


def zones(length_m: float, width_m: float) -> dict[str, Polygon]:
    """The body's outline split into its parts, as polygons of the vehicle frame (x forward
    from the front axle, y left): a CORNER_M square at each corner, a CORNER_M strip along each
    edge between them, and the inside (no part: a contact reaches it only through an edge)."""
    c, hw = CORNER_M, width_m / 2
    x0, x1, y0, y1 = -length_m, 0.0, -hw, hw
    return {
        "front-left": box(x1 - c, y1 - c, x1, y1), "front-right": box(x1 - c, y0, x1, y0 + c),
        "rear-left": box(x0, y1 - c, x0 + c, y1), "rear-right": box(x0, y0, x0 + c, y0 + c),
        "front": box(x1 - c, y0 + c, x1, y1 - c), "rear": box(x0, y0 + c, x0 + c, y1 - c),
        "left side": box(x0 + c, y1 - c, x1 - c, y1),
        "right side": box(x0 + c, y0, x1 - c, y0 + c),
    }


def part_by_shapely(obstacle: Polygon, x_m: float, y_m: float, yaw_rad: float, length_m: float,
                    width_m: float) -> str:
    """The part of the body at the front axle pose (x, y, yaw) that holds the most of its
    overlap with ``obstacle`` (by area, or by length where they only touch)."""

    def placed(g: Polygon) -> Polygon:
        return affinity.translate(affinity.rotate(g, yaw_rad, origin=(0, 0), use_radians=True),
                                  x_m, y_m)

    body = placed(box(-length_m, -width_m / 2, 0.0, width_m / 2))
    overlap = body.intersection(obstacle)
    assert not overlap.is_empty, "the body does not meet the obstacle there"
    share = {name: placed(z).intersection(overlap) for name, z in
             zones(length_m, width_m).items()}
    size = {n: (g.area, g.length, not g.is_empty) for n, g in share.items()}
    return max(size, key=size.__getitem__)


# --- waypoints by the truth ------------------------------------------------------------------


def test_an_estimate_that_passes_every_waypoint_does_not_make_the_truth_arrive(
    tmp_path: Path,
) -> None:
    fr, s = drive(scenario(tmp_path, AHEAD))
    # the navigation believes it arrived, and stopped
    assert s["nav_arrived"] and s["nav_waypoints"] == s["waypoints_total"] == 3
    assert s["final_stop_reason"] == "ARRIVED"
    # the truth stands 30 m short of the end: the first leg's end passed, the last one not
    assert not s["arrived"] and s["waypoints_reached"] == 2
    assert fr.log.frames[-1].x_m == pytest.approx(90.0, abs=5.0)
    # its ARRIVED stop is final, so the run is judged at once: stuck short of the end
    assert s["ended"] == "stuck" and s["stuck_reason"] == "ARRIVED"
    assert float(s["time_s"]) < 60.0  # type: ignore[arg-type]
    approach = s["approach_m"]
    assert isinstance(approach, list) and max(approach[:2]) < 1.0
    assert approach[2] == pytest.approx(120.0 - fr.log.frames[-1].x_m, abs=0.5)
    assert s["worst_approach_m"] == approach[2]


def test_the_truth_passes_waypoints_by_the_navigations_own_rule(tmp_path: Path) -> None:
    """The judge's tracker is the navigation's WaypointTracker with its configuration, on the
    true position: replayed here with a tracker of the core's own on every plant state the world
    took (the positions the judge saw), it has passed the same waypoints at every frame.

    The logged frames are not among those positions: the fast mode steps the plant only on the
    VCU's busy ticks (its reports every 20 ms, 5 ms past a frame's time), and a frame logs the
    truth at its own time, carried on from the last state. So a tracker on the frames' track may
    pass a waypoint a frame before the judge counts it, never sooner."""
    from augv.core.waypoints import WaypointTracker

    sc = scenario(tmp_path, AHEAD)
    cfg, devices = configure(sc)
    fr = FastRun(sc, cfg.nav, devices)
    world = fr.world
    seen = [(0.0, world.pose_at(0.0))]
    take = world.apply_vehicle

    def apply_vehicle(state: VehicleState, t: float) -> None:
        take(state, t)
        seen.append((t, world.pose_at(t)))

    world.apply_vehicle = apply_vehicle  # type: ignore[method-assign]
    s = summarise(fr.run())
    route = world_route(sc, cfg.nav)
    by_judge = WaypointTracker(route, cfg.nav.waypoints)
    by_frames = WaypointTracker(route, cfg.nav.waypoints)

    def passed(tracker: WaypointTracker) -> int:
        return tracker.count if tracker.arrived else tracker.index

    i = 0
    before = 0  # passed on the frames' track up to the frame before
    for f in fr.log.frames:
        while i < len(seen) and seen[i][0] <= f.t_s:
            by_judge.advance(seen[i][1].x_m, seen[i][1].y_m)
            i += 1
        assert f.reached == passed(by_judge), f.t_s
        by_frames.advance(f.x_m, f.y_m)
        assert f.reached >= before, f.t_s
        before = passed(by_frames)
    assert passed(by_frames) == passed(by_judge) == s["waypoints_reached"] == 2


def test_each_approach_is_the_least_distance_of_the_track_once_the_waypoint_was_active(
    tmp_path: Path,
) -> None:
    """Round a square route 3 m outside it, then again 1 m inside it: a waypoint passed is
    neared again on the second lap, and the judge (which looks at the waypoints passed only
    when the track could have come nearer) finds the least distance a brute force over the
    whole polyline finds, from where the waypoint became active. The route's end is its start:
    3 m from where the vehicle starts, but measured only once it is the active waypoint."""
    text = HEAD.format(name="square", limit=100.0).replace(
        "[[0.0, 0.0], [60.0, 0.0], [120.0, 0.0]]",
        "[[0.0, 0.0], [40.0, 0.0], [40.0, 40.0], [0.0, 40.0], [0.0, 0.0]]")
    sc = scenario(tmp_path, text.replace("[route]", "[start]\nx_m = 0.0\ny_m = -3.0\n[route]"))
    cfg, devices = configure(sc)
    world = World(sc, {}, cfg.nav.vehicle, devices.vcu.wheelbase_m)
    judge = Judge.for_run(world, sc, cfg.nav, devices.vcu.limits())
    track = [(0.0, -3.0)]
    active = [judge.tracker.index]
    corners = [(43.0, -3.0), (43.0, 43.0), (-3.0, 43.0), (-3.0, 10.0), (5.0, 1.0),
               (39.0, 1.0), (39.0, 39.0), (1.0, 39.0), (1.0, 10.0)]
    t = 0.0
    wheelbase = devices.vcu.wheelbase_m
    for (x0, y0), (x1, y1) in zip([track[0], *corners], corners, strict=False):
        n = max(1, round(math.hypot(x1 - x0, y1 - y0) / 0.13))
        yaw = math.atan2(y1 - y0, x1 - x0)
        for i in range(1, n + 1):
            x, y = x0 + (x1 - x0) * i / n, y0 + (y1 - y0) * i / n
            t += 0.02
            world.apply_vehicle(VehicleState(x - wheelbase * math.cos(yaw),
                                             y - wheelbase * math.sin(yaw), yaw, 6.5), t)
            assert not judge.tick(t)
            track.append((world.pose_at(t).x_m, world.pose_at(t).y_m))
            active.append(judge.tracker.index)
    assert judge.tracker.index == 4 and not judge.tracker.arrived
    route = world_route(sc, cfg.nav)  # the points as written, through latitude and longitude
    assert np.allclose(route.xy, [[0, 0], [40, 0], [40, 40], [0, 40], [0, 0]], atol=1e-5)
    for k, (wx, wy) in enumerate(route.xy):
        since = next(i for i, a in enumerate(active) if a >= k)
        part = track[since:]
        want = (shapely.LineString(part).distance(shapely.Point(wx, wy)) if len(part) > 1
                else math.hypot(part[0][0] - wx, part[0][1] - wy))
        assert judge.approach[k] == pytest.approx(want, abs=1e-9), k
    # the second lap came nearer: 1 m inside the corners, sqrt(2) m from each
    assert judge.approach[1:4] == pytest.approx([math.sqrt(2)] * 3, abs=1e-5)
    # the end: nearest on the way from the first lap into the second, not at the start
    assert judge.approach[4] == pytest.approx(53.0 / math.sqrt(145.0), abs=0.01)


# --- a contact ends the run ------------------------------------------------------------------


def test_a_contact_ends_the_run_where_it_happened_with_the_part_of_the_body(
    tmp_path: Path,
) -> None:
    sc = scenario(tmp_path, POST)
    fr, s = drive(sc)
    assert s["ended"] == "collision" and s["collisions"] == 1
    c = fr.log.verdict.contact
    assert c is not None and s["collision"] == c.as_dict()
    assert c.what == ("post",)
    # the contact's tick: the body meets the post then, and did not 5 ms before
    post = Polygon(sc.spec.obstacles[0].outline())
    tick = fr.devices.vcu.tick_ms / 1000.0
    assert c.t_s == pytest.approx(round(c.t_s / tick) * tick, abs=1e-9)
    assert fr.world.footprint(c.t_s).intersects(post)
    assert not fr.world.footprint(c.t_s - tick).intersects(post)
    # the part, by shapely's geometry at the true pose then
    x, y, yaw = c.vehicle
    v = fr.cfg.vehicle
    assert c.part == part_by_shapely(post, x, y, yaw, v.length_m, v.width_m) == "front-right"
    # the place: on the post and on the body
    where = shapely.Point(c.x_m, c.y_m)
    assert post.distance(where) < 1e-6 and fr.world.footprint(c.t_s).distance(where) < 1e-6
    # the body did not drive on: the run, its time and distance end at the contact
    assert s["time_s"] == round(c.t_s, 2) and float(s["distance_m"]) < 1.1  # type: ignore[arg-type]
    assert fr.log.frames[-1].t_s <= c.t_s and x < 1.0 + 0.1


@settings(max_examples=60, deadline=None)
@given(
    yaw=st.floats(-math.pi, math.pi),
    along=st.floats(0.0, 1.0),
    edge=st.integers(0, 3),
    size=st.floats(0.05, 1.2),
    depth=st.floats(0.001, 0.04),
)
def test_the_part_is_where_the_contact_lies_on_the_body(
    tmp_path_factory: pytest.TempPathFactory, yaw: float, along: float, edge: int, size: float,
    depth: float,
) -> None:
    """A square post pushed a little way into the body at any point of its outline, at any
    heading: the judge names the part shapely finds."""
    sc = _square_world(tmp_path_factory)
    cfg, devices = configure(sc)
    v = cfg.nav.vehicle
    hw, length = v.width_m / 2, v.length_m
    corners = [(0.0, hw), (-length, hw), (-length, -hw), (0.0, -hw)]
    a, b = np.array(corners[edge]), np.array(corners[(edge + 1) % 4])
    point = a + along * (b - a)
    inward = np.array([-(b - a)[1], (b - a)[0]]) / np.linalg.norm(b - a)  # outline is CCW
    centre = point + inward * depth - inward * size / 2  # the square's far side: outside
    c, s_ = math.cos(yaw), math.sin(yaw)
    post = Polygon([(centre[0] + dx, centre[1] + dy) for dx, dy in
                    ((-size / 2, -size / 2), (size / 2, -size / 2), (size / 2, size / 2),
                     (-size / 2, size / 2))])
    post = affinity.rotate(post, yaw, origin=(0, 0), use_radians=True)
    spec = dataclasses.replace(sc.spec, obstacles=(ObstacleSpec(
        name="post", polygon_m=tuple(tuple(p) for p in np.asarray(post.exterior.coords)[:-1]),
        height_m=1.0),))
    world = World(dataclasses.replace(sc, spec=spec), {}, v, devices.vcu.wheelbase_m)
    judge = Judge.for_run(world, sc, cfg.nav, devices.vcu.limits())
    assert not judge.ended  # the start, far away, meets nothing
    wheelbase = devices.vcu.wheelbase_m
    world.apply_vehicle(VehicleState(-wheelbase * c, -wheelbase * s_, yaw), 1.0)  # front axle 0
    assert judge.tick(1.0) and judge.ended == "collision"
    contact = judge.contact
    assert contact is not None and contact.part in PARTS
    assert contact.part == part_by_shapely(post, 0.0, 0.0, yaw, length, v.width_m)


def _square_world(tmp_path_factory: pytest.TempPathFactory) -> Scenario:
    folder = tmp_path_factory.getbasetemp() / "square"
    folder.mkdir(exist_ok=True)
    p = folder / "square.toml"
    if not p.exists():
        p.write_text(HEAD.format(name="square", limit=10.0).replace(
            "[route]", "[start]\nx_m = -200.0\ny_m = 0.0\n[route]").replace(
            "[[0.0, 0.0], [60.0, 0.0], [120.0, 0.0]]", "[[-200.0, 0.0], [-100.0, 0.0]]"))
    return load_scenario(p)


# --- stuck -----------------------------------------------------------------------------------


def test_a_vehicle_standing_at_no_path_ends_stuck_well_before_the_time_limit(
    tmp_path: Path,
) -> None:
    fr, s = drive(scenario(tmp_path, YARD))
    assert s["ended"] == "stuck" and s["stuck_reason"] == "NO_PATH", s
    assert s["collisions"] == 0 and not s["arrived"]
    end = float(s["time_s"])  # type: ignore[arg-type]
    assert end < 90.0 / 2
    # it stood at rest with NO_PATH for [judge] stuck_after_s = 3 s, and no longer
    stood = [f for f in fr.log.frames if f.t_s >= end - 3.0 - 1e-9]
    assert all(f.mode == "STOP" and f.stop_reason == "NO_PATH" and f.speed_mps == 0.0
               for f in stood)
    before = [f for f in fr.log.frames if f.t_s < end - 3.0 - 1e-9][-1]
    assert not (before.stop_reason == "NO_PATH" and before.speed_mps == 0.0)
    assert fr.log.frames[-1].x_m < 29.5


def test_an_estop_is_not_stuck_while_it_lasts() -> None:
    """The e-stop holds the vehicle for 7 s (15 s to 22 s); judged with stuck_after_s = 3 s it
    still is not stuck: an event in force that stops the vehicle by design does not count."""
    sc = load_scenario("estop")
    spec = dataclasses.replace(sc.spec, time_limit_s=30.0, judge=JudgeSpec(stuck_after_s=3.0))
    fr, s = drive(dataclasses.replace(sc, spec=spec))
    assert s["ended"] == "time_limit" and s["stuck_reason"] is None, s
    log: RunLog = fr.log
    held = [f for f in log.frames if f.mode == "STOP" and f.speed_mps == 0.0
            and 15.0 <= f.t_s < 22.0]
    assert held and held[-1].t_s - held[0].t_s > 3.0 + 1.0  # long enough to have been stuck
    assert {f.stop_reason for f in held} == {"OPERATOR"}
    assert max(f.speed_mps for f in log.frames if f.t_s > 24.0) > 1.0  # and it drove on


def test_the_judge_table_is_checked_strictly(tmp_path: Path) -> None:
    with pytest.raises(ConfigError) as bad:
        scenario(tmp_path, HEAD.format(name="bad", limit=10.0) + "[judge]\nstuck_after = 3\n")
    assert "[judge]" in str(bad.value) and "stuck_after" in str(bad.value)
    with pytest.raises(ConfigError) as low:
        scenario(tmp_path, HEAD.format(name="bad", limit=10.0) + "[judge]\nstuck_after_s = 0\n")
    assert "stuck_after_s" in str(low.value)


# --- the recording's truth -------------------------------------------------------------------


def test_the_recording_holds_the_truth_and_the_contact(tmp_path: Path) -> None:
    sc = scenario(tmp_path, POST)
    cfg, devices = configure(sc)
    fr = FastRun(sc, cfg.nav, devices)
    rec = recorder_for_run(fr, sc, cfg, fr.seed, tmp_path / "run.mcap")
    fr.recording = rec
    rec.start()
    try:
        log = fr.run()
    finally:
        rec.close()
    contact = log.verdict.contact
    assert contact is not None
    with (tmp_path / "run.mcap").open("rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        decoded = [(ch.topic, m.log_time, obj) for _, ch, m, obj in reader.iter_decoded_messages(
            topics=["/truth/pose", "/truth/tf", "/truth/body", "/truth/world"])]
    with (tmp_path / "run.mcap").open("rb") as fh:
        contacts = [(sch, json.loads(m.data)) for sch, _, m in
                    make_reader(fh).iter_messages(topics=["/truth/contacts"])]
    # every frame's true pose, then the pose at the contact, each with the body there
    poses = [(t, obj) for topic, t, obj in decoded if topic == "/truth/pose"]
    bodies = [obj for topic, _, obj in decoded if topic == "/truth/body"]
    assert len(poses) == len(bodies) == len(log.frames) + 1
    for (t, pose), f in zip(poses, log.frames, strict=False):
        assert t == round(f.t_s * 1e9) and pose.frame_id == "world"
        assert (pose.pose.position.x, pose.pose.position.y) == pytest.approx((f.x_m, f.y_m))
    last_t, last = poses[-1]
    assert last_t == round(contact.t_s * 1e9)
    assert (last.pose.position.x, last.pose.position.y) == pytest.approx(contact.vehicle[:2])
    # the body is the footprint in the world frame
    loop = bodies[-1].entities[0].lines[0]
    outline = Polygon([(p.x, p.y) for p in loop.points])
    assert outline.symmetric_difference(fr.world.footprint(contact.t_s)).area < 1e-6
    # the contact: validated by the file's schema, the summary's figures
    assert len(contacts) == 1
    schema, got = contacts[0]
    jsonschema.validate(got, json.loads(schema.data))
    assert got == contact.as_dict() and got["part"] == "front-right"
    # the scene of the world once (and the contact's marker), the planes linked
    scenes = [obj for topic, _, obj in decoded if topic == "/truth/world"]
    assert [e.id for e in scenes[0].entities] == ["obstacle post"]
    assert [e.id for e in scenes[1].entities] == ["contact"]
    links = {(o.parent_frame_id, o.child_frame_id) for topic, _, o in decoded
             if topic == "/truth/tf"}
    assert links == {("world", "local"), ("world", "truth")}
